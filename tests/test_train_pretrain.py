import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from rad_envs import ReachAvoidSampler  # noqa: E402
from rad_envs.envs.bisim import BisimVectorEnv  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.train import pretrain as P  # noqa: E402
from rad_envs.train.evaluate import evaluate_class, relabelled_copy  # noqa: E402

# A small game that PPO learns within seconds: 4-state ReachAvoid tasks over 4 tokens.
TINY = dict(
    total_frames=12 * 512,
    num_envs=8,
    steps_per_env=64,
    minibatches=4,
    sampler="reach_avoid",
    n_tokens=4,
    max_size=4,
    max_episode_steps=20,
    seed=3,
)


@pytest.fixture(scope="module")
def tiny_run():
    return P.pretrain(P.PretrainConfig(**TINY))


def _random_solve_rate(sampler, n, seed, max_steps):
    env = BisimVectorEnv(n, sampler=sampler, max_episode_steps=max_steps)
    env.reset(seed=seed)
    rng = np.random.default_rng(0)
    final, active = np.zeros(n), np.ones(n, bool)
    for _ in range(max_steps):
        _, r, term, trunc, _ = env.step(rng.integers(0, sampler.n_tokens, n))
        ended = active & (term | trunc)
        final[ended] = r[ended]
        active &= ~ended
    return float((final > 0).mean())


def test_pretraining_learns_the_game(tiny_run):
    curve = tiny_run.curve
    assert len(curve) == 12 and curve[-1]["steps"] == 12 * 512
    first = np.mean([r["loss_critic"] for r in curve[:3]])
    last = np.mean([r["loss_critic"] for r in curve[-3:]])
    assert last < 0.7 * first, (first, last)
    assert curve[-1]["entropy"] < curve[0]["entropy"]
    sampler = ReachAvoidSampler(n_tokens=4, max_size=4)
    res = evaluate_class(tiny_run.encoder, "tiny", sampler, n=400, seed=99)
    random_rate = _random_solve_rate(sampler, 400, 99, res.max_steps)
    assert res.accepted > random_rate + 0.15, (res.accepted, random_rate)
    assert res.bisimilar_zero == 400


def test_pretraining_is_reproducible():
    cfg = dict(TINY, total_frames=2 * 512)
    a = P.pretrain(P.PretrainConfig(**cfg)).encoder.state_dict()
    b = P.pretrain(P.PretrainConfig(**cfg)).encoder.state_dict()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    c = P.pretrain(P.PretrainConfig(**dict(cfg, seed=4))).encoder.state_dict()
    assert not torch.equal(a["g_embed.weight"], c["g_embed.weight"])


def test_run_outputs_round_trip(tiny_run, tmp_path):
    paths = P.save_run(tiny_run, tmp_path / "out", command="rad-envs pretrain --test")
    enc = RadEncoder.load(paths["weights"])
    for k, v in tiny_run.encoder.state_dict().items():
        assert torch.equal(enc.state_dict()[k], v), k
    info = json.loads(paths["config"].read_text())
    assert info["config"]["n_tokens"] == 4
    assert info["metadata"]["trained_by"] == "rad-envs pretrain --test"
    assert info["metadata"]["pretrain_config"]["sampler"] == "reach_avoid"
    assert paths["plot"].read_bytes()[:4] == b"\x89PNG"
    batch = ReachAvoidSampler(n_tokens=4, max_size=4).sample_batch(32, seed=1)
    with torch.no_grad():
        assert torch.equal(enc(batch), tiny_run.encoder(batch))


def test_config_validation():
    with pytest.raises(ValueError, match="minibatches"):
        P.PretrainConfig(num_envs=3, steps_per_env=5, minibatches=4).validate()
    with pytest.raises(ValueError, match="sampler"):
        P.PretrainConfig(sampler="nope").validate()


def test_critic_reuses_the_actor_embeddings_in_the_loss():
    torch.manual_seed(0)
    enc = RadEncoder(n_tokens=4)
    embed, actor, critic = P.make_modules(enc)
    env = P.BisimTorchEnv(4, sampler=ReachAvoidSampler(n_tokens=4, max_size=4), seed=0)
    with torch.no_grad():
        data = env.rollout(8, actor, break_when_any_done=False)
        critic(data)
        critic(data["next"])
        data = data.exclude("emb_left", "emb_right")
        data["next"] = data["next"].exclude("emb_left", "emb_right")
        P.GAE(gamma=0.9, lmbda=0.0, value_network=None)(data)
    loss = P.ClipPPOLoss(actor, critic, critic_coeff=0.5, loss_critic_type="l2")
    calls = []
    original = enc.embed_batch
    enc.embed_batch = lambda b, **kw: (calls.append(1), original(b, **kw))[1]
    mb = data.reshape(-1)
    with embed.sharing():
        out = loss(mb)
    assert len(calls) == 1
    (out["loss_critic"] + out["loss_objective"]).backward()
    assert enc.g_embed.weight.grad.abs().sum() > 0
    calls.clear()
    plain = loss(mb)  # without sharing: the critic embeds again, same result
    assert len(calls) == 2
    torch.testing.assert_close(plain["loss_critic"], out["loss_critic"])


