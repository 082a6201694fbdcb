"""The AND-node encoder: one encoder for DFAs and conjunctions (docs/encoder.md#the-and-node)."""

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

import reference_encoder as ref  # noqa: E402
from test_encoder import _mixed_batch, _relabelled_copy  # noqa: E402

from rad_envs import (  # noqa: E402
    CDFA,
    DFA,
    CDFABatch,
    CompositionalParitySampler,
    CompositionalRADSampler,
    CompositionalReachAvoidRedemptionSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    DFABatch,
    _core,
)
from rad_envs.embedding import Encoder  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402

BACKENDS = ["torch", "rust"]
CLASSES = {
    "rad": CompositionalRADSampler,
    "reach": CompositionalReachSampler,
    "reach_avoid": CompositionalReachAvoidSampler,
    "parity": CompositionalParitySampler,
    "reach_avoid_redemption": CompositionalReachAvoidRedemptionSampler,
}


def _encoder(seed=0, backend="auto", **kw):
    torch.manual_seed(seed)
    enc = RadEncoder(and_node=True, **kw)
    enc.backend = backend
    return enc.eval()


def _conjunctions(n_each=4, seed=0):
    out = []
    for i, cls in enumerate(CLASSES.values()):
        b = cls().sample_batch(n_each, seed=seed * 100 + i)
        out += [b.get(j) for j in range(len(b))]
    rad = CompositionalRADSampler()
    out += [CDFA([], n_tokens=10), CDFA([DFA([[0] * 10], [False])])]  # accept all, reject
    out += [rad.sample(seed + 50) & rad.sample(seed + 51)]
    return out


def test_and_node_parameters_are_two_vectors_in_the_schema():
    plain, enc = RadEncoder(), RadEncoder(and_node=True)
    extra = {k: tuple(v.shape) for k, v in enc.state_dict().items() if k not in plain.state_dict()}
    assert extra == {"and_node.h0": (64,), "and_node.edge": (64,)}
    assert sum(p.numel() for p in enc.encoder_parameters()) == 134_592 + 128
    assert enc.config.and_node and not plain.config.and_node
    assert all(p.abs().sum() > 0 for p in enc.and_node.parameters())  # initialised


