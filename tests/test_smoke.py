"""Smoke tests of an installed rad_envs: what a newcomer runs first, on the core install plus the
``embedding`` and ``pettingzoo`` extras.

``make test-wheel`` runs them (``-m smoke``) in a fresh virtualenv holding only the built wheel,
its dependencies from PyPI and pytest, with no cargo on ``PATH``; the full suite runs them too.
This file needs nothing else: no hypothesis, no torch, no helper module of ``tests/``.
"""  # noqa: D205

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rad_envs
from rad_envs import DFA, RADSampler

pytestmark = pytest.mark.smoke

GYM_IDS = ["RadBisim-v0", "RadLetter-v0", "RadToken-v0"]

#: Run before a snippet in a fresh interpreter: the packages of ``HIDDEN`` look uninstalled
#: (``find_spec`` gives None, ``import`` raises ``ModuleNotFoundError``), as in an install without
#: their extra.
HIDE = """
import sys
HIDDEN = set(sys.argv[1].split(","))
class _Hide:
    def __init__(self, inner):
        self.inner = inner
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in HIDDEN:
            return None
        find = getattr(self.inner, "find_spec", None)
        return None if find is None else find(name, path, target)
    def __getattr__(self, attr):
        return getattr(self.inner, attr)
sys.meta_path[:] = [_Hide(f) for f in sys.meta_path]
"""


def test_the_extension_and_the_dfa_engine():
    d = DFA([[1, 0], [1, 1]], [False, True])
    assert d.accepts([1, 0]) and not d.accepts([1, 1])
    assert d.advance(0).reward() == 1
    batch = RADSampler().sample_batch(8, seed=0)
    assert batch.transitions.shape[0] == 8 and batch.n_tokens == 10
    again = RADSampler().sample_batch(8, seed=0)
    np.testing.assert_array_equal(batch.transitions, again.transitions)


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_every_gymnasium_id_passes_check_env_and_steps_as_a_native_vector_env(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)
    venv = gym.make_vec(env_id, num_envs=4)
    obs, _ = venv.reset(seed=0)
    for _ in range(20):
        obs, reward, *_ = venv.step(venv.action_space.sample())
    assert venv.observation_space.contains(obs) and reward.shape == (4,)


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_the_shipped_encoder_embeds_every_id(env_id):
    from rad_envs.embedding import RadEmbeddingWrapper

    env = RadEmbeddingWrapper(gym.make(env_id))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.cache.encoder.name == "rad-12"  # the weights came with the package


def test_pettingzoo_buttons_and_rooms_with_embeddings():
    from pettingzoo.test import parallel_api_test

    from rad_envs.pettingzoo import buttons_rooms_v0
    from rad_envs.pettingzoo.embedding import RadEmbeddingParallelWrapper

    parallel_api_test(buttons_rooms_v0.parallel_env(), num_cycles=20)
    par = RadEmbeddingParallelWrapper(buttons_rooms_v0.parallel_env())
    obs, _ = par.reset(seed=0)
    assert obs["agent_0"]["task"].shape == (2, 32)


def test_the_command_line_answers():
    out = subprocess.run(
        [sys.executable, "-m", "rad_envs", "--help"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "train" in out.stdout and "record" in out.stdout


# What a user without an extra runs, and the extra the message must name.
MISSING = [
    ("safetensors", "from rad_envs.embedding import Encoder; Encoder.pretrained()", "embedding"),
    (
        "safetensors",
        "import gymnasium as gym, rad_envs\n"
        "from rad_envs.embedding import RadEmbeddingWrapper\n"
        "RadEmbeddingWrapper(gym.make('RadLetter-v0'))",
        "embedding",
    ),
    ("pettingzoo", "import rad_envs.pettingzoo", "pettingzoo"),
    ("torchrl,torch", "import rad_envs.torchrl", "torchrl"),
    ("torchrl,torch", "import rad_envs.train", "torchrl"),
    ("stable_baselines3", "import rad_envs.sb3", "sb3"),
    ("rerun", "import rad_envs.rerun", "rerun"),
    ("dfa", "from rad_envs import DFA, interop; interop.to_dfa(DFA([[0]], [True]))", "interop"),
]


@pytest.mark.parametrize(("hidden", "code", "extra"), MISSING, ids=[m[1][:40] for m in MISSING])
def test_a_missing_package_names_its_extra(hidden, code, extra):
    out = subprocess.run(
        [sys.executable, "-c", HIDE + code, hidden], capture_output=True, text=True, timeout=120
    )
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith(("ImportError", "ModuleNotFoundError")), out.stderr
    assert f"pip install 'rad_envs[{extra}]'" in last, out.stderr


def test_the_installed_package_is_the_one_imported():
    # Under `make test-wheel` this is the wheel's copy in the fresh venv; in a checkout, the
    # in-place build. Either way the extension sits beside the package it belongs to.
    from pathlib import Path

    core = Path(rad_envs._core.__file__)
    assert core.parent == Path(rad_envs.__file__).parent and core.name.endswith(".abi3.so")
