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

    config = letter.LetterPPOConfig(encoder=encoder, num_envs=4)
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
    torch.testing.assert_close(new[nxt], old[nxt], rtol=0, atol=0)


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

    monkeypatch.setattr(_update, "act", counting)
    config = replace(CONFIG, device="cpu", steps_per_env=8, total_frames=32, eval_episodes=2)
    T.train(replace(config, eval_every=10**6))
    assert moves and all(d == torch.device("cpu") for d in moves)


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