def test_relabelled_copy_is_bisimilar_and_not_minimal():
    from rad_envs import DFA, RADSampler

    rng = np.random.default_rng(0)
    for seed in range(20):
        d = RADSampler().sample(seed)
        t, a, s = relabelled_copy(d, rng)
        c = DFA(t, a, start=s)
        assert c.n_states == 2 * d.n_states and c == d


def test_training_distributions_parse():
    from rad_envs import MixtureSampler, ParitySampler, RADSampler

    assert isinstance(P.parse_distribution("rad", 10), RADSampler)
    mix = P.parse_distribution("rad, reach:2-20, parity:3-19*0.5", 12)
    assert isinstance(mix, MixtureSampler) and mix.weights == [1.0, 1.0, 0.5]
    assert mix.n_tokens == 12 and mix.max_states == 20
    assert isinstance(mix.samplers[2], ParitySampler)
    assert mix.samplers[2].params["max_size"] == 19
    uniform = P.parse_distribution("rad_uniform:11-20", 10)
    assert uniform.params["p"] is None and uniform.params["min_size"] == 11
    for bad, match in [
        ("", "empty distribution"),
        ("radd", "expected names among"),
        ("rad:3", "size range"),
        ("rad*x", "a number after"),
    ]:
        with pytest.raises(ValueError, match=match):
            P.parse_distribution(bad, 10)


def test_pretraining_on_a_mixture_beats_the_random_policy():
    # Both halves of a tiny mixture are learned: each class solved more often than at random.
    from rad_envs import ReachSampler

    cfg = dict(TINY, sampler="reach_avoid:3-4,reach:2-4", seed=5)
    enc = P.pretrain(P.PretrainConfig(**cfg)).encoder
    for name, sampler in [
        ("ra", ReachAvoidSampler(n_tokens=4, max_size=4)),
        ("reach", ReachSampler(n_tokens=4, max_size=4)),
    ]:
        res = evaluate_class(enc, name, sampler, n=400, seed=98)
        random_rate = _random_solve_rate(sampler, 400, 98, res.max_steps)
        assert res.accepted > random_rate, (name, res.accepted, random_rate)
        assert res.bisimilar_zero == 400 and res.collisions == 0


def test_noop_masked_policy_never_plays_a_noop():
    from rad_envs.torchrl.bisim import BisimTorchEnv

    run = P.pretrain(P.PretrainConfig(**dict(TINY, total_frames=2 * 512, noop_mask=True)))
    _, actor, _ = P.make_modules(run.encoder, noop_mask=True)
    env = BisimTorchEnv(64, sampler=ReachAvoidSampler(n_tokens=4, max_size=4), seed=1)
    with torch.no_grad():
        roll = env.rollout(6, actor, break_when_any_done=False)
    a = roll["action"]  # [64, 6]
    tl = roll["left", "transitions"][..., 0, :].gather(-1, a[..., None])[..., 0]
    tr = roll["right", "transitions"][..., 0, :].gather(-1, a[..., None])[..., 0]
    assert not ((tl == 0) & (tr == 0)).any()


def test_pretraining_an_and_node_encoder_runs_and_trains_the_and_node(tmp_path):
    # A short regression run: a fresh AND-node encoder, then one added to a saved encoder.
    run = P.pretrain(P.PretrainConfig(**{**TINY, "total_frames": 2 * 512, "and_node": True}))
    enc = run.encoder
    assert enc.and_node is not None
    assert all(
        np.isfinite(r["loss_critic"]) and np.isfinite(r["loss_objective"]) for r in run.curve
    )
    path = tmp_path / "plain.safetensors"
    RadEncoder(n_tokens=4).save(path)
    cfg = {**TINY, "total_frames": 512, "and_node": True, "init": str(path), "n_tokens": 6}
    second = P.pretrain(P.PretrainConfig(**cfg)).encoder
    assert second.and_node is not None and second.n_tokens == 6
    start = RadEncoder.load(path).with_and_node(torch.Generator().manual_seed(TINY["seed"]))
    assert not torch.equal(second.and_node.edge, start.and_node.edge)  # trained
    # The AND node's own state only steers its attention among several conjuncts: a game on
    # single DFAs (conjunctions of one, a softmax over one edge) cannot change it.
    assert torch.equal(second.and_node.h0, start.and_node.h0)
