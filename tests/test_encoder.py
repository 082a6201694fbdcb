import re
import struct

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

import reference_encoder as ref  # noqa: E402

from rad_envs import (  # noqa: E402
    DFA,
    DFABatch,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
    _core,  # noqa: E402
)
from rad_envs.embedding.encoder import KERNEL_WEIGHTS  # noqa: E402
from rad_envs.torchrl.encoder import EPS, RadEncoder  # noqa: E402

BACKENDS = ["torch", "rust"]


def _encoder(seed=0, scale=1.0, backend="auto", **kw):
    torch.manual_seed(seed)
    enc = RadEncoder(**kw)
    enc.backend = backend
    if scale != 1.0:
        with torch.no_grad():
            for p in enc.parameters():
                p.mul_(scale)
    return enc.eval()


def _mixed_batch(n_each=6, seed=0):
    dfas = []
    for i, s in enumerate(
        [
            RADSampler(),
            ReachSampler(),
            ReachAvoidSampler(),
            ParitySampler(),
            ReachAvoidRedemptionSampler(),
            RADSampler(min_size=11, max_size=20, p=None),
        ]
    ):
        dfas += [s.sample(seed * 1000 + 17 * i + j) for j in range(n_each)]
    dfas += [DFA([[0] * 10], [True]), DFA([[0] * 10], [False])]  # the trivial DFAs
    return dfas


def test_parameter_shapes_and_counts_match_the_jax_encoder():
    enc = RadEncoder()
    shapes = {k: tuple(v.shape) for k, v in enc.state_dict().items()}
    # torch Linear stores [out, in]: the transposes of the JAX kernels
    # (docs/semantics.md#encoder-architecture)
    assert shapes == {
        "linear_h.weight": (64, 4),
        "linear_e.weight": (64, 18),
        "gatv2.W_a.weight": (256, 320),
        "gatv2.W_m.weight": (256, 192),
        "gatv2.a.weight": (1, 64),
        "g_embed.weight": (32, 64),
        "policy_head.weight": (10, 32),
        "policy_head.bias": (10,),
    }
    assert sum(p.numel() for p in enc.encoder_parameters()) == 134_592
    assert sum(p.numel() for p in enc.parameters()) == 134_922


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_matches_the_reference_transliteration_of_the_jax_encoder(scale, backend):
    enc = _encoder(seed=1, scale=scale, backend=backend)
    dfas = _mixed_batch()
    batch = DFABatch.from_dfas(dfas, max_states=20)
    with torch.no_grad():
        z = enc(batch).double().numpy()
    params = ref.params_of(enc)
    for i, d in enumerate(batch):
        rows = d.n_states + 2  # keep two padding states (the reference is O(S²) per round)
        t, acc = batch.transitions[i, :rows].astype(np.int64), batch.accepting[i, :rows]
        want = ref.encode(params, ref.to_graph(t, acc, d.n_states))
        np.testing.assert_allclose(z[i], want, rtol=1e-4, atol=1e-4 * scale)


@pytest.mark.parametrize("backend", BACKENDS)
def test_max_rounds_caps_rounds_like_the_jitted_jax_encoder(backend):
    enc = _encoder(seed=2, max_rounds=10, backend=backend)
    batch = RADSampler(min_size=11, max_size=20, p=None).sample_batch(6, seed=3)
    assert batch.n_states.max() > 10
    with torch.no_grad():
        z = enc(batch).double().numpy()
    params = ref.params_of(enc)
    for i in range(len(batch)):
        g = ref.to_graph(
            batch.transitions[i].astype(np.int64), batch.accepting[i], int(batch.n_states[i])
        )
        np.testing.assert_allclose(z[i], ref.encode(params, g, max_size=10), atol=1e-4)


def test_inputs_dfa_list_batch_and_observation_give_the_same_embeddings():
    enc = _encoder()
    dfas = _mixed_batch(2)
    batch = DFABatch.from_dfas(dfas, max_states=20)
    with torch.no_grad():
        z = enc(batch)
        assert z.shape == (len(dfas), 32) and z.dtype == torch.float32
        torch.testing.assert_close(enc(dfas), z, rtol=0, atol=1e-6)
        torch.testing.assert_close(enc(dfas[3]), z[3:4], rtol=0, atol=1e-6)
        obs = {
            "transitions": batch.transitions.reshape(2, -1, 20, 10),
            "accepting": batch.accepting.reshape(2, -1, 20),
            "n_states": batch.n_states.reshape(2, -1),
        }
        torch.testing.assert_close(enc(obs), z.reshape(2, -1, 32), rtol=0, atol=1e-6)
        tobs = {k: torch.from_numpy(v) for k, v in obs.items()}
        torch.testing.assert_close(enc(tobs), z.reshape(2, -1, 32), rtol=0, atol=1e-6)
        single = {k: v[0, 0] for k, v in obs.items()}
        assert enc(single).shape == (32,)


