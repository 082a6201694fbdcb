"""The native vector envs (``EngineVectorEnv``) as hypothesis state machines: random sequences of
resets (all envs or a mask, with or without a seed), steps (``step`` and ``step_into`` with
buffers from ``make_buffers``) under each autoreset mode, invalid actions and steps that need a
reset, every output checked against the pure-Python references of ``tests/reference_*.py``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import reference_bisim as ref_bisim
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, precondition, rule
from reference_letter import ReferenceLetter
from test_letter import same

from rad_envs import ParitySampler, ReachAvoidSampler, ReachSampler


def row(tree, i: int):
    """Env ``i``'s part of a batched observation."""
    if isinstance(tree, dict):
        return {k: row(v, i) for k, v in tree.items()}
    return np.asarray(tree[i])


class VectorEnvMachine(RuleBasedStateMachine):
    """One vector env of ``N`` envs and one reference per env. Subclasses build the env
    (:meth:`make`) and keep the references (:meth:`ref_reset`, :meth:`ref_step`)."""

    n_actions: int

    def make(self, num_envs: int, mode: AutoresetMode):
        raise NotImplementedError

    def ref_reset(self, i: int, obs) -> None:
        """Starts env ``i``'s reference on the episode whose first observation is ``obs``."""
        raise NotImplementedError

    def ref_step(self, i: int, action: int):
        """``(obs row, reward, terminated, truncated, info)`` of env ``i``'s reference."""
        raise NotImplementedError

    def ref_obs(self, i: int):
        """Env ``i``'s current observation according to its reference."""
        raise NotImplementedError

    @initialize(
        num_envs=st.integers(1, 4), mode=st.sampled_from(list(AutoresetMode)), data=st.data()
    )
    def setup(self, num_envs, mode, data):
        self.config = data.draw(st.sampled_from(self.CONFIGS), label="config")
        self.n, self.mode = num_envs, mode
        self.env = self.make(num_envs, mode)
        self.buffers = self.env.make_buffers()
        self.started = False
        self.ended = [False] * num_envs
        self.refs: list = [None] * num_envs

    # --- resets ---------------------------------------------------------------------------

    @rule(
        seed=st.none() | st.integers(0, 2**63 - 1),
        use_mask=st.booleans(),
        data=st.data(),
    )
    def reset(self, seed, use_mask, data):
        if seed is None and not self.started:
            # An unseeded first reset draws from the OS, which hypothesis could not replay.
            seed = 0
        mask = None
        if use_mask:
            mask = np.array(data.draw(st.lists(st.booleans(), min_size=self.n, max_size=self.n)))
        if mask is not None and not self.started and not mask.all():
            with pytest.raises(ValueError, match="reset_mask"):
                self.env.reset(seed=seed, options={"reset_mask": mask})
            return
        options = None if mask is None else {"reset_mask": mask}
        obs, info = self.env.reset(seed=seed, options=options)
        assert (info["label"] == -1).all() and not info["task_changed"].any()
        chosen = np.ones(self.n, bool) if mask is None else mask
        if seed is not None and chosen.any():
            # A seeded reset gives env i the stream (seed, i): a fresh env agrees on its rows.
            twin, _ = self.make(self.n, self.mode).reset(seed=seed)
            for i in np.flatnonzero(chosen):
                same(row(obs, i), row(twin, i))
        for i in range(self.n):
            if chosen[i]:
                self.ref_reset(i, obs)
                self.ended[i] = False
            else:
                same(row(obs, i), self.ref_obs(i))
        self.started = True

    # --- steps ----------------------------------------------------------------------------

    def actions(self, data) -> np.ndarray:
        return np.array(
            data.draw(
                st.lists(st.integers(0, self.n_actions - 1), min_size=self.n, max_size=self.n),
                label="actions",
            ),
            np.int64,
        )

    def can_step(self) -> bool:
        return self.started and not (self.mode == AutoresetMode.DISABLED and any(self.ended))

    @precondition(lambda self: self.can_step())
    @rule(data=st.data())
    def step(self, data):
        actions = self.actions(data)
        self.check_step(actions, self.env.step(actions))

    @precondition(lambda self: self.can_step())
    @rule(data=st.data())
    def step_into(self, data):
        actions = self.actions(data)
        out = self.env.step_into(actions, self.buffers)
        assert out[1] is self.buffers["reward"] and out[2] is self.buffers["terminated"]
        self.check_step(actions, out)

    def check_step(self, actions, out) -> None:
        obs, reward, term, trunc, infos = out
        same_step = self.mode == AutoresetMode.SAME_STEP
        for i in range(self.n):
            if self.ended[i]:
                # NEXT_STEP: this step resets env i instead of stepping it.
                assert (reward[i], term[i], trunc[i]) == (0.0, False, False)
                assert infos["label"][i] == -1 and not infos["success"][i]
                self.ref_reset(i, obs)
                self.ended[i] = False
                continue
            r_obs, r_reward, r_term, r_trunc, r_info = self.ref_step(i, int(actions[i]))
            assert (float(reward[i]), bool(term[i]), bool(trunc[i])) == (r_reward, r_term, r_trunc)
            done = r_term or r_trunc
            if same_step and done:
                same(infos["final_obs"][i], r_obs)
                assert infos["_final_obs"][i]
                for key, value in r_info.items():
                    assert infos["final_info"][key][i] == value, key
                assert infos["label"][i] == -1, "the top-level info is the reset's"
                self.ref_reset(i, obs)
                continue
            same(row(obs, i), r_obs)
            for key, value in r_info.items():
                assert infos[key][i] == value, key
            self.ended[i] = done
        if same_step and not any(term | trunc):
            assert "final_obs" not in infos

    # --- refused calls --------------------------------------------------------------------

    @precondition(lambda self: not self.can_step())
    @rule(data=st.data())
    def step_needs_reset(self, data):
        with pytest.raises(ResetNeeded):
            self.env.step(self.actions(data))

    @precondition(lambda self: self.can_step())
    @rule(
        bad=st.sampled_from([-1, "n", 2**40]),
        data=st.data(),
    )
    def invalid_action_changes_nothing(self, bad, data):
        actions = self.actions(data)
        actions[data.draw(st.integers(0, self.n - 1), label="at")] = (
            self.n_actions if bad == "n" else bad
        )
        with pytest.raises(ValueError, match="action"):
            self.env.step(actions)
        # The references were not advanced: the next step checks that nothing changed.


