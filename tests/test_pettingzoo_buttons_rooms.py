"""PettingZoo adapter of buttons-and-rooms: the PettingZoo 1.28 test suite and our semantics."""

import functools
import types

import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")

from pettingzoo.test import (  # noqa: E402
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)

from rad_envs import DFA  # noqa: E402
from rad_envs.pettingzoo import buttons_rooms_v0  # noqa: E402

LAYOUTS = ["2buttons_2agents", "2rooms_2agents", "4buttons_4agents", "4rooms_4agents"]


def _long_task(k: int) -> DFA:
    """Visit tokens 0, 1, 0, 1, 0, 1 in order: no 4-step episode can finish it."""
    t = np.array([[i] * k for i in range(7)])
    for i, tok in enumerate([0, 1, 0, 1, 0, 1]):
        t[i, tok] = i + 1
    return DFA(t, [False] * 6 + [True])


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("finished", ["act", "stop"])
def test_parallel_api(layout, finished):
    parallel_api_test(buttons_rooms_v0.parallel_env(layout=layout, finished=finished), 300)


@pytest.mark.parametrize("layout", ["2buttons_2agents", "4rooms_4agents"])
@pytest.mark.parametrize("finished", ["act", "stop"])
def test_aec_api(layout, finished):
    api_test(buttons_rooms_v0.env(layout=layout, finished=finished), num_cycles=300)


@pytest.mark.parametrize("layout", ["2buttons_2agents", "4buttons_4agents"])
def test_parallel_seed(layout):
    parallel_seed_test(functools.partial(buttons_rooms_v0.parallel_env, layout=layout), 300)


def test_max_cycles():
    # Episodes also end when every task is finished; tasks that no 4-step walk can finish
    # leave only the max_cycles truncation, which is what this test checks.
    tasks = [_long_task(10)] * 2
    mod = types.SimpleNamespace(
        parallel_env=functools.partial(buttons_rooms_v0.parallel_env, tasks=tasks),
        env=functools.partial(buttons_rooms_v0.env, tasks=tasks),
    )
    max_cycles_test(mod)


def test_render_modes(capsys):
    render_test(buttons_rooms_v0.env)
    assert "[ A ]" in capsys.readouterr().out  # human mode printed the grid


def test_registered_ids():
    for env_id, agents in (
        ("rad/ButtonsRooms-v0", 2),
        ("rad/Buttons2-v0", 2),
        ("rad/Rooms2-v0", 2),
        ("rad/Buttons4-v0", 4),
        ("rad/Rooms4-v0", 4),
    ):
        par = pettingzoo.make("parallel", env_id, max_cycles=10)
        assert len(par.possible_agents) == agents and par.max_cycles == 10
        aec = pettingzoo.make("aec", env_id)
        aec.reset(seed=0)
        assert aec.agent_selection == "agent_0"


def test_observations_in_space_and_episode_ends_together_when_acting():
    par = buttons_rooms_v0.parallel_env(layout="2rooms_2agents", max_cycles=30)
    rng = np.random.default_rng(0)
    for episode in range(3):
        obs, infos = par.reset(seed=episode)
        steps = 0
        while par.agents:
            for a, o in obs.items():
                assert par.observation_space(a).contains(o)
            actions = {a: int(rng.integers(5)) for a in par.agents}
            obs, rew, term, trunc, infos = par.step(actions)
            steps += 1
            # finished="act": everyone stays until the episode ends, then all leave at once.
            assert par.agents in (par.possible_agents, [])
        assert steps <= 30
        assert all(term[a] or trunc[a] for a in par.possible_agents)
        assert all(term[a] == infos[a]["task_finished"] for a in par.possible_agents)


def test_stop_removes_finished_agents_at_once():
    layout = "[ A ][ 0 ][ 1 ]\n[ B ][   ][   ]"
    reach0 = DFA([[1, 0], [1, 1]], [False, True])
    par = buttons_rooms_v0.parallel_env(
        layout=layout, tasks=[reach0, _long_task(2)], finished="stop"
    )
    par.reset(seed=0)
    _, rew, term, trunc, infos = par.step({"agent_0": 1, "agent_1": 4})
    assert term == {"agent_0": True, "agent_1": False}
    assert infos["agent_0"] == {
        "label": 0,
        "task_changed": True,
        "success": False,
        "task_finished": True,
    }
    assert par.agents == ["agent_1"]
    obs, rew, term, trunc, infos = par.step({"agent_1": 4})
    assert list(obs) == ["agent_1"]


def test_bad_actions_are_clear_and_the_env_stays_usable():
    par = buttons_rooms_v0.parallel_env()
    par.reset(seed=0)
    with pytest.raises(ValueError, match=r"no action for live agents \['agent_1'\]"):
        par.step({"agent_0": 0})
    with pytest.raises(ValueError, match="unknown agents"):
        par.step({"agent_0": 0, "agent_1": 0, "agent_7": 1})
    with pytest.raises(ValueError, match="outside 0..5"):
        par.step({"agent_0": 0, "agent_1": 9})
    with pytest.raises(ValueError, match="must be an int"):
        par.step({"agent_0": 0, "agent_1": 1.5})
    with pytest.raises(TypeError, match="dict"):
        par.step([0, 1])
    assert par.engine.state(0)["time"] == 0
    par.step({"agent_0": np.int64(4), "agent_1": 4})
    assert par.engine.state(0)["time"] == 1
    with pytest.raises(ValueError, match="render_mode"):
        buttons_rooms_v0.parallel_env(render_mode="video")


def test_two_threads_stepping_one_env_are_serialised():
    # Every agent stands still, so any sequential order of the 2 × 300 steps gives one state:
    # the shared env must end there, with no error in either thread (its lock serialises them).
    import threading

    env = buttons_rooms_v0.parallel_env(max_episode_steps=100_000)
    twin = buttons_rooms_v0.parallel_env(max_episode_steps=100_000)
    env.reset(seed=5)
    twin.reset(seed=5)
    noop = dict.fromkeys(env.possible_agents, 4)
    errors = []
    barrier = threading.Barrier(2)

    def work():
        barrier.wait()
        try:
            for _ in range(300):
                env.step(noop)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    for _ in range(600):
        twin.step(noop)
    elapsed = env.engine.__getstate__()["state"]["elapsed"]
    assert elapsed.tolist() == [600] == twin.engine.__getstate__()["state"]["elapsed"].tolist()
    np.testing.assert_array_equal(env.state(), twin.state())
    assert env.agents == twin.agents