@pytest.mark.parametrize("backend", BACKENDS)
def test_batch_permutation_and_padding_invariance(backend):
    enc = _encoder(seed=3, backend=backend)
    dfas = _mixed_batch(3, seed=5)
    with torch.no_grad():
        z = enc(DFABatch.from_dfas(dfas, max_states=20))
        perm = np.random.default_rng(0).permutation(len(dfas))
        zp = enc(DFABatch.from_dfas([dfas[i] for i in perm], max_states=40))
        torch.testing.assert_close(zp, z[perm], rtol=0, atol=1e-6)
        # chunking the batch does not change the result
        enc.chunk_size = 5
        torch.testing.assert_close(enc(DFABatch.from_dfas(dfas)), z, rtol=0, atol=1e-6)


def _relabelled_copy(d: DFA, rng) -> DFA:
    """A bisimilar DFA with twice the states: every state duplicated, ids shuffled."""
    t, acc, n = d.transitions, d.accepting, d.n_states
    big = np.zeros((2 * n, t.shape[1]), np.int64)
    for q in range(2 * n):
        for a in range(t.shape[1]):
            target = t[q % n, a]
            big[q, a] = target + n * int(rng.integers(2))  # either copy of the successor
        if acc[q % n]:
            big[q] = q  # accepting states stay sinks
    perm = rng.permutation(2 * n)
    relabelled = np.empty_like(big)
    relabelled[perm] = perm[big]
    return DFA(relabelled, np.concatenate([acc, acc])[np.argsort(perm)], start=int(perm[0]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_bisimilar_pairs_have_distance_exactly_zero(backend):
    enc = _encoder(seed=4, backend=backend)
    rng = np.random.default_rng(1)
    dfas = _mixed_batch(3, seed=7)
    copies = [_relabelled_copy(d, rng) for d in dfas]
    assert all(c.n_states == 2 * d.n_states for c, d in zip(copies, dfas, strict=True))
    assert all(c == d for c, d in zip(copies, dfas, strict=True))  # bisimilar
    with torch.no_grad():
        z = enc(dfas + copies)
        left, right = z[: len(dfas)], z[len(dfas) :]
        assert torch.equal(enc.distance(left, right), torch.zeros(len(dfas)))
        # separate calls on single DFAs agree too
        assert float(enc.distance(enc(dfas[0]), enc(copies[0]))) == 0.0
        # the value (JAX distance) keeps eps in the outer norm
        torch.testing.assert_close(enc.value(left, right), torch.full((len(dfas),), EPS**0.5))


def test_distance_is_eq_2():
    a = torch.tensor([[3.0, 4.0], [1.0, 0.0]])
    b = torch.tensor([[6.0, 8.0], [0.0, 2.0]])
    d = RadEncoder.distance(a, b)
    torch.testing.assert_close(d, torch.tensor([0.0, 2**0.5]), atol=1e-6, rtol=0)


def test_backends_agree_and_auto_picks_rust_without_gradients():
    enc = _encoder(seed=9)
    batch = DFABatch.from_dfas(_mixed_batch(4, seed=3), max_states=20)
    with torch.no_grad():
        enc.backend = "torch"
        zt = enc(batch)
        enc.backend = "rust"
        zr = enc(batch)
    torch.testing.assert_close(zr, zt, rtol=0, atol=2e-5)
    enc.backend = "auto"
    with torch.no_grad():
        assert torch.equal(enc(batch), zr)  # the kernel
    z = enc(batch)  # gradients needed: torch
    assert z.requires_grad
    torch.testing.assert_close(z.detach(), zt, rtol=0, atol=1e-6)
    # the kernel follows in-place weight updates
    with torch.no_grad():
        enc.g_embed.weight.mul_(2)
        torch.testing.assert_close(enc(batch), 2 * zr, rtol=1e-6, atol=1e-6)


def test_greedy_action_is_the_argmax_of_the_head_on_the_difference():
    enc = _encoder(seed=5)
    pairs = RADSampler().sample_batch(8, seed=0), RADSampler().sample_batch(8, seed=1)
    with torch.no_grad():
        zl, zr = enc(pairs[0]), enc(pairs[1])
        want = (zl - zr) @ enc.policy_head.weight.T + enc.policy_head.bias
        act = enc.greedy_action(pairs[0], pairs[1])
        assert act.dtype == torch.int64 and act.shape == (8,)
        assert torch.equal(act, want.argmax(-1))
        assert torch.equal(enc.greedy_action(zl, zr), act)


def test_gradients_flow_to_every_parameter():
    enc = _encoder(seed=6).train()
    batch = DFABatch.from_dfas(_mixed_batch(2), max_states=20)
    z = enc(batch)
    loss = enc.value(z[:-1], z[1:]).sum() + enc.logits(z[:-1], z[1:]).logsumexp(-1).sum()
    loss.backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_inputs_raise_clear_errors(backend):
    enc = _encoder(backend=backend)
    wide = RADSampler(n_tokens=12).sample_batch(2, seed=0)
    with pytest.raises(ValueError, match="12 tokens, the encoder was built for 10"):
        enc(wide)
    batch = RADSampler().sample_batch(2, seed=0)
    obs = {"transitions": batch.transitions.astype(np.int64), "accepting": batch.accepting}
    obs["n_states"] = batch.n_states
    with pytest.raises(TypeError, match="transitions: expected dtype uint8"):
        enc(obs)
    with pytest.raises(KeyError, match="n_states"):
        enc({"transitions": batch.transitions, "accepting": batch.accepting})
    with pytest.raises(TypeError, match="expected a DFA"):
        enc("not a dfa")
    with pytest.raises(ValueError, match="n_tokens"):
        RadEncoder(n_tokens=0)


# --------------------------------------------------------------------------- checkpoints


def _packb(obj) -> bytes:
    """A tiny msgpack writer for the subset flax emits (maps, str, arrays as ext type 1)."""
    if isinstance(obj, dict):
        out = bytes([0x80 | len(obj)]) if len(obj) < 16 else b"\xde" + struct.pack(">H", len(obj))
        for k, v in obj.items():
            out += _packb(k) + _packb(v)
        return out
    if isinstance(obj, str):
        raw = obj.encode()
        return (bytes([0xA0 | len(raw)]) if len(raw) < 32 else b"\xd9" + bytes([len(raw)])) + raw
    if isinstance(obj, list | tuple):
        out = bytes([0x90 | len(obj)])
        return out + b"".join(_packb(x) for x in obj)
    if isinstance(obj, int):
        assert 0 <= obj < 0x10000
        return bytes([obj]) if obj < 128 else b"\xcd" + struct.pack(">H", obj)
    if isinstance(obj, bytes):
        return b"\xc6" + struct.pack(">I", len(obj)) + obj
    if isinstance(obj, np.ndarray):
        payload = _packb([list(obj.shape), obj.dtype.name, obj.tobytes()])
        return b"\xc9" + struct.pack(">I", len(payload)) + b"\x01" + payload
    raise TypeError(type(obj))


def test_from_jax_msgpack_reads_the_flax_layout(tmp_path):
    src = _encoder(seed=7)

    def kernel(m):
        return m.weight.detach().numpy().T.copy()

    tree = {
        "params": {
            "encoder": {
                "g_embed": {"kernel": kernel(src.g_embed)},
                "gatv2": {
                    "W_a": {"kernel": kernel(src.gatv2.W_a)},
                    "W_m": {"kernel": kernel(src.gatv2.W_m)},
                    "a": {"kernel": kernel(src.gatv2.a)},
                },
                "linear_e": {"kernel": kernel(src.linear_e)},
                "linear_h": {"kernel": kernel(src.linear_h)},
            },
            "policy_head": {
                "bias": src.policy_head.bias.detach().numpy().copy(),
                "kernel": kernel(src.policy_head),
            },
        }
    }
    path = tmp_path / "weights.msgpack"
    path.write_bytes(_packb(tree))
    enc = RadEncoder.from_jax_msgpack(path)
    for k, v in src.state_dict().items():
        assert torch.equal(enc.state_dict()[k], v), k


def test_save_load_round_trip(tmp_path):
    enc = _encoder(seed=8, max_rounds=7)
    enc.save(tmp_path / "enc.safetensors", metadata={"note": "test"})
    back = RadEncoder.load(tmp_path / "enc.safetensors")
    assert back.config == enc.config and back.metadata == {"note": "test"}
    for k, v in enc.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k
    batch = RADSampler().sample_batch(16, seed=2)
    with torch.no_grad():
        assert torch.equal(back(batch), enc(batch))


def test_the_shipped_encoder():
    from rad_envs.train.evaluate import evaluate_class

    enc = RadEncoder.pretrained("rad-paper")
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())
    assert enc.metadata["trained_by"].startswith("rad-envs pretrain --steps 1000000 --seed 0")
    res = evaluate_class(enc, "RAD", RADSampler(), n=1000, seed=5)
    assert res.accepted > 0.8 and res.rejected < 0.01  # the random policy solves about 45%
    assert res.bisimilar_zero == 1000 and res.collisions == 0


def _saved_encoder(tmp_path, change):
    """The shipped default encoder saved to ``tmp_path`` with ``change(weights)`` applied."""
    import json

    from safetensors.numpy import load_file, save_file

    from rad_envs.embedding.encoder import SHIPPED, shipped_path

    src = shipped_path("rad-12")
    weights = load_file(src)
    change(weights)
    path = tmp_path / f"{SHIPPED['rad-12']}.safetensors"
    save_file(weights, path)
    path.with_suffix(".json").write_text(
        json.dumps(json.loads(src.with_suffix(".json").read_text()))
    )
    return path


BAD_WEIGHTS = {
    "transposed": (
        lambda w: w.update({"g_embed.weight": w["g_embed.weight"].T.copy()}),
        "g_embed.weight: expected shape (32, 64)",
    ),
    "flattened": (
        lambda w: w.update({"linear_e.weight": w["linear_e.weight"].reshape(-1)}),
        "linear_e.weight: expected shape",
    ),
    "nan": (
        lambda w: w["gatv2.W_a.weight"].__setitem__((0, 0), np.nan),
        "gatv2.W_a.weight: weights must be finite",
    ),
    "inf": (
        lambda w: w["policy_head.bias"].__setitem__(0, np.inf),
        "policy_head.bias: weights must be finite",
    ),
    "int dtype": (
        lambda w: w.update({"gatv2.a.weight": w["gatv2.a.weight"].astype(np.int32)}),
        "gatv2.a.weight: expected floating-point",
    ),
    "missing": (lambda w: w.pop("linear_h.weight"), "missing ['linear_h.weight']"),
    "unknown": (
        lambda w: w.update({"extra.weight": np.zeros(3, np.float32)}),
        "unknown tensors ['extra.weight']",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_WEIGHTS))
def test_weights_are_checked_against_one_schema_at_load(tmp_path, case):
    # The numpy Encoder and torch's RadEncoder.load refuse the same files, naming the tensor.
    from rad_envs.embedding import Encoder

    change, message = BAD_WEIGHTS[case]
    path = _saved_encoder(tmp_path, change)
    with pytest.raises(ValueError, match=re.escape(message)):
        Encoder.load(path)
    if case != "missing":  # torch's strict load_state_dict names a missing tensor itself
        with pytest.raises(ValueError, match=re.escape(message)):
            RadEncoder.load(path)
    else:
        with pytest.raises((ValueError, RuntimeError), match="linear_h.weight"):
            RadEncoder.load(path)


def test_kernel_takes_exact_shapes_and_finite_weights():
    from rad_envs.embedding import Encoder

    enc = Encoder.pretrained()
    c = enc.config
    arrays = [np.ascontiguousarray(enc.weights[k].T) for k in KERNEL_WEIGHTS]
    args = (c.n_tokens, c.hidden_dim, c.n_heads, c.encoder_dim, c.max_rounds)
    _core.Encoder(*args, *arrays)  # the right weights
    flat = [a.reshape(-1) if i == 5 else a for i, a in enumerate(arrays)]
    with pytest.raises(ValueError, match="g_embed: expected shape"):
        _core.Encoder(*args, *flat)
    arrays[2] = arrays[2].copy()
    arrays[2][1, 1] = np.nan
    with pytest.raises(ValueError, match="w_a.*finite"):
        _core.Encoder(*args, *arrays)
