"""The trainers' task embedding (end-to-end and fine-tune modes) on conjunction observations."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from rad_envs import CDFABatch, CompositionalRADSampler  # noqa: E402
from rad_envs.embedding import Encoder  # noqa: E402
from rad_envs.torchrl.buttons_rooms import ButtonsRoomsTorchEnv  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.torchrl.letter import LetterTorchEnv  # noqa: E402
from rad_envs.train._embed import CachedEmbedding  # noqa: E402
from rad_envs.train.letter import Trunk  # noqa: E402


def _encoder(n_tokens=12):
    enc = RadEncoder.pretrained(n_tokens=12).with_and_node(torch.Generator().manual_seed(0))
    enc = enc if n_tokens == 12 else enc.restricted(n_tokens)
    return enc.train().requires_grad_(True)  # trainable, as the fine-tune mode makes it


def test_trunk_trains_the_encoder_through_conjunctions():
    env = LetterTorchEnv(6, sampler=CompositionalRADSampler(n_tokens=12))
    env.set_seed(0)
    td = env.reset()
    assert "n_conjuncts" in td["task"].keys()
    enc = _encoder()
    _, channels, grid, _ = td["grid"].shape
    trunk = Trunk(channels, grid, enc)
    with torch.no_grad():
        cached = trunk(td.clone())["features"][:, -enc.encoder_dim :]
    tasks = [env.engine.task(i) for i in range(6)]
    want = Encoder(enc.config, enc.state_dict()).embed_batch(CDFABatch.from_cdfas(tasks))
    np.testing.assert_array_equal(cached.numpy(), want)
    features = trunk(td.clone())["features"]  # with gradients: through the torch encoder
    torch.testing.assert_close(features[:, -enc.encoder_dim :], cached, rtol=1e-5, atol=1e-5)
    features.pow(2).sum().backward()
    assert enc.and_node.h0.grad is not None and enc.and_node.h0.grad.abs().sum() > 0
    assert enc.gatv2.W_a.weight.grad.abs().sum() > 0
    # A weight change empties the cache: the no-grad path follows the trained weights.
    with torch.no_grad():
        enc.and_node.h0.add_(0.1)
        moved = trunk(td.clone())["features"][:, -enc.encoder_dim :]
    assert not torch.equal(moved, cached)
    fresh = Encoder(enc.config, enc.state_dict()).embed_batch(CDFABatch.from_cdfas(tasks))
    np.testing.assert_array_equal(moved.numpy(), fresh)


def test_cached_embedding_on_team_conjunctions_keeps_the_lead():
    sampler = CompositionalRADSampler(n_tokens=10, max_size=5, min_conjuncts=2)
    env = ButtonsRoomsTorchEnv(2, sampler=sampler)
    env.set_seed(1)
    task = env.reset()["agents", "task"]
    embed = CachedEmbedding(_encoder(10))
    with torch.no_grad():
        z = embed(task)
    A = env._engine.n_agents
    assert z.shape == (2, A, A, 32)
    grad = embed(task)
    torch.testing.assert_close(grad, z, rtol=1e-5, atol=1e-5)
    plain = CachedEmbedding(RadEncoder.pretrained(n_tokens=10))
    assert bool((task["n_conjuncts"] > 1).any())  # some agent draws a task
    with pytest.raises(ValueError, match="AND node"):
        plain(task)