class LetterMachine(VectorEnvMachine):
    """``RadLetter-v0`` against :class:`ReferenceLetter` (the map and task of each episode are
    read from the env, whose draws other tests check)."""

    n_actions = 4
    CONFIGS = [
        {"grid_size": 5, "n_letters": 4, "repeats": 2, "sampler": "reach"},
        {
            "grid_size": 5,
            "n_letters": 4,
            "repeats": 3,
            "fixed_map": False,
            "sampler": ReachAvoidSampler(n_tokens=4, max_size=4),
            "max_states": 6,
        },
        {"grid_size": 3, "n_letters": 2, "repeats": 2, "fixed_map": False, "sampler": "reach"},
    ]

    def make(self, num_envs, mode):
        limit = 6 if self.config.get("fixed_map", True) else 9
        return gym.make_vec(
            "RadLetter-v0",
            num_envs=num_envs,
            autoreset_mode=mode,
            max_episode_steps=limit,
            **self.config,
        )

    def ref_reset(self, i, obs):
        engine = self.env.unwrapped.engine if hasattr(self.env, "unwrapped") else self.env.engine
        ref = ReferenceLetter(engine.n_letters, engine.max_states, engine.max_episode_steps)
        r_obs = ref.reset(self.env.unwrapped.letter_maps()[i], row(obs["task"], i))
        same(row(obs, i), r_obs)
        self.refs[i] = ref

    def ref_step(self, i, action):
        return self.refs[i].step(action)

    def ref_obs(self, i):
        return self.refs[i].observation()


class BisimMachine(VectorEnvMachine):
    """``RadBisim-v0`` against ``reference_bisim`` (each pair is read from the env at reset and
    checked canonical and not bisimilar)."""

    CONFIGS = [
        {"sampler": ReachSampler(n_tokens=2, max_size=3), "max_episode_steps": 4},
        {
            "sampler": ReachAvoidSampler(n_tokens=3, max_size=4),
            "binary_reward": True,
            "max_states": 6,
            "max_episode_steps": 5,
        },
        {"sampler": ParitySampler(n_tokens=3, max_size=5), "max_episode_steps": 6},
    ]

    def make(self, num_envs, mode):
        env = gym.make_vec("RadBisim-v0", num_envs=num_envs, autoreset_mode=mode, **self.config)
        self.n_actions = env.unwrapped.n_tokens
        return env

    @staticmethod
    def decode(task, i):
        n = int(task["n_states"][i])
        table = task["transitions"][i][:n].tolist()
        accepting = task["accepting"][i][:n].tolist()
        rows, acc, _ = ref_bisim.pad((table, accepting), task["transitions"].shape[1])
        assert task["transitions"][i].tolist() == rows and task["accepting"][i].tolist() == acc
        return table, accepting

    def ref_reset(self, i, obs):
        left, right = self.decode(obs["left"], i), self.decode(obs["right"], i)
        assert ref_bisim.minimize(*left) == left and ref_bisim.minimize(*right) == right
        assert not ref_bisim.bisimilar(left, right)
        self.refs[i] = [left, right, 0]

    def padded(self, pair):
        s = self.env.unwrapped.single_observation_space["left"]["accepting"].shape[0]
        out = {}
        for side, d in zip(("left", "right"), pair, strict=True):
            rows, acc, n = ref_bisim.pad(d, s)
            out[side] = {
                "transitions": np.array(rows, np.uint8),
                "accepting": np.array(acc, bool),
                "n_states": np.array(n, np.int64),
            }
        return out

    def ref_step(self, i, action):
        left, right, elapsed = self.refs[i]
        binary = self.config.get("binary_reward", False)
        limit = self.config["max_episode_steps"]
        nl, nr, r, te, tr = ref_bisim.step(left, right, action, elapsed, binary, limit)
        info = {"label": action, "task_changed": (nl, nr) != (left, right), "success": te and r > 0}
        self.refs[i] = [nl, nr, elapsed + 1]
        return self.padded((nl, nr)), float(r), te, tr, info

    def ref_obs(self, i):
        return self.padded(self.refs[i][:2])


# Keep a run of the file under a minute with the ci profile (300 examples).
_settings = settings(
    max_examples=max(settings.default.max_examples // 6, 10), stateful_step_count=20
)
TestLetterVectorEnv = LetterMachine.TestCase
TestLetterVectorEnv.settings = _settings
TestBisimVectorEnv = BisimMachine.TestCase
TestBisimVectorEnv.settings = _settings
