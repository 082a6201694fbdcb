"""The arguments every env binding shares (``rust/rad_py/src/args.rs``): one rule for caller
buffers, seeds, masks, autoreset modes and sizes, the same for every family."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rad_envs  # noqa: F401  (registers the ids)
from rad_envs.engines import BisimEngine, ButtonsRoomsEngine, LetterEngine

ENGINES = {
    "letter": (lambda n=3: LetterEngine(n), (3,), 4),
    "bisim": (lambda n=3: BisimEngine(n), (3,), 10),
    "buttons": (lambda n=3: ButtonsRoomsEngine(n, "2rooms_2agents"), (3, 2), 5),
}


@pytest.fixture(params=sorted(ENGINES))
def family(request):
    make, shape, n_actions = ENGINES[request.param]
    return make, shape, n_actions


def test_fortran_ordered_buffers_are_refused_not_misread(family):
    make, shape, _ = family
    env, twin = make(), make()
    env.reset(seed=1)
    twin.reset(seed=1)
    actions = np.zeros(shape, np.int64)
    buffers = env.make_buffers()
    name = max((k for k in buffers if buffers[k].ndim >= 3), key=lambda k: buffers[k].ndim)
    fortran = {**buffers, name: np.asfortranarray(buffers[name])}
    assert not fortran[name].flags.c_contiguous
    with pytest.raises(ValueError, match=rf'buffers\["{name}"\].*C-contiguous'):
        env.step_into(actions, fortran)
    with pytest.raises(ValueError, match="C-contiguous"):
        env.reset_into(fortran, reset_mask=np.zeros(3, bool))
    # Refused calls changed nothing: the env still steps as its twin.
    out, ref = env.step(actions), twin.step(actions)
    for k in ref:
        np.testing.assert_array_equal(out[k], ref[k])


def test_the_issue_example_of_a_fortran_step_into():
    e = gym.make_vec("RadLetter-v0", num_envs=3)
    e.reset(seed=1)
    b = {k: np.asfortranarray(v) for k, v in e.make_buffers().items()}
    with pytest.raises(ValueError, match="C-contiguous"):
        e.step_into(np.array([1, 2, 3]), b)


def swapped(b, k):
    """The buffer in the other byte order (one-byte dtypes have none: another dtype then)."""
    if b[k].itemsize == 1:
        return b[k].astype(np.float64)
    return b[k].astype(b[k].dtype.newbyteorder())


@pytest.mark.parametrize(
    "mutate, error, match",
    [
        (swapped, (TypeError, ValueError), "byte order|dtype"),
        (lambda b, k: b[k][..., :-1] if b[k].ndim > 1 else b[k][:-1], ValueError, "shape"),
        (lambda b, k: np.lib.stride_tricks.as_strided(b[k]), ValueError, "read-only"),
        (lambda b, k: b[k].astype(np.float64), TypeError, "dtype"),
    ],
)
def test_every_caller_buffer_follows_one_rule(family, mutate, error, match):
    make, shape, _ = family
    env = make()
    env.reset(seed=0)
    buffers = env.make_buffers(final=False)  # no same-step autoreset: no final observations
    for name in buffers:
        bad = mutate(buffers, name)
        if match == "read-only":
            bad.flags.writeable = False
        with pytest.raises(error, match=match):
            env.step_into(np.zeros(shape, np.int64), {**buffers, name: bad})


def test_unaligned_buffers_are_refused():
    env = LetterEngine(2)
    env.reset(seed=0)
    buffers = env.make_buffers()
    raw = np.zeros(buffers["reward"].nbytes + 1, np.uint8)
    unaligned = raw[1:].view(np.float32)
    assert not unaligned.flags.aligned
    with pytest.raises(ValueError, match="aligned"):
        env.step_into(np.zeros(2, np.int64), {**buffers, "reward": unaligned})


@pytest.mark.parametrize(
    "make",
    [
        lambda n: LetterEngine(n),
        lambda n: BisimEngine(n),
        lambda n: ButtonsRoomsEngine(n),
        lambda n: gym.make_vec("RadLetter-v0", num_envs=n),
        lambda n: gym.make_vec("RadBisim-v0", num_envs=n),
        lambda n: gym.make_vec("RadToken-v0", num_envs=n),
    ],
)
@pytest.mark.parametrize("n", [0, 10**10, 2**20 + 1])
def test_batch_sizes_are_bounded(make, n):
    with pytest.raises(ValueError, match="num_envs"):
        make(n)


MODES = {
    "next_step": gym.vector.AutoresetMode.NEXT_STEP,
    "NextStep": gym.vector.AutoresetMode.NEXT_STEP,
    "same_step": gym.vector.AutoresetMode.SAME_STEP,
    "SameStep": gym.vector.AutoresetMode.SAME_STEP,
    "disabled": gym.vector.AutoresetMode.DISABLED,
}


@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("env_id", ["RadLetter-v0", "RadBisim-v0", "RadToken-v0"])
def test_every_vector_env_takes_both_spellings_of_the_autoreset_mode(env_id, mode):
    env = gym.make_vec(env_id, num_envs=2, autoreset_mode=mode)
    assert env.autoreset_mode is MODES[mode]
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec(env_id, num_envs=2, autoreset_mode="sometimes")


def test_seeds_and_masks(family):
    make, shape, _ = family
    env = make()
    with pytest.raises(ValueError, match="seed: must be >= 0"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="one seed per env"):
        env.reset(seed=[1, 2])
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=1.5)
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=True)
    env.reset(seed=[1, None, np.uint64(3)])
    with pytest.raises(ValueError, match=r"reset_mask: expected shape \(3,\)"):
        env.reset(reset_mask=np.ones(4, bool))
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(reset_mask=[0, 2, 1])
    env.reset(reset_mask=[True, False, 1])
    with pytest.raises(ValueError, match="autoreset_mode"):
        env.step(np.zeros(shape, np.int64), "sometimes")


@pytest.mark.parametrize("env_id", ["RadLetter-v0", "RadBisim-v0"])
def test_seeds_take_every_value_up_to_2_64_minus_1(env_id):
    from rad_envs import RADSampler

    env = gym.make(env_id)
    for seed in (2**63 - 1, 2**63, 2**64 - 2, 2**64 - 1):
        a, _ = env.reset(seed=seed)
        b, _ = env.reset(seed=seed)
        leaves = gym.spaces.utils.flatten(env.observation_space, a)
        np.testing.assert_array_equal(leaves, gym.spaces.utils.flatten(env.observation_space, b))
    vec = LetterEngine(2)
    vec.reset(seed=[2**64 - 2, 2**64 - 1])
    assert RADSampler().sample(2**64 - 1) == RADSampler().sample(2**64 - 1)
    for bad, err, msg in [(2**64, ValueError, "at most 2\\*\\*64-1"), (-1, ValueError, ">= 0")]:
        with pytest.raises(err, match=f"seed: must be {msg}"):
            env.reset(seed=bad)
        with pytest.raises(err, match=f"seed: must be {msg}"):
            vec.reset(seed=[0, bad])
        with pytest.raises(err, match=f"seed: must be {msg}"):
            RADSampler().sample(bad)
    with pytest.raises(TypeError, match="seed"):
        vec.reset(seed=True)
