"""Multi-agent PPO (IPPO with shared parameters, ACC-MARL style) on buttons-and-rooms, with torchrl.

Run from the repository root (with the extension built into ``rad_envs/``):

    python benchmarks/ppo_buttons_rooms.py --layout 2buttons_2agents --frames 600000
    python benchmarks/ppo_buttons_rooms.py --layout 2rooms_2agents --frames 600000 --seeds 0 1
    python benchmarks/ppo_buttons_rooms.py --smoke            # seconds: a tiny fixed-task run

What it measures: the team success rate (every agent's task accepted when the episode ends) of
the policy on held-out tasks (an eval env seeded apart from the training env), against training
frames (one frame = one step of one world, all agents acting, as ACC-MARL counts timesteps),
with the untrained policy at frame 0 as the baseline, and the wall time and frames/s of the
whole loop (collection, GAE, updates; evaluation excluded).

The trainer and its set-up are :mod:`rad_envs.train.buttons_rooms` (``rad-envs train --env
rad/Buttons2-v0`` runs one seed); this script runs several seeds and writes the tables.

After training, ``--behaviour-episodes`` episodes of the PettingZoo env on fresh seeds are
searched for *hold the door* (one agent on a button while another walks through that button's
door from one room into another); the best such episode (a team success, then the shortest) is
replayed into a rerun ``.rrd``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # idle BLAS threads spin on small machines

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from rad_envs.embedding import EmbeddingCache  # noqa: E402
from rad_envs.train.buttons_rooms import (  # noqa: E402
    Agent,
    Result,
    TrainedPolicy,
    env_options,
    plot_curves,
    save_agent,
    summary,
    train,
    untrained_agent,
    write_curve,
)
from rad_envs.train.buttons_rooms import ButtonsRoomsPPOConfig as Config  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "buttons_rooms"
#: Each ACC-MARL layout's PettingZoo id (for the rerun recording's description).
PETTINGZOO_IDS = {"2buttons_2agents": "rad/Buttons2-v0", "2rooms_2agents": "rad/Rooms2-v0"}


def markdown_row(s: dict[str, Any]) -> str:
    """One row of the results table in benchmarks/README.md."""
    c = s["config"]
    return (
        f"| {c['layout']} | {c['seed']} | {s['frames']:,} | {s['team_success_frame0']:.3f} | "
        f"{s['team_success_final']:.3f} | {s['frames_per_s']:.0f} | {s['seconds']:.0f} | "
        f"{s['load_average_start_1_5_15'][0]:.2f}→{s['load_average_end_1_5_15'][0]:.2f} |"
    )


MARKDOWN_HEADER = (
    "| layout | seed | frames | team success @0 | team success @end | frames/s | wall s | load |\n"
    "|---|---|---|---|---|---|---|---|"
)


# ------------------------------------------------------------------------- hold the door


def _rooms(walls: np.ndarray) -> np.ndarray:
    """Connected components (4-neighbour, on the torus) of the non-wall cells; −1 on walls.

    Doors count as walls, so two cells on either side of a door are in different rooms.
    """
    h, w = walls.shape
    room = np.full((h, w), -1, np.int64)
    n = 0
    for r0 in range(h):
        for c0 in range(w):
            if walls[r0, c0] or room[r0, c0] >= 0:
                continue
            stack = [(r0, c0)]
            room[r0, c0] = n
            while stack:
                r, c = stack.pop()
                for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    rr, cc = (r + dr) % h, (c + dc) % w
                    if not walls[rr, cc] and room[rr, cc] < 0:
                        room[rr, cc] = n
                        stack.append((rr, cc))
            n += 1
    return room


def door_holds(positions: np.ndarray, layout: dict[str, Any]) -> list[dict[str, Any]]:
    """Every *hold the door* event of one episode.

    ``positions`` is ``int64 [T+1, A, 2]`` (the start, then after each step). An event: agent
    ``k`` steps onto a door cell of button ``b`` at step ``t`` while another agent ``j`` stood on
    a pressable (non-door) cell of ``b`` at ``t − 1`` (that press is what made the door open
    for the move), and ``k`` later leaves the door into a different room from the one it came
    from (it passed through). Returns ``{"step", "passer", "holder", "button", "door",
    "from_room", "to_room", "exit_step"}`` per event.
    """
    room = _rooms(np.asarray(layout["walls"]))
    doors = {(int(r), int(c)): b for b, ds in enumerate(layout["doors"]) for r, c in ds.tolist()}
    pads = {
        (int(r), int(c)): b
        for b, cells in enumerate(layout["buttons"])
        for r, c in cells.tolist()
        if (int(r), int(c)) not in doors
    }
    events = []
    steps, n_agents = positions.shape[0] - 1, positions.shape[1]
    for k in range(n_agents):
        t = 1
        while t <= steps:
            cell = tuple(positions[t, k].tolist())
            prev = tuple(positions[t - 1, k].tolist())
            if cell in doors and prev not in doors:
                b = doors[cell]
                holders = [
                    j
                    for j in range(n_agents)
                    if j != k and pads.get(tuple(positions[t - 1, j].tolist())) == b
                ]
                e = t
                while e <= steps and tuple(positions[e, k].tolist()) in doors:
                    e += 1
                if holders and e <= steps:
                    out = tuple(positions[e, k].tolist())
                    if room[out] >= 0 and room[out] != room[prev]:
                        events.append(
                            {
                                "step": t,
                                "passer": k,
                                "holder": holders[0],
                                "button": b,
                                "door": list(cell),
                                "from_room": int(room[prev]),
                                "to_room": int(room[out]),
                                "exit_step": e,
                            }
                        )
                t = e
            t += 1
    return events


def search_door_holding(
    config: Config, agent: Agent, cache: EmbeddingCache | None, episodes: int, seed: int
) -> list[dict[str, Any]]:
    """Runs ``episodes`` PettingZoo episodes (seeds ``seed``, ``seed + 1``, ...) of the trained
    policy; per episode its seed, actions, positions, outcome and hold-the-door events.
    """  # noqa: D205
    from rad_envs.pettingzoo import buttons_rooms_v0

    out = []
    for k in range(episodes):
        env = buttons_rooms_v0.parallel_env(layout=config.layout, **env_options(config, False))
        policy = TrainedPolicy(agent, cache or agent.cache, env.possible_agents, seed + k)
        obs, _ = env.reset(seed=seed + k)
        positions = [env.engine.state(0)["positions"].copy()]
        actions = []
        rewards: dict[str, float] = {}
        while env.agents:
            act = policy(obs)
            actions.append(act)
            obs, rewards, *_ = env.step(act)
            positions.append(env.engine.state(0)["positions"].copy())
        pos = np.stack(positions)
        out.append(
            {
                "seed": seed + k,
                "actions": actions,
                "positions": pos,
                "team_success": bool(rewards and min(rewards.values()) > 0.5),
                "length": len(actions),
                "events": door_holds(pos, env.engine.static_layout()),
            }
        )
        env.close()
    return out


def best_episode(found: list[dict[str, Any]]) -> dict[str, Any]:
    """The episode to record: a team success if any, then the shortest, then the first."""
    return min(found, key=lambda e: (not e["team_success"], e["length"]))


def record_episode(config: Config, episode: dict[str, Any], path: str | os.PathLike) -> int:
    """Replays a searched episode (same seed, same actions) into a rerun ``.rrd``.

    Returns the number of steps whose replayed positions differ from the searched ones (0 when
    the env is deterministic, as it should be).
    """
    from rad_envs.pettingzoo import buttons_rooms_v0
    from rad_envs.rerun import record

    env = buttons_rooms_v0.parallel_env(layout=config.layout, **env_options(config, False))
    actions = list(episode["actions"])
    mismatches = 0
    step = 0

    def replay(obs: dict[str, Any]) -> dict[str, int]:
        nonlocal mismatches, step
        if not np.array_equal(env.engine.state(0)["positions"], episode["positions"][step]):
            mismatches += 1
        step += 1
        return actions[step - 1]

    replay.__name__ = "trained IPPO policy (replayed)"
    ev = episode["events"][0]
    record(
        env,
        replay,
        episodes=1,
        path=path,
        seed=episode["seed"],
        description=(
            f"env: {PETTINGZOO_IDS.get(config.layout, config.layout)} (max_episode_steps="
            f"{config.max_episode_steps}); trained IPPO policy, seed {episode['seed']}; "
            "hold the door: "
            f"agent_{ev['holder']} on button {chr(97 + ev['button'])} while agent_{ev['passer']}"
            f" enters door {ev['door']} at step {ev['step']} and leaves it into another room at "
            f"step {ev['exit_step']}"
        ),
    )
    env.close()
    return mismatches


# ------------------------------------------------------------------------------------- CLI


def run(config: Config, output: Path, quiet: bool = False) -> tuple[Result, dict[str, Any]]:
    """Trains, writes ``<layout>_seed<k>.csv`` and ``.json`` under ``output``; returns both."""
    output.mkdir(parents=True, exist_ok=True)

    def show(row: dict) -> None:
        if not quiet and row.get("team_success", "") != "":
            print(
                f"  frames {row['frames']:>9,}  team success {row['team_success']:.3f}  "
                f"ep len {row['episode_length']:.1f}  {row.get('frames_per_s', 0):.0f} f/s",
                flush=True,
            )

    result = train(config, on_update=show)
    stem = f"{config.layout}_seed{config.seed}"
    write_curve(result.curve, output / f"{stem}.csv")
    s = summary(result)
    save_agent(result.agent, config, output / f"{stem}.safetensors")
    with open(output / f"{stem}.json", "w") as f:
        json.dump(s, f, indent=2)
    return result, s


def main(argv: list[str] | None = None) -> None:
    """Parses the CLI, trains every seed of one layout, writes curves, summary and recording."""
    d = Config()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--layout", default=d.layout, choices=sorted(PETTINGZOO_IDS))
    p.add_argument("--frames", dest="total_frames", type=int, default=d.total_frames)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--output", type=Path, default=RESULTS)
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    for name in (
        "num_envs",
        "steps_per_env",
        "epochs",
        "minibatches",
        "hidden",
        "max_episode_steps",
    ):
        p.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name))
    for name in ("lr", "entropy_coef"):
        p.add_argument("--" + name.replace("_", "-"), type=float, default=getattr(d, name))
    p.add_argument("--conv", type=int, nargs="+", default=list(d.conv), help="CNN channels")
    p.add_argument("--tasks", default=d.tasks, choices=["rad", "reach"])
    p.add_argument("--no-shaping", action="store_true", help="train without ACC-MARL's PBRS")
    p.add_argument(
        "--behaviour-episodes",
        type=int,
        default=100,
        help="episodes searched for hold-the-door after training (0: no search)",
    )
    p.add_argument(
        "--smoke",
        action="store_true",
        help="a seconds-long run: fixed one-token tasks, 8 worlds, tiny budget",
    )
    args = p.parse_args(argv)
    kw = {f.name: getattr(args, f.name) for f in fields(Config) if hasattr(args, f.name)}
    kw["shaping"] = not args.no_shaping
    kw["conv"] = tuple(args.conv)
    if args.smoke:
        kw.update(tasks="reach", total_frames=2048, num_envs=8, steps_per_env=32)
        kw.update(max_episode_steps=8, eval_every=1024)
        kw.update(eval_episodes=32, hidden=64)
        args.behaviour_episodes = min(args.behaviour_episodes, 2)
    print(MARKDOWN_HEADER.split("\n")[0].replace("|---", ""), flush=True)
    curves, rows = [], []
    for seed in args.seeds:
        config = Config(**{**kw, "seed": seed})
        print(
            f"{config.layout} seed {seed}: {config.updates} updates of {config.frames_per_batch} "
            "frames",
            flush=True,
        )
        result, s = run(config, args.output)
        curves.append(result.curve)
        rows.append(markdown_row(s))
        if args.behaviour_episodes:
            t = time.perf_counter()
            eps = search_door_holding(
                config, result.agent, result.agent.cache, args.behaviour_episodes, 20_000
            )
            found = [e for e in eps if e["events"]]
            # The same search with the untrained policy: how often it happens by chance.
            base = search_door_holding(
                config, untrained_agent(config), None, args.behaviour_episodes, 20_000
            )
            info = {
                "episodes": len(eps),
                "team_success": float(np.mean([e["team_success"] for e in eps])),
                "episodes_with_hold_the_door": len(found),
                "episodes_with_hold_the_door_and_success": sum(e["team_success"] for e in found),
                "untrained_episodes_with_hold_the_door": sum(bool(e["events"]) for e in base),
                "untrained_team_success": float(np.mean([e["team_success"] for e in base])),
                "first": None,
                "seconds": 0.0,
            }
            if found:
                ep = best_episode(found)
                path = args.output / f"{config.layout}_seed{seed}_hold_the_door.rrd"
                mismatches = record_episode(config, ep, path)
                info["first"] = {
                    "path": str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path),
                    "episode_seed": ep["seed"],
                    "length": ep["length"],
                    "team_success": ep["team_success"],
                    "events": ep["events"],
                    "replay_mismatches": mismatches,
                }
            info["seconds"] = round(time.perf_counter() - t, 1)
            s["hold_the_door"] = info
            stem = args.output / f"{config.layout}_seed{seed}"
            with open(f"{stem}.json", "w") as f:
                json.dump(s, f, indent=2)
            print(
                f"hold the door: {len(found)}/{len(eps)} episodes (untrained policy: "
                f"{info['untrained_episodes_with_hold_the_door']}/{len(base)})"
                + (f", recorded {info['first']['path']}" if found else ""),
                flush=True,
            )
    plot_curves(
        {"IPPO (shared params) + RAD": curves},
        args.output / f"{args.layout}.png",
        f"{args.layout}: held-out team success, {args.eval_episodes} episodes per point",
    )
    print(MARKDOWN_HEADER)
    print("\n".join(rows))


if __name__ == "__main__":
    main()