@pytest.mark.parametrize("backend", BACKENDS)
def test_conjunctions_match_the_reference(backend):
    enc = _encoder(seed=1, backend=backend)
    tasks = _conjunctions()
    with torch.no_grad():
        z = enc(tasks).double().numpy()
    params = ref.params_of(enc)
    for i, c in enumerate(tasks):
        conjuncts = c.conjuncts or [DFA([[0] * 10], [True])]
        graphs = []
        for d in conjuncts:
            b = DFABatch.from_dfas([d])
            graphs.append(
                ref.to_graph(b.transitions[0].astype(np.int64), b.accepting[0], d.n_states)
            )
        want = ref.encode_conjunction(params, graphs)
        np.testing.assert_allclose(z[i], want, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_dfa_is_the_conjunction_of_one(backend):
    enc = _encoder(seed=2, backend=backend)
    dfas = _mixed_batch(2)
    with torch.no_grad():
        z = enc(dfas)
        zc = enc([CDFA([d]) for d in dfas])
        mixed = enc([CDFA([d]) if i % 2 else d for i, d in enumerate(dfas)])
    # Within one backend the same computation: identical (torch chunking differs: close).
    tol = 0 if backend == "rust" else 1e-6
    torch.testing.assert_close(zc, z, rtol=0, atol=tol)
    torch.testing.assert_close(mixed, z, rtol=0, atol=tol)
    # The AND node changes the readout: not the initial state's.
    plain = RadEncoder()
    plain.load_state_dict({k: v for k, v in enc.state_dict().items() if "and_node" not in k})
    with torch.no_grad():
        assert not torch.allclose(plain(dfas), z)


def test_backends_agree_and_gradients_reach_the_and_node():
    enc = _encoder(seed=3)
    batch = CDFABatch.from_cdfas(_conjunctions(5, seed=2))
    with torch.no_grad():
        enc.backend = "torch"
        zt = enc(batch)
        enc.backend = "rust"
        zr = enc(batch)
    torch.testing.assert_close(zr, zt, rtol=0, atol=2e-5)
    enc.backend = "auto"
    z = enc(batch)  # with gradients: torch, message passing in Rust
    torch.testing.assert_close(z.detach(), zt, rtol=0, atol=2e-5)
    z.square().sum().backward()
    for name, p in enc.named_parameters():
        if not name.startswith("policy_head"):
            assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("backend", BACKENDS)
def test_permuted_and_bisimilar_conjuncts_embed_at_distance_zero(backend):
    enc = _encoder(seed=4, backend=backend)
    rng = np.random.default_rng(0)
    tasks = [c for c in _conjunctions(4, seed=3) if c.n_conjuncts >= 1]
    variants = []
    for c in tasks:
        parts = [_relabelled_copy(d, rng) for d in c.conjuncts]
        parts += [parts[0], DFA([[0] * 10], [True])]  # a duplicate, a trivial conjunct
        order = rng.permutation(len(parts))
        variants.append(CDFA([parts[j] for j in order]))
    assert variants == tasks
    assert sum(c.n_conjuncts > 1 for c in tasks) >= 5
    with torch.no_grad():
        z, zv = enc(tasks), enc(variants)
        assert torch.equal(enc.distance(z, zv), torch.zeros(len(tasks)))
        # one at a time, and with the numpy Encoder, too
        assert float(enc.distance(enc(tasks[0]), enc(variants[0]))) == 0.0


def _collisions(z: np.ndarray) -> int:
    """Pairs ``i < j`` whose embeddings are ``np.allclose`` (the authors' collision test)."""
    diff = np.abs(z[:, None, :] - z[None, :, :])
    close = (diff <= 1e-8 + 1e-5 * np.abs(z[None, :, :])).all(-1)
    return int(np.triu(close, 1).sum())


@pytest.mark.parametrize("which", ["random", "rad-12"])
@pytest.mark.parametrize("name", sorted(CLASSES))
def test_no_collisions_among_distinct_conjunctions(which, name):
    if which == "random":
        enc = Encoder(_encoder(seed=5).config, _encoder(seed=5).state_dict())
    else:  # the shipped encoder's layer with an AND node
        torch_enc = RadEncoder.pretrained().with_and_node(torch.Generator().manual_seed(0))
        enc = Encoder(torch_enc.config, torch_enc.state_dict())
    batch = CLASSES[name]().sample_batch(400, seed=11)
    keys = {batch.get(i): i for i in range(len(batch))}
    distinct = sorted(keys.values())
    assert len(distinct) * (len(distinct) - 1) // 2 >= 10_000
    z = enc.embed_batch(batch)[distinct]
    assert np.isfinite(z).all()
    assert _collisions(z) == 0


def test_numpy_encoder_loads_and_node_files_and_agrees(tmp_path):
    enc = _encoder(seed=6)
    path = tmp_path / "and.safetensors"
    enc.save(path)
    back = RadEncoder.load(path)
    assert back.config.and_node
    np_enc = Encoder.load(path)
    assert np_enc.and_node and "and_node=True" in repr(np_enc)
    tasks = _conjunctions(3, seed=4)
    with torch.no_grad():
        z = enc(tasks).numpy()
    np.testing.assert_array_equal(back.embed_numpy(CDFABatch.from_cdfas(tasks)), z)
    np.testing.assert_array_equal(np_enc.embed(tasks), z)
    np.testing.assert_array_equal(np_enc.embed(tasks[2]), z[2:3])
    # the kernel pickles with its AND node
    kernel = pickle.loads(pickle.dumps(np_enc._kernel))
    assert kernel.has_and_node
    b = CDFABatch.from_cdfas(tasks)
    np.testing.assert_array_equal(
        kernel.embed_conjunctions(b.transitions, b.accepting, b.n_states, b.n_conjuncts), z
    )
    # restricting the alphabet keeps the AND node
    small = np_enc.restricted(5)
    assert small.and_node
    c5 = CompositionalReachSampler(n_tokens=5).sample_batch(4, seed=0)
    assert small.embed_batch(c5).shape == (4, 32)


def test_legacy_encoders_embed_single_dfas_as_before_and_refuse_conjunctions():
    enc = Encoder.pretrained()
    assert not enc.and_node
    dfas = _mixed_batch(2)
    z = enc.embed_batch(DFABatch.from_dfas(dfas))
    # A conjunction of one is its DFA (no AND node: the initial state's readout).
    np.testing.assert_array_equal(enc.embed([CDFA([d]) for d in dfas]), z)
    accept_all = DFABatch.from_dfas([DFA([[0] * 10], [True])])
    np.testing.assert_array_equal(enc.embed(CDFA([], n_tokens=10)), enc.embed_batch(accept_all))
    two = CompositionalRADSampler(min_conjuncts=2).sample(0)
    assert two.n_conjuncts >= 2
    with pytest.raises(ValueError, match="n_conjuncts: .*no AND node"):
        enc.embed(two)
    with pytest.raises(ValueError, match="n_conjuncts: .*no AND node"):
        RadEncoder.pretrained()([two])
    torch_enc = RadEncoder.pretrained()
    torch_enc.backend = "torch"
    with pytest.raises(ValueError, match="n_conjuncts: .*no AND node"), torch.no_grad():
        torch_enc([two])
    with pytest.raises(ValueError, match="already has an AND node"):
        _encoder().with_and_node()


def test_bad_inputs_raise_clear_errors():
    enc = Encoder(_encoder().config, _encoder().state_dict())
    c12 = CompositionalReachSampler(n_tokens=12).sample_batch(2, seed=0)
    with pytest.raises(ValueError, match="transitions: the conjunctions have 12 tokens"):
        enc.embed_batch(c12)
    with pytest.raises(ValueError, match="tasks: item 0 has 12 tokens"):
        enc.embed([c12.get(0)])
    with pytest.raises(TypeError, match="tasks: expected DFA or CDFA items, got int"):
        enc.embed([CDFA([], n_tokens=10), 3])
    k = enc._kernel
    b = CDFABatch.from_cdfas(_conjunctions(1))
    t, a, n, nc = b.transitions, b.accepting, b.n_states, b.n_conjuncts
    with pytest.raises(ValueError, match="n_conjuncts: entry 0 is 9"):
        k.embed_conjunctions(t, a, n, np.where(np.arange(len(nc)) == 0, 9, nc))
    with pytest.raises(ValueError, match="n_states"):
        k.embed_conjunctions(t, a, n[:, :1], nc)
    w = [np.zeros(s[::-1], np.float32) for s in [(64, 4), (64, 18), (256, 320), (256, 192)]]
    w += [np.zeros((64, 1), np.float32), np.zeros((64, 32), np.float32)]
    with pytest.raises(ValueError, match="and_h0, and_edge: give both"):
        _core.Encoder(10, 64, 4, 32, None, *w, np.zeros(64, np.float32))
    with pytest.raises(ValueError, match="and_edge"):
        _core.Encoder(10, 64, 4, 32, None, *w, np.zeros(64, np.float32), np.zeros(3, np.float32))
    bad = {k: v.clone() for k, v in _encoder().state_dict().items()}
    bad["and_node.h0"][0] = float("nan")
    with pytest.raises(ValueError, match="and_node.h0: weights must be finite"):
        Encoder(_encoder().config, bad)
    legacy = RadEncoder().config
    with pytest.raises(ValueError, match="and_node=True in the config"):
        Encoder(legacy, _encoder().state_dict())
