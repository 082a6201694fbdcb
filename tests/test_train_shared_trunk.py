"""The faster loop keeps the maths: one trunk pass per minibatch and the collection's features
for the values give the old path's values, advantages, losses and gradients.
"""  # noqa: D205

from dataclasses import replace

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from rad_envs.embedding import EmbeddingCache  # noqa: E402
from rad_envs.train import buttons_rooms as T  # noqa: E402
from rad_envs.train._update import LOSS_TERMS, Rollout  # noqa: E402

CONFIG = T.ButtonsRoomsPPOConfig(
    layout="2rooms_2agents", num_envs=4, hidden=32, conv=(8, 8), max_episode_steps=20
)


def _setup(config):
    torch.manual_seed(0)
    cache = EmbeddingCache() if config.encoder == "frozen" else None
    env = T.make_env(config, config.num_envs, 0, True, cache)
    agent = T._agent(config, env)
    loss, gae = T.make_loss(config, agent, env)
    data = Rollout(env, agent.actor, 24)()
    return agent, loss, gae, data


def _grads(agent, loss, mb, context):
    calls = []
    hook = agent.trunk.register_forward_hook(lambda *_: calls.append(1))
    params = T._params(agent)
    for p in params:
        p.grad = None
    with context():
        out = loss(mb.clone())
    total = sum(out[k] for k in LOSS_TERMS if k in out.keys())
    total.backward()
    hook.remove()
    return {k: out[k].detach() for k in LOSS_TERMS}, [p.grad.clone() for p in params], len(calls)


