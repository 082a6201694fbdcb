"""The game head's symmetric term: it starts as the authors' head, changes no embedding, survives
saving, restriction and widening, and is what a head-only (frozen encoder) pretraining trains."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from test_train_pretrain import TINY  # noqa: E402

from rad_envs import ReachAvoidSampler  # noqa: E402
from rad_envs.embedding import Encoder  # noqa: E402
from rad_envs.embedding.encoder import SYMMETRIC_HEAD_WEIGHT, weight_schema  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.train import pretrain as P  # noqa: E402


@pytest.fixture()
def pair():
    return ReachAvoidSampler(n_tokens=6).sample_batch(64, seed=1), ReachAvoidSampler(
        n_tokens=6
    ).sample_batch(64, seed=2)


def _random(enc: RadEncoder, seed: int) -> RadEncoder:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in enc.parameters():
            p.copy_(torch.randn(p.shape, generator=g))
    return enc


def test_the_authors_head_is_antisymmetric_and_the_symmetric_term_is_not(pair):
    enc = _random(RadEncoder(6, symmetric_head=True), 0)
    with torch.no_grad():
        zl, zr = enc(pair[0]), enc(pair[1])
        b, u = enc.policy_head.bias, enc.policy_head_sym.weight
        both = enc.logits(zl, zr) + enc.logits(zr, zl)
        # swapping the DFAs negates the authors' pair-dependent term, W(l - r)
        torch.testing.assert_close(both, 2 * b + 2 * (zl + zr) @ u.T)
        enc.policy_head_sym.weight.zero_()
        torch.testing.assert_close(enc.logits(zl, zr) + enc.logits(zr, zl), (2 * b).expand(64, 6))


def test_an_added_symmetric_term_starts_at_zero_and_changes_no_embedding(pair, tmp_path):
    enc = _random(RadEncoder(6, and_node=True), 3)
    sym = enc.with_symmetric_head()
    assert sym.config.symmetric_head and not enc.config.symmetric_head
    assert torch.count_nonzero(sym.policy_head_sym.weight) == 0
    with torch.no_grad():
        zl, zr = enc(pair[0]), enc(pair[1])
        assert torch.equal(sym(pair[0]), zl)
        assert torch.equal(sym.logits(zl, zr), enc.logits(zl, zr))
    with pytest.raises(ValueError, match="symmetric_head"):
        sym.with_symmetric_head()
    _random(sym, 4)
    path = tmp_path / "sym.safetensors"
    sym.save(path)
    back = RadEncoder.load(path)
    assert back.config == sym.config
    assert set(back.state_dict()) == set(weight_schema(sym.config))
    assert torch.equal(back.policy_head_sym.weight, sym.policy_head_sym.weight)
    # the numpy encoder reads the same file (the head is not its business) and agrees
    with torch.no_grad():
        np.testing.assert_allclose(
            Encoder.load(path).embed(pair[0]), back(pair[0]).numpy(), rtol=1e-5, atol=1e-6
        )
    # dropping the term gives the authors' head back, weights and all
    plain = back.without_symmetric_head()
    assert not plain.config.symmetric_head and plain.policy_head_sym is None
    assert all(torch.equal(v, sym.state_dict()[k]) for k, v in plain.state_dict().items())
    with pytest.raises(ValueError, match="symmetric_head"):
        plain.without_symmetric_head()


def test_restriction_and_widening_keep_a_row_of_the_symmetric_term_per_token():
    enc = _random(RadEncoder(6, symmetric_head=True), 5)
    small = enc.restricted(4)
    assert small.config.symmetric_head
    assert torch.equal(small.policy_head_sym.weight, enc.policy_head_sym.weight[:4])
    wide = P.widen_tokens(small, 6, seed=0)
    assert wide.config.symmetric_head
    assert torch.equal(wide.policy_head_sym.weight[:4], small.policy_head_sym.weight)
    torch.testing.assert_close(
        wide.policy_head_sym.weight[4:], small.policy_head_sym.weight[:2], rtol=0.1, atol=0.1
    )


def test_head_only_pretraining_trains_the_head_and_leaves_the_embeddings(tmp_path):
    path = tmp_path / "start.safetensors"
    start = _random(RadEncoder(4), 6)
    with torch.no_grad():
        start.policy_head.weight.mul_(0.01)  # a game policy near uniform, as a fresh head's
    start.save(path)
    cfg = {**TINY, "total_frames": 2 * 512, "init": str(path)}
    run = P.pretrain(P.PretrainConfig(**cfg, symmetric_head=True, freeze_encoder=True))
    out, before = run.encoder.state_dict(), RadEncoder.load(path).state_dict()
    for name, w in before.items():
        if name.startswith("policy_head"):
            assert not torch.equal(out[name], w), name
        else:
            assert torch.equal(out[name], w), name
    assert torch.count_nonzero(out[SYMMETRIC_HEAD_WEIGHT]) > 0
    with pytest.raises(ValueError, match="freeze_encoder: needs init"):
        P.PretrainConfig(**TINY, freeze_encoder=True).validate()
