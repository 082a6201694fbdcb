import csv
import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("torchrl")
pytest.importorskip("pettingzoo")

from _scripts import load_script  # noqa: E402

from rad_envs.engines import ButtonsRoomsEngine  # noqa: E402
from rad_envs.train import buttons_rooms as T  # noqa: E402

bench = load_script("ppo_buttons_rooms")

# Rooms-2 with fixed one-token tasks (A: token 8, one step left; B: token 9, one step right)
# and 8-step episodes: the untrained policy wins about a quarter of the time, a policy that
# learned to step onto its token wins every time.
REACH = T.ButtonsRoomsPPOConfig(
    layout="2rooms_2agents",
    tasks="reach",
    total_frames=2048,
    num_envs=8,
    steps_per_env=32,
    max_episode_steps=8,
    hidden=64,
    conv=(16, 32),
    eval_every=1024,
    eval_episodes=32,
)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo_buttons_rooms")
    bench.main(["--smoke", "--layout", "2rooms_2agents", "--output", str(out)])
    return out


def test_script_writes_curve_plot_and_summary(smoke_run):
    stem = smoke_run / "2rooms_2agents_seed0"
    for path in (
        stem.with_suffix(".csv"),
        stem.with_suffix(".json"),
        smoke_run / "2rooms_2agents.png",
    ):
        assert path.stat().st_size > 0, path
    with open(stem.with_suffix(".csv")) as f:
        rows = list(csv.DictReader(f))
    evals = [r for r in rows if r["team_success"] != ""]
    assert [int(r["frames"]) for r in evals] == [0, 1024, 2048]
    meta = json.loads(stem.with_suffix(".json").read_text())
    assert meta["frames"] == 2048 and meta["frames_per_s"] > 0
    assert meta["team_success_frame0"] == float(evals[0]["team_success"])
    assert meta["hold_the_door"]["episodes"] == 2
    for key in ("torch", "machine", "load_average_start_1_5_15", "seconds"):
        assert key in meta


def test_training_beats_the_untrained_policy(smoke_run):
    meta = json.loads((smoke_run / "2rooms_2agents_seed0.json").read_text())
    first, last = meta["team_success_frame0"], meta["team_success_final"]
    assert first < 0.6  # the task is not already solved by chance
    assert last >= 0.9 and last - first >= 0.3, (first, last)


def test_training_is_deterministic():
    config = replace(REACH, total_frames=256, eval_every=256, eval_episodes=8)
    a, b = T.train(config), T.train(config)
    keys = ("team_success", "loss_objective", "loss_critic", "entropy")
    assert [[r.get(k) for k in keys] for r in a.curve] == [
        [r.get(k) for k in keys] for r in b.curve
    ]
    # Evaluation reuses the same held-out tasks and RNG: the same policy scores the same.
    again = T.evaluate(config, a.agent, a.agent.cache)
    assert again["team_success"] == a.curve[-1]["team_success"]


def _door_walk():
    """Rooms-2, scripted: B walks onto the right-room button, A walks through the door."""
    info = ButtonsRoomsEngine(1, "2rooms_2agents").static_layout()
    env = ButtonsRoomsEngine(1, "2rooms_2agents", tasks=T.reach_tasks("2rooms_2agents"))
    env.reset(seed=0)
    right, noop = 1, 4
    # B (4,5) -> (4,6) -> (4,7) = button a; A (4,3) -> (4,4) = door -> (4,5), right room.
    script = [(noop, right), (noop, right), (right, noop), (right, noop)]
    positions = [env.state(0)["positions"].copy()]
    for a, b in script:
        env.step(np.array([[a, b]]))
        positions.append(env.state(0)["positions"].copy())
    return np.stack(positions), info, script


def test_door_holds_detects_a_walk_through_a_held_door():
    positions, info, _ = _door_walk()
    assert positions[-1].tolist() == [[4, 5], [4, 7]]  # the door did open for A
    (event,) = bench.door_holds(positions, info)
    assert event["passer"] == 0 and event["holder"] == 1 and event["button"] == 0
    assert (event["step"], event["exit_step"], event["door"]) == (3, 4, [4, 4])
    assert event["from_room"] != event["to_room"]


def test_door_holds_ignores_entering_and_turning_back():
    positions, info, _ = _door_walk()
    back = positions.copy()
    back[4, 0] = [4, 3]  # A steps back into the room it came from
    assert bench.door_holds(back, info) == []
    alone = positions.copy()
    alone[:, 1] = [4, 5]  # nobody on the button: not a hold (whatever opened the door)
    assert bench.door_holds(alone, info) == []


def test_record_episode_replays_exactly(tmp_path):
    pytest.importorskip("rerun")
    positions, info, script = _door_walk()
    episode = {
        "seed": 0,
        "actions": [{"agent_0": a, "agent_1": b} for a, b in script],
        "positions": positions,
        "events": bench.door_holds(positions, info),
    }
    config = replace(REACH, max_episode_steps=len(script))
    path = tmp_path / "door.rrd"
    assert bench.record_episode(config, episode, path) == 0
    assert path.stat().st_size > 0