@pytest.mark.parametrize("encoder", ["frozen", "scratch"])
@pytest.mark.parametrize("clip_value", [False, True])
def test_shared_trunk_equals_separate_passes(encoder, clip_value):
    config = replace(CONFIG, encoder=encoder, clip_value=clip_value)
    agent, loss, gae, data = _setup(config)
    new, old = data.clone(), data.clone()
    T.advantages(replace(config, shared_trunk=True), agent, gae, new)
    T.advantages(replace(config, shared_trunk=False), agent, gae, old)
    for key in ("state_value", "advantage", "value_target"):
        torch.testing.assert_close(new["agents", key], old["agents", key], rtol=1e-5, atol=1e-6)
    mb = next(T._minibatches(new.reshape(-1), replace(config, epochs=1)))
    loss_new, grads_new, calls_new = _grads(agent, loss, mb, agent.features.sharing)
    loss_old, grads_old, calls_old = _grads(agent, loss, mb, T.contextlib.nullcontext)
    assert (calls_new, calls_old) == (1, 2)  # the critic reused the actor's features
    for k in LOSS_TERMS:
        torch.testing.assert_close(loss_new[k], loss_old[k], rtol=1e-5, atol=1e-6)
    for a, b in zip(grads_new, grads_old, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("encoder", ["frozen", "scratch"])
def test_letter_values_from_the_collection_features(encoder):
    from rad_envs.embedding import SHIPPED, Encoder
    from rad_envs.train import letter

    config = letter.LetterPPOConfig(encoder=encoder, num_envs=4, max_episode_steps=20)
    torch.manual_seed(0)
    cache = None
    if encoder == "frozen":
        cache = EmbeddingCache(Encoder.pretrained(config.pretrained, n_tokens=config.n_letters))
    assert config.pretrained in SHIPPED
    env = letter.make_env(config, config.num_envs, cache=cache)
    channels = env.observation_spec["grid"].shape[-3]
    agent = letter.make_agent(config, channels)
    data = Rollout(env, agent.actor, 24)()
    assert "features" in data.keys()
    new, old = data.clone(), data.clone()
    letter.values(config, agent, new)
    letter.values(replace(config, shared_trunk=False), agent, old)
    torch.testing.assert_close(new["state_value"], old["state_value"], rtol=1e-5, atol=1e-6)
    nxt = ("next", "state_value")
    assert new["next", "done"].any() and not new["next", "done"].all()  # both kinds of step
    torch.testing.assert_close(new[nxt], old[nxt], rtol=1e-5, atol=1e-6)


def test_device_is_checked_and_cpu_goes_through_the_transfers(monkeypatch):
    from rad_envs.train import letter

    for config in (CONFIG, letter.LetterPPOConfig()):
        with pytest.raises(ValueError, match="device: not a torch device"):
            replace(config, device="nope").validate()
        if not torch.cuda.is_available():
            with pytest.raises(ValueError, match="no CUDA device"):
                replace(config, device="cuda").validate()
    from rad_envs.train import _update

    moves = []
    real = _update.act

    def counting(policy, td, device):
        moves.append(device)
        return real(policy, td, device)

    seen = []
    real_forward = T.Trunk.forward

    def forward(self, grid, tasks):
        seen.append((grid.device, tasks.device))
        return real_forward(self, grid, tasks)

    monkeypatch.setattr(_update, "act", counting)  # the old loop's collection
    monkeypatch.setattr(T, "act", counting)  # evaluation
    monkeypatch.setattr(T.Trunk, "forward", forward)
    config = replace(CONFIG, device="cpu", steps_per_env=8, total_frames=32, eval_episodes=2)
    for shared in (True, False):  # FastRollout moves the policy's inputs itself
        moves.clear()
        seen.clear()
        T.train(replace(config, eval_every=10**6, shared_trunk=shared))
        assert moves and all(d == torch.device("cpu") for d in moves)
        assert seen and all(d == (torch.device("cpu"),) * 2 for d in seen)


def test_fused_adam_equals_the_per_tensor_loop():
    from rad_envs.train._update import adam, ppo_update

    agent, loss, gae, data = _setup(CONFIG)
    T.advantages(CONFIG, agent, gae, data)
    mbs = list(T._minibatches(data.reshape(-1), replace(CONFIG, epochs=2)))
    start = {k: v.clone() for k, v in agent.modules.state_dict().items()}
    weights = []
    for fused in (True, False):
        agent.modules.load_state_dict(start)
        params = T._params(agent)
        optim = adam(params, 1e-3, 1e-5, fused=fused)
        assert optim.param_groups[0]["fused"] is fused
        ppo_update(loss, (mb.clone() for mb in mbs), optim, params, 0.5)
        weights.append({k: v.clone() for k, v in agent.modules.state_dict().items()})
    assert len(mbs) > 1
    assert any(not torch.equal(weights[0][k], v) for k, v in start.items())  # it trained
    for k in start:
        torch.testing.assert_close(weights[0][k], weights[1][k], rtol=1e-4, atol=1e-6)


def _loss_and_grads(loss, mb, params):
    for p in params:
        p.grad = None
    out = loss(mb.clone())
    total = sum(out[k] for k in LOSS_TERMS if k in out.keys())
    total.backward()
    terms = {k: out[k].detach() for k in (*LOSS_TERMS, "entropy") if k in out.keys()}
    return terms, [p.grad.clone() for p in params]


def _assert_same(a, b):
    (terms_a, grads_a), (terms_b, grads_b) = a, b
    assert terms_a.keys() == terms_b.keys()
    for k in terms_a:
        torch.testing.assert_close(terms_a[k], terms_b[k], rtol=1e-5, atol=1e-6)
    for ga, gb in zip(grads_a, grads_b, strict=True):
        torch.testing.assert_close(ga, gb, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("encoder", ["frozen", "scratch"])
@pytest.mark.parametrize("clip_value", [False, True])
def test_buttons_fast_loss_equals_clip_ppo_loss(encoder, clip_value):
    config = replace(CONFIG, encoder=encoder, clip_value=clip_value)
    agent, loss, gae, data = _setup(config)
    T.advantages(config, agent, gae, data)
    flat = data.select(*agent.features.in_keys, *T.LOSS_KEYS).reshape(-1)
    mbs = list(T._minibatches(flat, replace(config, epochs=2)))
    params = T._params(agent)
    fast = T.fast_loss(config, agent)
    optim = torch.optim.SGD(params, lr=0.05)
    for mb in mbs:
        # after a step, the new policy differs from the collecting one: the ratios (and any
        # clipping) are exercised, not only r = 1
        _assert_same(_loss_and_grads(fast, mb, params), _loss_and_grads(loss, mb, params))
        optim.step()


def _letter_setup(encoder, **kw):
    from rad_envs.embedding import Encoder
    from rad_envs.train import letter

    config = letter.LetterPPOConfig(encoder=encoder, num_envs=4, steps_per_env=32, **kw)
    torch.manual_seed(0)
    cache = None
    if encoder == "frozen":
        cache = EmbeddingCache(Encoder.pretrained(config.pretrained, n_tokens=config.n_letters))
    env = letter.make_env(config, config.num_envs, cache=cache)
    agent = letter.make_agent(config, env.observation_spec["grid"].shape[-3])
    data = Rollout(env, agent.actor, config.steps_per_env)()
    return config, agent, data


@pytest.mark.parametrize("encoder", ["frozen", "finetune"])
@pytest.mark.parametrize("entropy_coef", [0.01, 0.0])
def test_letter_fast_loss_equals_clip_ppo_loss(encoder, entropy_coef):
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from rad_envs.train import letter

    config, agent, data = _letter_setup(encoder, entropy_coef=entropy_coef, minibatch_size=32)
    letter.values(config, agent, data)
    data = data.exclude("features")
    data["next"] = data["next"].exclude("features")
    GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=None)(data)
    loss = ClipPPOLoss(
        agent.actor,
        agent.critic,
        clip_epsilon=config.clip_epsilon,
        entropy_bonus=entropy_coef > 0,
        entropy_coeff=entropy_coef if entropy_coef > 0 else None,
        critic_coeff=config.value_coef,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    fast = letter.fast_loss(config, agent)
    flat = data.select(*letter.LOSS_KEYS, agent.trunk.in_keys[1]).reshape(-1)
    optim = torch.optim.SGD(agent.params, lr=0.05)
    for idx in list(letter.minibatch_indices(len(flat), config.minibatch_size, 1))[:3]:
        mb = flat[idx]
        with agent.trunk.sharing():
            old = _loss_and_grads(loss, mb, agent.params)
        _assert_same(_loss_and_grads(fast, mb, agent.params), old)
        optim.step()


def test_minibatch_indices_are_the_samplers():
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

    from rad_envs.train._update import minibatch_indices

    td = TensorDict({"i": torch.arange(64)}, batch_size=[64])
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(64), sampler=SamplerWithoutReplacement(), batch_size=16
    )
    torch.manual_seed(3)
    got = []
    for _ in range(2):  # two batches: the buffer emptied and refilled, as the trainer does
        buffer.empty()
        buffer.extend(td)
        got += [buffer.sample()["i"] for _ in range(8)]
    torch.manual_seed(3)
    want = [td["i"][i] for _ in range(2) for i in minibatch_indices(64, 16, 2)]
    for a, b in zip(got, want, strict=True):
        assert torch.equal(a, b)


def _both_rollouts(make):
    """Two batches each of ``Rollout`` and ``FastRollout`` (``make(fast)`` builds one from torch's
    seed 0 and returns it with its cache) are equal key by key, bit for bit, and leave the same
    carry, cache hit rate and RNG state; returns the old path's batches.
    """  # noqa: D205
    runs = []
    for fast in (False, True):
        torch.manual_seed(0)
        rollout, cache = make(fast)
        batches = [rollout(), rollout()]  # the second starts from the carry
        runs.append((batches, rollout.carry, cache.hit_rate, torch.rand(1)))
    (old, old_carry, old_hits, old_rng), (new, new_carry, new_hits, new_rng) = runs
    for a, b in zip(old, new, strict=True):
        assert set(a.keys(True)) == set(b.keys(True))
        for k in a.keys(True):
            x, y = a[k], b[k]
            if isinstance(x, torch.Tensor):
                assert x.dtype == y.dtype and torch.equal(x, y), k
            else:  # a sub-tensordict: same batch dimensions
                assert x.batch_size == y.batch_size, k
    for k in new_carry.keys(True, True):  # the old carry also holds the last step's outputs
        assert torch.equal(new_carry[k], old_carry[k]), k
    assert new_hits == old_hits and torch.equal(new_rng, old_rng)  # same calls, same draws
    return old


@pytest.mark.parametrize("encoder", ["frozen", "finetune"])
def test_letter_fast_rollout_equals_the_rollout(encoder):
    from rad_envs.embedding import Encoder
    from rad_envs.train import letter

    config = letter.LetterPPOConfig(encoder=encoder, num_envs=4, max_episode_steps=20)

    def make(fast):
        cache = None
        if encoder == "frozen":
            cache = EmbeddingCache(Encoder.pretrained(config.pretrained, n_tokens=12))
        env = letter.make_env(config, config.num_envs, cache=cache)
        agent = letter.make_agent(config, env.observation_spec["grid"].shape[-3])
        hits = cache if cache is not None else agent.trunk.cache
        if fast:
            return letter.FastRollout(env, agent, 30, cache=cache), hits
        return Rollout(env, agent.actor, 30), hits

    old = _both_rollouts(make)
    assert old[1]["next", "done"].any()  # episodes ended and were reset


@pytest.mark.parametrize("encoder", ["frozen", "scratch"])
def test_buttons_fast_rollout_equals_the_rollout(encoder):
    config = replace(CONFIG, encoder=encoder, num_envs=6)

    def make(fast):
        cache = EmbeddingCache() if encoder == "frozen" else None
        env = T.make_env(config, config.num_envs, 0, True, cache)
        agent = T._agent(config, env)
        hits = cache if cache is not None else agent.embed.cache
        if fast:
            return T.FastRollout(env, agent, 30, cache=cache), hits
        return Rollout(env, agent.actor, 30), hits

    old = _both_rollouts(make)
    world_done = old[1]["next", "done"]
    agent_done = old[1]["next", "agents", "done"].squeeze(-1)
    assert world_done.any()  # worlds ended and were reset
    assert (agent_done.any(-1) & ~world_done.squeeze(-1)).any()  # a task ended before its world
