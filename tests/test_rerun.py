"""rad_envs.rerun: episodes recorded to .rrd files and read back with rerun's own reader.

Every test writes to tmp_path and reads the file with ``rerun.chunk.RrdReader``; the recorded
positions, rewards, labels and DFA states are compared with the same episodes stepped again
without a recorder.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402
from rerun_bindings import check_for_rrd_footer  # noqa: E402

import rad_envs  # noqa: E402, F401
from rad_envs.cli import main  # noqa: E402
from rad_envs.envs import LetterEnv, LetterVectorEnv  # noqa: E402
from rad_envs.rerun import (  # noqa: E402
    Recording,
    RerunRecorder,
    RerunVectorRecorder,
    adapter_for,
    record,
    resolve_policy,
)
from rad_envs.rerun.adapters import Adapter, Frame, Task  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _strict():
    # rerun reports bad data as warnings by default; make them errors.
    rr.set_strict_mode(True)


# --- reading back ------------------------------------------------------------------------------


class Rrd:
    """The chunks of one .rrd file, by entity path."""

    def __init__(self, path: Path) -> None:
        assert path.exists() and check_for_rrd_footer(str(path)), "incomplete file"
        reader = RrdReader(path)
        self.blueprints = reader.blueprints()
        self.chunks: dict[str, list] = defaultdict(list)
        for c in reader.stream().to_chunks():
            self.chunks[c.entity_path].append((c, c.to_record_batch()))

    @property
    def entities(self) -> set[str]:
        return set(self.chunks)

    def rows(self, entity: str, component: str, timeline: str = "step") -> list[tuple]:
        """``(time, episode, value)`` of every row with ``component``, ordered by time."""
        out = []
        for chunk, rb in self.chunks[entity]:
            if component not in rb.schema.names:
                continue
            assert timeline in chunk.timeline_names, (entity, component, chunk.timeline_names)
            times = rb.column(timeline).to_pylist()
            eps = rb.column("episode").to_pylist()
            out += zip(times, eps, rb.column(component).to_pylist(), strict=True)
        return sorted(out, key=lambda r: r[0])

    def static(self, entity: str, component: str):
        for chunk, rb in self.chunks[entity]:
            if not chunk.timeline_names and component in rb.schema.names:
                return rb.column(component).to_pylist()[0]
        raise KeyError((entity, component))

    def per_episode(self, entity: str, component: str) -> dict[int, list]:
        out: dict[int, list] = defaultdict(list)
        for _, ep, v in self.rows(entity, component):
            out[ep].append(v)
        return out


# --- references: the same episodes stepped without a recorder ----------------------------------


def grid_policy(obs) -> int:
    """Deterministic in the observation, so a replay takes the same actions."""
    return (
        int(
            obs["grid"].sum(axis=(1, 2)) @ np.arange(obs["grid"].shape[0]) + obs["task"]["n_states"]
        )
        % 4
    )


def dfa_states(task0: dict, labels: list[int]) -> list[int]:
    """The state of the episode-start DFA after each label (reference of ``task_state``)."""
    n = int(task0["n_states"])
    table = np.asarray(task0["transitions"])[:n]
    acc = np.asarray(task0["accepting"])[:n]
    q, out = 0, [0]
    for lab in labels:
        sink = (table[q] == q).all()
        if lab >= 0 and not (acc[q] or sink):
            q = int(table[q, lab])
        out.append(q)
    return out


def letter_episodes(policy, episodes: int, seed: int, steps=None, env_index=0, **kw):
    """LetterEnv episodes: positions (T+1), rewards, labels, actions and the first task.

    Actions come from ``policy(obs)``, or from the iterator ``steps``; when it runs out the
    episode being played is returned as it stands (a partial last episode).
    """
    kw.setdefault("max_episode_steps", 75)  # RadLetter-v0's limit, as `record` plays it
    env = LetterEnv(env_index=env_index, **kw)
    out = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed if k == 0 else None)
        ep = dict(pos=[env.agent_pos], rewards=[], labels=[], actions=[], task0=obs["task"])
        out.append(ep)
        while True:
            a = policy(obs) if steps is None else next(steps, None)
            if a is None:
                return out
            obs, r, term, trunc, info = env.step(a)
            ep["pos"].append(env.agent_pos)
            ep["rewards"].append(r)
            ep["labels"].append(info["label"])
            ep["actions"].append(a)
            if term or trunc:
                break
    return out


def check_letter(rrd: Rrd, episodes: list[dict]) -> None:
    """The recording holds exactly these episodes."""
    pos = rrd.per_episode("/grid/agents", "Points2D:positions")
    rew = rrd.per_episode("/reward", "Scalars:scalars")
    ret = rrd.per_episode("/return", "Scalars:scalars")
    labels = rrd.per_episode("/state", "label")
    states = rrd.per_episode("/state", "task_state")
    actions = rrd.per_episode("/state", "action")
    assert sorted(pos) == list(range(len(episodes)))
    for k, ep in enumerate(episodes):
        assert pos[k] == [[[c + 0.5, r + 0.5]] for r, c in ep["pos"]], k
        assert [v[0] for v in rew[k]] == pytest.approx(ep["rewards"])
        assert [v[0] for v in ret[k]] == pytest.approx(np.cumsum(ep["rewards"]).tolist())
        assert [v[0] for v in labels[k]] == [-1] + ep["labels"]
        assert [v[0] for v in actions[k]] == [-1] + ep["actions"]
        assert [v[0] for v in states[k]] == dfa_states(ep["task0"], ep["labels"])


# --- LetterWorld -------------------------------------------------------------------------------

LETTER_ENTITIES = {
    "/grid/map",
    "/grid/agents",
    "/grid/paths",
    "/task",
    "/reward",
    "/return",
    "/state",
    "/events",
    "/summary/return",
    "/summary/length",
    "/summary/events",
    "/about",
    "/",
}


def test_record_letter_matches_the_episodes(tmp_path):
    path = tmp_path / "letter.rrd"
    summaries = record("RadLetter-v0", grid_policy, episodes=3, path=path, seed=11)
    episodes = letter_episodes(grid_policy, 3, seed=11)
    assert [s.length for s in summaries] == [len(e["rewards"]) for e in episodes]
    rrd = Rrd(path)
    assert LETTER_ENTITIES <= rrd.entities
    assert rrd.blueprints, "the default blueprint is in the file"
    frames = sum(len(e["pos"]) for e in episodes)
    steps = sum(len(e["rewards"]) for e in episodes)
    # Rows per timeline: every frame on `step`, rewards on step frames, one per episode.
    assert len(rrd.rows("/grid/agents", "Points2D:positions")) == frames
    assert len(rrd.rows("/grid/paths", "LineStrips2D:strips")) == frames
    assert len(rrd.rows("/task", "GraphNodes:colors")) == frames
    assert len(rrd.rows("/state", "t")) == frames
    assert len(rrd.rows("/reward", "Scalars:scalars")) == steps
    assert len(rrd.rows("/grid/map", "SegmentationImage:buffer")) == 3  # a fixed map per episode
    assert len(rrd.rows("/task", "GraphNodes:node_ids")) == 3
    assert len(rrd.rows("/task", "GraphEdges:edges")) == 3
    assert len(rrd.rows("/summary/return", "Scalars:scalars", "episode")) == 3
    assert [t for t, _, _ in rrd.rows("/state", "t")] == list(range(frames))  # step: frame count
    check_letter(rrd, episodes)
    # Summaries equal the episodes.
    returns = [v[0] for _, _, v in rrd.rows("/summary/return", "Scalars:scalars", "episode")]
    assert returns == pytest.approx([sum(e["rewards"]) for e in episodes])
    assert [s.returns["reward"] for s in summaries] == pytest.approx(returns)


def test_letter_map_graph_and_paths(tmp_path):
    path = tmp_path / "letter.rrd"
    record("RadLetter-v0", grid_policy, episodes=1, path=path, seed=4)
    (ep,) = letter_episodes(grid_policy, 1, seed=4)
    rrd = Rrd(path)
    env = LetterEnv()
    env.reset(seed=4)
    ((_, _, buf),) = rrd.rows("/grid/map", "SegmentationImage:buffer")
    g = env.letter_map().shape[0]
    # Class ids: letter l is class l + 1, empty cells class 0.
    np.testing.assert_array_equal(np.array(buf, np.uint8).reshape(g, g), env.letter_map() + 1)
    (context,) = rrd.static("/", "AnnotationContext:context")
    classes = {c["class_id"]: c["class_description"]["info"]["label"] for c in context}
    assert classes[0] == "empty" and classes[1] == "letter a" and classes[13] == "agent"
    # The task graph: one node per state plus one per edge; the current state is enlarged.
    n = int(ep["task0"]["n_states"])
    table = np.asarray(ep["task0"]["transitions"])[:n]
    n_edges = sum(len(set(row.tolist()) - {q}) for q, row in enumerate(table))
    ((_, _, ids),) = rrd.rows("/task", "GraphNodes:node_ids")
    assert len(ids) == n + n_edges and ids[:n] == [f"q{q}" for q in range(n)]
    ((_, _, edges),) = rrd.rows("/task", "GraphEdges:edges")
    assert len(edges) == 2 * n_edges
    radii = [v for _, _, v in rrd.rows("/task", "GraphNodes:radii")]
    states = dfa_states(ep["task0"], ep["labels"])
    assert [int(np.argmax(r[:n])) for r in radii] == states
    # Paths: row t holds every cell visited so far (split where the torus wraps).
    strips = [v for _, _, v in rrd.rows("/grid/paths", "LineStrips2D:strips")]
    for t, row in enumerate(strips):
        points = [p for strip in row for p in strip]
        assert points == [[c + 0.5, r + 0.5] for r, c in ep["pos"][: t + 1]]
        for strip in row:
            steps = np.abs(np.diff(np.array(strip), axis=0)).sum(1)
            assert (steps <= 1).all()
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    assert texts[0].startswith("episode 0: start (seed 4)")
    read = [f"agent read {'abcdefghijkl'[lab]}" for lab in ep["labels"] if lab >= 0]
    assert [t for t in texts if " read " in t] == read
    assert texts[-1].startswith("episode 0 terminated" if len(ep["rewards"]) < 75 else "episode 0")


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
def test_vector_recorder_follows_one_env_in_every_autoreset_mode(tmp_path, mode):
    n, index, seed, n_steps = 3, 1, 7, 250
    actions = np.random.default_rng(0).integers(0, 4, (n_steps, n))
    path = tmp_path / f"{mode}.rrd"
    env = RerunVectorRecorder(LetterVectorEnv(n, autoreset_mode=mode), path, index=index)
    env.reset(seed=seed)
    used = []  # the actions env `index` really took, in order
    ended = np.zeros(n, bool)
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if not (mode == "NextStep" and ended[index]):
            used.append(int(a[index]))
        ended = term | trunc
        if mode == "Disabled" and ended.any():
            env.reset(options={"reset_mask": ended})
            ended[:] = False
    env.close()
    rrd = Rrd(path)
    episodes = letter_episodes(None, 10**6, seed, steps=iter(used), env_index=index)
    recorded = len(rrd.per_episode("/state", "t"))
    if mode == "NextStep" and not episodes[-1]["actions"]:
        # The last action ended an episode; NEXT_STEP resets only at the following step.
        episodes.pop()
    assert recorded == len(episodes) >= 3
    check_letter(rrd, episodes)


def test_vector_recorder_of_token_env_same_step(tmp_path):
    """SAME_STEP: the final frame of an episode, recorded after the env already reset, shows
    where the agent ended (as a twin without autoreset has it), not the next start."""
    from rad_envs.envs.token import TokenVectorEnv

    n, seed, n_steps, limit = 2, 5, 40, 5
    actions = np.random.default_rng(1).integers(0, 5, (n_steps, n))
    path = tmp_path / "token.rrd"
    env = RerunVectorRecorder(
        TokenVectorEnv(n, autoreset_mode="SameStep", max_episode_steps=limit), path, index=0
    )
    twin = TokenVectorEnv(n, autoreset_mode="Disabled", max_episode_steps=limit)
    env.reset(seed=seed)
    twin.reset(seed=seed)
    cells = [[twin.engine.state(0)["positions"][0].tolist()]]  # per episode, per frame
    for a in actions:
        env.step(a)
        _, _, term, trunc, _ = twin.step(a)
        cells[-1].append(twin.engine.state(0)["positions"][0].tolist())
        ended = term | trunc
        if ended.any():
            twin.reset(options={"reset_mask": ended})
        if ended[0]:
            cells.append([twin.engine.state(0)["positions"][0].tolist()])
    env.close()
    recorded = Rrd(path).per_episode("/grid/agents", "Points2D:positions")
    assert len(recorded) == len(cells) >= 8
    for k in recorded:
        assert recorded[k] == [[[c + 0.5, r + 0.5]] for r, c in cells[k]], k


def test_vector_recorder_over_sync_vector_env(tmp_path):
    n_steps, seed = 120, 4
    actions = np.random.default_rng(3).integers(0, 4, (n_steps, 2))
    sync = gym.make_vec("RadLetter-v0", num_envs=2, vectorization_mode="sync")
    env = RerunVectorRecorder(sync, tmp_path / "sync.rrd", index=1)
    env.reset(seed=seed)
    used, ended = [], False
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if not ended:
            used.append(int(a[1]))
        ended = bool(term[1] or trunc[1])
    env.close()
    # SyncVectorEnv seeds its env i with seed + i.
    episodes = letter_episodes(None, 10**6, seed + 1, steps=iter(used))
    if not episodes[-1]["actions"]:
        episodes.pop()
    check_letter(Rrd(tmp_path / "sync.rrd"), episodes)


def test_every_other_episode(tmp_path):
    path = tmp_path / "every.rrd"
    summaries = record("RadLetter-v0", grid_policy, episodes=5, path=path, seed=6, every=2)
    assert [s.index for s in summaries] == [0, 2, 4]
    episodes = letter_episodes(grid_policy, 5, seed=6)
    rrd = Rrd(path)
    pos = rrd.per_episode("/grid/agents", "Points2D:positions")
    assert sorted(pos) == [0, 2, 4]
    for k in (0, 2, 4):
        assert pos[k] == [[[c + 0.5, r + 0.5]] for r, c in episodes[k]["pos"]]
    frames = sum(len(episodes[k]["pos"]) for k in (0, 2, 4))
    assert [t for t, _, _ in rrd.rows("/state", "t")] == list(range(frames))
    returns = rrd.rows("/summary/return", "Scalars:scalars", "episode")
    assert [t for t, _, _ in returns] == [0, 2, 4]


def test_gym_wrapper_max_episodes_and_close(tmp_path):
    path = tmp_path / "w.rrd"
    env = RerunRecorder(gym.make("RadLetter-v0"), path, max_episodes=2)
    for k in range(4):
        env.reset(seed=0 if k == 0 else None)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            done = term or trunc
    assert not path.exists(), "the file appears on close"
    env.close()
    env.close()  # idempotent
    rrd = Rrd(path)
    assert sorted(rrd.per_episode("/state", "t")) == [0, 1]
    assert [p.name for p in tmp_path.iterdir()] == ["w.rrd"]


# --- files and errors -------------------------------------------------------------------------


def test_missing_directory_is_a_clear_error(tmp_path):
    path = tmp_path / "nope" / "ep.rrd"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        record("RadLetter-v0", episodes=1, path=path)
    assert not (tmp_path / "nope").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError):
        record("RadLetter-v0", episodes=1, path=tmp_path / "file" / "ep.rrd")
    with pytest.raises(IsADirectoryError):
        record("RadLetter-v0", episodes=1, path=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_unwritable_directory_is_a_clear_error(tmp_path):
    if os.geteuid() == 0:
        target = Path("/sys/rad_envs_test.rrd")  # read-only even for root
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "ep.rrd"
    with pytest.raises(PermissionError, match="cannot write the recording"):
        record("RadLetter-v0", episodes=1, path=target)
    assert not target.exists()


def test_failure_leaves_no_partial_file_and_keeps_an_old_one(tmp_path):
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"old")
    calls = []

    def failing(obs):
        calls.append(1)
        if len(calls) > 30:
            raise RuntimeError("policy failed")
        return len(calls) % 4

    with pytest.raises(RuntimeError, match="policy failed"):
        record("RadLetter-v0", failing, episodes=5, path=path, seed=0)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["ep.rrd"]


def test_bad_arguments():
    with pytest.raises(TypeError, match="no rerun adapter"):
        adapter_for(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="RerunVectorRecorder"):
        record(gym.make_vec("RadLetter-v0", num_envs=2), episodes=1, path="x.rrd")
    with pytest.raises(ValueError, match="unknown id"):
        record("NoSuchEnv-v0", episodes=1, path="x.rrd")
    with pytest.raises(ValueError, match="episodes"):
        record("RadLetter-v0", episodes=-1, path="x.rrd")
    env = gym.make("RadLetter-v0")
    with pytest.raises(ValueError, match="module:callable"):
        resolve_policy("nocolon", env)
    with pytest.raises(ValueError, match="cannot import"):
        resolve_policy("no_such_module_xyz:act", env)
    with pytest.raises(ValueError, match="no attribute"):
        resolve_policy("math:no_such_fn", env)
    with pytest.raises(TypeError, match="callable"):
        resolve_policy(3, env)
    assert resolve_policy("math:floor", env) is __import__("math").floor
    with pytest.raises(ValueError, match="index"):
        RerunVectorRecorder(LetterVectorEnv(2), "x.rrd", index=2)
    assert not Path("x.rrd").exists()


# --- adapters, policies, the command ------------------------------------------------------------


def test_custom_adapter_and_redrawn_task(tmp_path):
    """A task that changes other than by its token is redrawn from the observation."""

    def task(table, acc):
        table = np.array(table, np.uint8)
        return Task(
            {"transitions": table, "accepting": np.array(acc), "n_states": np.array(len(acc))}
        )

    class Toy(Adapter):
        env_name = "toy"
        token_names = ("x", "y")

    a = task([[1, 0], [1, 1]], [False, True])  # x accepts
    b = task([[0, 1], [2, 1], [2, 2]], [False, False, True])  # y then x
    c = task([[1, 0], [1, 1]], [False, True])  # b after y
    zero = np.array([0.0])
    with Recording(tmp_path / "toy.rrd", Toy()) as rec:
        rec.begin(Frame(tasks=[a]))
        rec.step(Frame(tasks=[b], tokens=[1], rewards=zero))  # y stays in a, yet 3 states: b
        rec.step(Frame(tasks=[c], tokens=[1], rewards=zero))  # b: 0 -y-> 1
        rec.step(Frame(tasks=[None], tokens=[0], rewards=np.array([1.0])), terminated=True)
    rrd = Rrd(tmp_path / "toy.rrd")
    assert "/grid/agents" not in rrd.entities  # no map, no agents
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    assert "task: task redrawn from the observation" in texts
    assert "task: progressed 0 -> 1 (2 states left)" in texts
    assert [len(v) for _, _, v in rrd.rows("/task", "GraphNodes:node_ids")] == [3, 5]
    assert [t for t, _, _ in rrd.rows("/task", "GraphEdges:edges")] == [0, 1]
    assert [v[0] for _, _, v in rrd.rows("/state", "task_state")] == [0, 0, 1, 2]
    assert texts[-2:] == ["task: accepted", "episode 0 terminated after 3 steps; return reward 1"]


def test_torchrl_actor_policy(tmp_path):
    torch = pytest.importorskip("torch")
    tdnn = pytest.importorskip("tensordict.nn")

    class Act(torch.nn.Module):
        def forward(self, grid, n_states):
            weights = torch.arange(grid.shape[1])
            return ((grid.sum((2, 3)).long() @ weights + n_states) % 4).long()

    actor = tdnn.TensorDictModule(
        Act(), in_keys=["grid", ("task", "n_states")], out_keys=["action"]
    )
    record("RadLetter-v0", actor, episodes=2, path=tmp_path / "t.rrd", seed=2)
    check_letter(Rrd(tmp_path / "t.rrd"), letter_episodes(grid_policy, 2, seed=2))


def test_cli_record(tmp_path, capsys, monkeypatch):
    (tmp_path / "mypolicy.py").write_text("def act(obs):\n    return 1\n")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cli.rrd"
    assert main(["record", "--env", "RadLetter-v0", "--episodes", "2", "--out", str(out),
                 "--seed", "3", "--policy", "mypolicy:act"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "episode 1:" in text and f"rerun {out}" in text
    rrd = Rrd(out)
    assert {v[0] for _, _, v in rrd.rows("/state", "action")} == {-1, 1}
    with pytest.raises(SystemExit) as e:
        main(["record", "--out", str(tmp_path / "no" / "x.rrd")])
    assert e.value.code == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_record_samples_conjunctions_by_the_trainers_names(tmp_path, capsys, monkeypatch):
    from rad_envs import CompositionalRADSampler

    (tmp_path / "mypolicy.py").write_text("def act(obs):\n    return 1\n")
    monkeypatch.chdir(tmp_path)
    out, seed, episodes, steps = tmp_path / "conj.rrd", 4, 3, 12
    argv = ["record", "--env", "RadLetter-v0", "--env-kwargs", '{"n_letters": 6}',
            "--sampler", "compositional_rad", "--max-size", "4", "--episodes", str(episodes),
            "--max-steps", str(steps), "--seed", str(seed), "--policy", "mypolicy:act", "--out",
            str(out)]  # fmt: skip
    assert main(argv) == 0
    env = gym.make("RadLetter-v0", n_letters=6, sampler=CompositionalRADSampler(6, max_size=4))
    capacity = env.unwrapped.engine.max_conjuncts
    rrd = Rrd(out)
    assert {f"/task/conjunct_{j}" for j in range(capacity)} <= rrd.entities
    states, sizes = conjunction_states(rrd, "task", capacity), []
    for k in range(episodes):
        env.reset(seed=seed if k == 0 else None)
        start, word = env.unwrapped.task, []
        while len(word) < steps:
            _, _, term, trunc, info = env.step(1)
            word.append(info["label"])
            if term or trunc:
                break
        check_conjunction(states[k], start, word)
        sizes.append(start.n_conjuncts)
    assert max(sizes) >= 2, sizes  # conjunctions, not single DFAs
    capsys.readouterr()
    for bad, err in [
        (["--sampler", "nope"], "sampler: expected one of"),
        (["--max-size", "4"], "--min-size, --max-size: they size the tasks of --sampler"),
        (["--sampler", "rad", "--max-size", "0"], "max_size"),
    ]:
        with pytest.raises(SystemExit) as e:
            main(["record", "--out", str(tmp_path / "bad.rrd"), *bad])
        assert e.value.code == 2
        assert err in capsys.readouterr().err


def test_missing_rerun_names_the_extra():
    code = (
        "import sys; sys.modules['rerun'] = None\n"
        "try:\n    import rad_envs.rerun\nexcept ImportError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, capture_output=True)
    assert "pip install 'rad_envs[rerun]'" in out.stdout.decode()


def test_records_into_a_stream_of_the_caller(tmp_path):
    stream = rr.RecordingStream("mine")
    stream.save(tmp_path / "mine.rrd")
    env = RerunRecorder(gym.make("RadLetter-v0"), stream=stream)
    env.reset(seed=1)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(0)
        done = term or trunc
    env.close()  # sends the episode, leaves the stream to its owner
    stream.log("mine/extra", rr.TextLog("still mine"))
    stream.disconnect()
    rrd = Rrd(tmp_path / "mine.rrd")
    assert {"/grid/agents", "/task", "/mine/extra"} <= rrd.entities
    assert rrd.blueprints


def test_unused_recording_costs_nothing():
    """``import rad_envs`` and a vector-env loop import no rerun."""
    code = (
        "import sys, gymnasium as gym, rad_envs\n"
        "env = gym.make_vec('RadLetter-v0', num_envs=4); env.reset(seed=0)\n"
        "[env.step(env.action_space.sample()) for _ in range(5)]\n"
        "assert 'rerun' not in sys.modules and 'rad_envs.rerun' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


# --- the bisimulation game --------------------------------------------------------------------


def bisim_policy(obs) -> int:
    return int(obs["left"]["n_states"] + 3 * obs["right"]["n_states"]) % 10


def bisim_episode(env, policy, seed):
    """One game played by ``policy``: first observation, both start tasks, word, rewards and
    whether it terminated.
    """  # noqa: D205
    obs, _ = env.reset(seed=seed)
    first, tasks, word, rs = obs, (env.unwrapped.left, env.unwrapped.right), [], []
    while True:
        a = policy(obs)
        obs, r, term, trunc, _ = env.step(a)
        word.append(a)
        rs.append(r)
        if term or trunc:
            return first, tasks, word, rs, term


def test_record_bisim_both_dfas_and_the_word(tmp_path):
    path = tmp_path / "bisim.rrd"
    summaries = record("RadBisim-v0", bisim_policy, episodes=3, path=path, seed=5)
    env = gym.make("RadBisim-v0")
    rrd = Rrd(path)
    assert {"/task/left", "/task/right", "/word", "/reward", "/events"} <= rrd.entities
    assert "/grid/agents" not in rrd.entities and "/grid/map" not in rrd.entities
    words = rrd.per_episode("/word", "TextDocument:text")
    rewards = rrd.per_episode("/reward", "Scalars:scalars")
    left = rrd.per_episode("/state", "left_state")
    right = rrd.per_episode("/state", "right_state")
    for k in range(3):
        first, _, word, rs, _ = bisim_episode(env, bisim_policy, 5 if k == 0 else None)
        assert summaries[k].length == len(word)
        assert [v[0] for v in rewards[k]] == pytest.approx(rs)
        assert [v[0] for v in words[k]] == ["ε"] + [
            " ".join(map(str, word[:t])) for t in range(1, len(word) + 1)
        ]
        assert [v[0] for v in left[k]] == dfa_states(first["left"], word)
        assert [v[0] for v in right[k]] == dfa_states(first["right"], word)
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    assert not any("redrawn" in t for t in texts)


def test_vector_recorder_bisim_same_step(tmp_path):
    from rad_envs.envs.bisim import BisimEnv, BisimVectorEnv

    path = tmp_path / "bv.rrd"
    env = RerunVectorRecorder(BisimVectorEnv(2, autoreset_mode="SameStep"), path, index=1)
    env.reset(seed=[3, 9])
    actions = np.random.default_rng(1).integers(0, 10, (60, 2))
    for a in actions:
        env.step(a)
    env.close()
    ref = BisimEnv(env_index=1, max_episode_steps=100)  # game 1 of the vector env, seeded 9
    obs, _ = ref.reset(seed=9)
    rewards, it = [[]], iter(actions[:, 1].tolist())
    for a in it:
        obs, r, term, trunc, _ = ref.step(a)
        rewards[-1].append(r)
        if term or trunc:
            obs, _ = ref.reset()
            rewards.append([])
    got = Rrd(path).per_episode("/reward", "Scalars:scalars")
    assert len(got) == len([r for r in rewards if r]) >= 2
    assert [[v[0] for v in got[k]] for k in sorted(got)] == [r for r in rewards if r]


# --- buttons and rooms -------------------------------------------------------------------------


def test_record_token_env(tmp_path):
    from rad_envs.envs.token import TokenEnv

    path = tmp_path / "token.rrd"
    record(
        "RadToken-v0", lambda obs: int(obs["grid"][0].argmax()) % 5, episodes=2, path=path, seed=8
    )
    env = TokenEnv(max_episode_steps=100)  # RadToken-v0's limit, as `record` plays it
    rrd = Rrd(path)
    pos = rrd.per_episode("/grid/agents", "Points2D:positions")
    labels = rrd.per_episode("/state", "label")
    states = rrd.per_episode("/state", "task_state")
    maps = rrd.per_episode("/grid/map", "SegmentationImage:buffer")
    for k in range(2):
        obs, _ = env.reset(seed=8 if k == 0 else None)
        first = obs
        st = env.engine.state(0)
        cells, labs = [st["positions"][0].tolist()], []
        # Tokens are drawn per episode: class 4 + token id (no buttons), walls none.
        img = np.array(maps[k][0], np.uint8).reshape(env.engine.grid_shape)
        for tok, where in enumerate(st["tokens"]):
            for r, c in np.asarray(where).reshape(-1, 2):
                assert img[r, c] == 4 + tok
        while True:
            obs, _, term, trunc, info = env.step(int(obs["grid"][0].argmax()) % 5)
            cells.append(env.engine.state(0)["positions"][0].tolist())
            labs.append(info["label"])
            if term or trunc:
                break
        assert pos[k] == [[[c + 0.5, r + 0.5]] for r, c in cells]
        assert [v[0] for v in labels[k]] == [-1] + labs
        assert [v[0] for v in states[k]] == dfa_states(first["task"], labs)


def pz_policy(obs: dict) -> dict:
    return {a: int(o["grid"].sum() + 7 * int(a[-1])) % 5 for a, o in obs.items()}


@pytest.mark.parametrize("env_id", ["rad/ButtonsRooms-v0", "rad/Rooms4-v0"])
def test_record_pettingzoo_every_agent(tmp_path, env_id):
    import pettingzoo

    import rad_envs.pettingzoo  # noqa: F401

    path = tmp_path / "pz.rrd"
    summaries = record(env_id, pz_policy, episodes=1, path=path, seed=2)
    env = pettingzoo.make("parallel", env_id)
    obs, _ = env.reset(seed=2)
    agents = env.possible_agents
    first = {a: {k: v[0] for k, v in obs[a]["task"].items()} for a in agents}
    cells = [env.engine.state(0)["positions"].tolist()]
    rewards, labels = [], []
    while env.agents:
        obs, rew, _, _, infos = env.step(pz_policy({a: obs[a] for a in env.agents}))
        cells.append(env.engine.state(0)["positions"].tolist())
        rewards.append([rew.get(a, 0.0) for a in agents])
        labels.append([infos[a]["label"] if a in infos else -1 for a in agents])
    rrd = Rrd(path)
    assert {f"/task/{a}" for a in agents} <= rrd.entities
    assert summaries[0].length == len(rewards)
    pos = [v for _, _, v in rrd.rows("/grid/agents", "Points2D:positions")]
    assert pos == [[[c + 0.5, r + 0.5] for r, c in row] for row in cells]
    got = [v for _, _, v in rrd.rows("/reward", "Scalars:scalars")]
    np.testing.assert_allclose(np.array(got), np.array(rewards))
    assert rrd.static("/reward", "SeriesLines:names") == [f"reward {a}" for a in agents]
    for j, a in enumerate(agents):
        got = [v[0] for _, _, v in rrd.rows("/state", f"{a}_label")]
        assert got == [-1] + [row[j] for row in labels]
        states = [v[0] for _, _, v in rrd.rows("/state", f"{a}_state")]
        assert states == dfa_states(first[a], [row[j] for row in labels])
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    assert not any("redrawn" in t for t in texts)
    # Map classes: walls and doors from the layout.
    layout = env.unwrapped.engine.static_layout()
    (img,) = rrd.per_episode("/grid/map", "SegmentationImage:buffer")[0][:1]
    img = np.array(img, np.uint8).reshape(layout["walls"].shape)
    doors = {tuple(c) for d in layout["doors"] for c in np.asarray(d).reshape(-1, 2).tolist()}
    for r, c in zip(*np.nonzero(layout["walls"]), strict=True):
        assert img[r, c] == (2 if (r, c) in doors else 1)  # doors start closed


def test_buttons_events_door_and_collision(tmp_path):
    from rad_envs import DFA
    from rad_envs.pettingzoo.buttons_rooms import ButtonsRoomsEnv
    from rad_envs.rerun import RerunParallelRecorder

    # A torus of 2 x 4: agents A (0, 0) and B (1, 0); button a at (0, 1), its door at (0, 2).
    layout = "[ A ][ a ][#,a][ 0 ]\n[ B ][   ][   ][ 1 ]"
    reach1 = DFA([[0, 1], [1, 1]], [False, True])
    env = ButtonsRoomsEnv(layout, tasks=[reach1, reach1], max_cycles=6)
    rec = RerunParallelRecorder(env, tmp_path / "b.rrd")
    rec.reset(seed=0)
    plan = [
        (1, 4),  # A right onto the button: door a opens
        (3, 2),  # A left and B up into (0, 0): both are sent back (A keeps the door open)
        (4, 1),  # B right: moves
        (3, 4),  # A left: free, leaves the button, door a closes
    ]
    for a0, a1 in plan:
        rec.step({"agent_0": a0, "agent_1": a1})
    rec.close()
    rrd = Rrd(tmp_path / "b.rrd")
    events = [(t, v[0]) for t, _, v in rrd.rows("/events", "TextLog:text")]
    special = [e for e in events if "door" in e[1] or "collision" in e[1]]
    assert special == [
        (1, "door a opened"),
        (2, "agent_0: collision, move left blocked"),
        (2, "agent_1: collision, move up blocked"),
        (4, "door a closed"),
    ]
    assert events[-1][1].startswith("episode 0 stopped (recording closed) after 4 steps")
    rows = rrd.rows("/grid/map", "SegmentationImage:buffer")
    assert [t for t, _, _ in rows] == [0, 1, 4]  # the map changes only with the door
    door = [np.array(v, np.uint8).reshape(2, 4)[0, 2] for _, _, v in rows]
    assert door == [2, 3, 2]  # closed, open, closed
    pos = [v for _, _, v in rrd.rows("/grid/agents", "Points2D:positions")]
    assert pos[-1] == [[0.5, 0.5], [1.5, 1.5]]


def test_torchrl_actor_multi_agent(tmp_path):
    torch = pytest.importorskip("torch")
    tdnn = pytest.importorskip("tensordict.nn")

    class Act(torch.nn.Module):
        def forward(self, grid):  # [1, A, C, H, W] -> [1, A]
            agent = torch.arange(grid.shape[1])
            return ((grid.sum((2, 3, 4)).long() + 7 * agent) % 5).long()

    actor = tdnn.TensorDictModule(
        Act(), in_keys=[("agents", "grid")], out_keys=[("agents", "action")]
    )
    record("rad/ButtonsRooms-v0", actor, episodes=1, path=tmp_path / "a.rrd", seed=2)
    record("rad/ButtonsRooms-v0", pz_policy, episodes=1, path=tmp_path / "b.rrd", seed=2)
    a, b = Rrd(tmp_path / "a.rrd"), Rrd(tmp_path / "b.rrd")
    key = ("/grid/agents", "Points2D:positions")
    assert [v for _, _, v in a.rows(*key)] == [v for _, _, v in b.rows(*key)]


# --- conjunctions of DFAs ------------------------------------------------------------------------


def conjunction_states(rrd: Rrd, name: str, capacity: int) -> dict[int, list[list[int]]]:
    """Per episode, per frame: the recorded state of each conjunct slot of task ``name``."""
    slots = [rrd.per_episode("/state", f"{name}_conjunct_{j}_state") for j in range(capacity)]
    return {k: [[s[k][t][0] for s in slots] for t in range(len(slots[0][k]))] for k in slots[0]}


def check_conjunction(states: list[list[int]], start, word: list[int]) -> list[int]:
    """The recorded slot states of one episode against the conjunction advanced in Python.

    ``start`` is the env's episode-start ``CDFA``, ``word`` the token of each step (−1: none).
    Returns the reference's ``CDFA.reward`` at every frame.
    """
    from rad_envs import CDFA, DFA

    n0, ref, rewards = start.n_conjuncts, start, []
    assert len(states) == len(word) + 1
    for t, qs in enumerate(states):
        if t:
            ref = ref.advance(word[t - 1]) if word[t - 1] >= 0 else ref
        assert all(q == -1 for q in qs[n0:]), (t, qs)  # empty slots
        pairs = zip(start.conjuncts, qs[:n0], strict=True)
        conj = [DFA(d.transitions, d.accepting, start=q) for d, q in pairs]
        assert CDFA(conj, n_tokens=start.n_tokens) == ref, t
        rewards.append(ref.reward())
    return rewards


def decided_at(rewards: list[int], s0: int) -> list[tuple[int, str]]:
    """The (step time, text) the recorder writes when the conjunction is accepted or rejected."""
    out = []
    for t in range(1, len(rewards)):
        if rewards[t] != rewards[t - 1] and rewards[t] != 0:
            out.append((s0 + t, "accepted" if rewards[t] == 1 else "rejected"))
    return out


@pytest.mark.parametrize("env_id", ["RadLetter-v0", "RadToken-v0"])
def test_record_conjunctions_match_a_replay(tmp_path, env_id):
    from rad_envs import CompositionalRADSampler

    kw = {"sampler": CompositionalRADSampler(n_tokens=12 if env_id == "RadLetter-v0" else 10)}
    if env_id == "RadToken-v0":
        kw["sampler"] = CompositionalRADSampler(n_tokens=10, max_size=5)
    path, seed, episodes = tmp_path / "conj.rrd", 3, 6
    rng = np.random.default_rng(0)
    summaries = record(
        env_id, lambda obs: int(rng.integers(4)), episodes, path, seed=seed, env_kwargs=kw
    )
    env, rng = gym.make(env_id, **kw), np.random.default_rng(0)
    capacity = env.unwrapped.engine.max_conjuncts
    rrd = Rrd(path)
    assert {f"/task/conjunct_{j}" for j in range(capacity)} <= rrd.entities
    assert "/task" not in rrd.entities  # each conjunct is its own graph
    states = conjunction_states(rrd, "task", capacity)
    events = [(t, v[0]) for t, _, v in rrd.rows("/events", "TextLog:text")]
    nodes = rrd.per_episode("/task/conjunct_0", "GraphNodes:node_ids")
    sizes = []
    for k in range(episodes):
        env.reset(seed=seed if k == 0 else None)
        u = env.unwrapped
        start = u.task if env_id == "RadLetter-v0" else u.engine.task(0, 0)
        word, rewards = [], []
        while True:
            _, r, term, trunc, info = env.step(int(rng.integers(4)))
            word.append(info["label"])
            rewards.append(r)
            if term or trunc:
                break
        sizes.append(start.n_conjuncts)
        ref = check_conjunction(states[k], start, word)
        s0 = summaries[k].first_step
        got = [
            (t, x.split(": ")[1]) for t, x in events if x in ("task: accepted", "task: rejected")
        ]
        assert [e for e in got if s0 <= e[0] <= s0 + len(word)] == decided_at(ref, s0)
        # The env's last reward is the conjunction's (binary in RadToken-v0); then the outcome.
        want = ref[-1] if env_id == "RadLetter-v0" else max(ref[-1], 0)
        assert term == (ref[-1] != 0) and rewards[-1] == (want if term else 0)
        assert summaries[k].outcomes["task"] == {1: "accepted", -1: "rejected"}.get(ref[-1], "open")
        # Conjunct 0's graph: its states and one node per edge, drawn at the reset.
        d = start.conjuncts[0]
        n_edges = sum(len(set(row.tolist()) - {q}) for q, row in enumerate(d.transitions))
        assert len(nodes[k][0]) == d.n_states + n_edges
    assert max(sizes) >= 2, "some episode has several conjuncts"
    assert not any("redrawn" in x for _, x in events)
    radii = rrd.per_episode("/task/conjunct_0", "GraphNodes:radii")
    for k in range(episodes):  # the current state is the enlarged node
        n = len([x for x in nodes[k][0] if x.startswith("q")])
        assert [int(np.argmax(r[:n])) for r in radii[k]] == [qs[0] for qs in states[k]]


class ToyAdapter(Adapter):
    """A world of three tokens and no map, for scripted conjunction frames."""

    env_name = "toy"
    token_names = ("x", "y", "z")

    def __init__(self, max_conjuncts: int) -> None:
        self.max_conjuncts = max_conjuncts


def toy_task(c, max_conjuncts: int) -> Task:
    """Conjunction ``c`` as a task observation of ``max_conjuncts`` slots of 4 states."""
    from rad_envs import CDFABatch

    b = CDFABatch.from_cdfas([c], max_conjuncts=max_conjuncts, max_states=4)
    keys = ("transitions", "accepting", "n_states", "n_conjuncts")
    return Task({k: getattr(b, k)[0] for k in keys})


def test_conjunction_events_check_and_empty_conjunction(tmp_path):
    """A scripted conjunction: merged conjuncts, an empty product, the empty conjunction."""
    from rad_envs import CDFA, DFA

    def obs(c):
        return toy_task(c, 3)

    reach_x = DFA([[1, 0, 0], [1, 1, 1]], [False, True])
    y_then_x = DFA([[0, 1, 0], [2, 1, 1], [2, 2, 2]], [False, False, True])
    # z, then x before any y | y before any x: each possible alone, not both once z is read.
    z_then_x = DFA([[0, 0, 1], [2, 3, 1], [2, 2, 2], [3, 3, 3]], [False, False, True, False])
    y_first = DFA([[2, 1, 0], [1, 1, 1], [2, 2, 2]], [False, True, False])
    a, b = CDFA([reach_x, y_then_x]), CDFA([z_then_x, y_first])
    zero = np.array([0.0])
    with Recording(tmp_path / "toy.rrd", ToyAdapter(3)) as rec:
        rec.begin(Frame(tasks=[obs(a)]))
        rec.step(Frame(tasks=[obs(a.advance(1))], tokens=[1], rewards=zero))  # y: 2 alike
        rec.step(Frame(tasks=[obs(a.advance([1, 0]))], tokens=[0], rewards=zero), True)
        rec.begin(Frame(tasks=[obs(b)]))
        rec.step(Frame(tasks=[obs(b.advance(2))], tokens=[2], rewards=zero), True)  # z
        rec.begin(Frame(tasks=[obs(CDFA([], n_tokens=3))]))
        rec.step(Frame(tasks=[obs(CDFA([], n_tokens=3))], tokens=[0], rewards=zero))
        rec.begin(Frame(tasks=[obs(a)]))
        rec.step(Frame(tasks=[obs(b)], tokens=[2], rewards=zero))  # not a's progression
    rrd = Rrd(tmp_path / "toy.rrd")
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    assert texts[1:4] == [
        "task: 2 conjuncts",
        "task conjunct 0: 2 states, shortest accepted word: x",
        "task conjunct 1: 3 states, shortest accepted word: y x",
    ]
    assert texts[4:8] == [
        "task conjunct 1: progressed 0 -> 1 (2 states left)",  # now equal to conjunct 0
        "task conjunct 0: satisfied",
        "task conjunct 1: satisfied",
        "task: accepted",
    ]
    i = texts.index("task conjunct 1: progressed 0 -> 1 (3 states left)")  # z, in b
    assert texts[i + 1] == "task: rejected"  # the product is empty, no conjunct is
    assert "task: the empty conjunction (accepts everything)" in texts
    assert texts.count("task: task redrawn from the observation") == 1  # the last episode only
    assert [s.outcomes["task"] for s in rec.summaries] == [
        "accepted",
        "rejected",
        "accepted",
        "open",
    ]
    states = conjunction_states(rrd, "task", 3)
    assert states[0] == [[0, 0, -1], [0, 1, -1], [1, 2, -1]]
    assert states[2] == [[-1, -1, -1]] * 2  # the empty conjunction: no conjunct drawn
    assert states[3][1][:2] == [0, 0]  # redrawn: b's conjuncts at their start
    check_conjunction(states[0], a, [1, 0])
    check_conjunction(states[1], b, [2])
    ids = rrd.per_episode("/task/conjunct_0", "GraphNodes:node_ids")
    assert [len(v[0]) for v in (ids[0], ids[2])] == [2 + 1, 0]  # empty slots: no nodes


def test_a_decided_conjunction_stays_put_while_its_agent_walks_on(tmp_path):
    """Buttons-and-rooms freezes a finished agent's task while the agent keeps acting: the
    recording shows the conjunction as the env holds it, with no events after its end."""
    from rad_envs import CDFA, DFA

    def obs(c):
        return toy_task(c, 2)

    # z, then x before any y | y before any x: z makes the product empty, no conjunct alone.
    z_then_x = DFA([[0, 0, 1], [2, 3, 1], [2, 2, 2], [3, 3, 3]], [False, False, True, False])
    y_first = DFA([[2, 1, 0], [1, 1, 1], [2, 2, 2]], [False, True, False])
    task = CDFA([z_then_x, y_first])
    frozen = task.advance(2)
    zero = np.array([0.0])
    with Recording(tmp_path / "toy.rrd", ToyAdapter(2)) as rec:
        rec.begin(Frame(tasks=[obs(task)]))
        for token in (2, 0, 1, 0):  # rejected on z; x, y, x would move both conjuncts
            rec.step(Frame(tasks=[obs(frozen)], tokens=[token], rewards=zero))
    rrd = Rrd(tmp_path / "toy.rrd")
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    i = texts.index("task: rejected")
    assert texts[i - 1] == "task conjunct 1: progressed 0 -> 1 (3 states left)"
    assert not [x for x in texts[i + 1 :] if x.startswith("task")], texts[i + 1 :]
    states = conjunction_states(rrd, "task", 2)[0]
    assert states[1:] == [states[1]] * 4  # as the env holds it from the rejection on
    assert rec.summaries[0].outcomes["task"] == "rejected"


def test_record_pettingzoo_conjunctions(tmp_path):
    import pettingzoo

    import rad_envs.pettingzoo  # noqa: F401
    from rad_envs import CompositionalRADSampler

    kw = {"sampler": CompositionalRADSampler(n_tokens=10, max_size=5)}
    path, episodes = tmp_path / "pz.rrd", 3
    summaries = record("rad/ButtonsRooms-v0", pz_policy, episodes, path, seed=1, env_kwargs=kw)
    env = pettingzoo.make("parallel", "rad/ButtonsRooms-v0", **kw)
    agents, capacity = env.possible_agents, env.unwrapped.engine.max_conjuncts
    rrd = Rrd(path)
    assert {f"/task/{a}/conjunct_{j}" for a in agents for j in range(capacity)} <= rrd.entities
    states = {a: conjunction_states(rrd, a, capacity) for a in agents}
    texts = [v[0] for _, _, v in rrd.rows("/events", "TextLog:text")]
    empty = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=1 if k == 0 else None)
        starts = [env.unwrapped.engine.task(0, j) for j in range(len(agents))]
        labels = []
        while env.agents:
            obs, _, _, _, infos = env.step(pz_policy({a: obs[a] for a in env.agents}))
            labels.append([infos[a]["label"] if a in infos else -1 for a in agents])
        for j, a in enumerate(agents):
            ref = check_conjunction(states[a][k], starts[j], [row[j] for row in labels])
            outcome = {1: "accepted", -1: "rejected"}.get(ref[-1], "open")
            assert summaries[k].outcomes[a] == outcome
            empty += starts[j].n_conjuncts == 0
    assert empty >= 1, "some agent has the trivial task, the empty conjunction"
    assert any("the empty conjunction" in x for x in texts)
    assert not any("redrawn" in x for x in texts)


def test_record_bisim_conjunctions(tmp_path):
    from rad_envs import CompositionalRADSampler

    kw = {"sampler": CompositionalRADSampler(n_tokens=10)}
    path = tmp_path / "bisim.rrd"
    record("RadBisim-v0", bisim_policy_conj, episodes=3, path=path, seed=2, env_kwargs=kw)
    env = gym.make("RadBisim-v0", **kw)
    capacity = env.unwrapped.max_conjuncts
    rrd = Rrd(path)
    assert {f"/task/{s}/conjunct_{j}" for s in ("left", "right") for j in range(capacity)} <= (
        rrd.entities
    )
    left, right = (conjunction_states(rrd, s, capacity) for s in ("left", "right"))
    rewards = rrd.per_episode("/reward", "Scalars:scalars")
    for k in range(3):
        _, (a0, b0), word, rs, term = bisim_episode(env, bisim_policy_conj, 2 if k == 0 else None)
        ra, rb = check_conjunction(left[k], a0, word), check_conjunction(right[k], b0, word)
        assert rs[-1] == (ra[-1] - rb[-1] if term else 0)
        assert [v[0] for v in rewards[k]] == pytest.approx(rs)


def bisim_policy_conj(obs) -> int:
    return int(obs["left"]["n_states"].sum() + 3 * obs["right"]["n_states"].sum()) % 10
