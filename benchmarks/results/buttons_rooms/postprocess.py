"""Post-processing: re-record Rooms-2 with the best episode, plots over seeds, results.md."""

import csv
import importlib.util
import json
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[3]
OUT = ROOT / "benchmarks/results/buttons_rooms"
spec = importlib.util.spec_from_file_location("b", ROOT / "benchmarks/ppo_buttons_rooms.py")
b = importlib.util.module_from_spec(spec)
sys.modules["b"] = b
spec.loader.exec_module(b)


def config_of(stem):
    s = json.loads((OUT / f"{stem}.json").read_text())
    c = dict(s["config"])
    c["conv"] = tuple(c["conv"])
    return s, b.Config(**c)


for stem in sys.argv[1:]:
    s, config = config_of(stem)
    agent = b.untrained_agent(config)
    agent.modules.load_state_dict(load_file(str(OUT / f"{stem}.safetensors")))
    eps = b.search_door_holding(config, agent, None, 100, 20_000)
    found = [e for e in eps if e["events"]]
    assert len(found) == s["hold_the_door"]["episodes_with_hold_the_door"], len(found)
    ep = b.best_episode(found)
    path = OUT / f"{stem}_hold_the_door.rrd"
    mism = b.record_episode(config, ep, path)
    s["hold_the_door"]["first"] = {
        "path": str(path.relative_to(ROOT)),
        "episode_seed": ep["seed"],
        "length": ep["length"],
        "team_success": ep["team_success"],
        "events": ep["events"],
        "replay_mismatches": mism,
    }
    (OUT / f"{stem}.json").write_text(json.dumps(s, indent=2))
    print(s["hold_the_door"]["first"])

rows = []
for layout in ("2buttons_2agents", "2rooms_2agents"):
    curves = []
    for p in sorted(OUT.glob(f"{layout}_seed*.csv")):
        seed = int(p.stem.rsplit("seed", 1)[1])
        with open(p) as f:
            curve = [
                {k: (float(v) if v != "" else "") for k, v in r.items()} for r in csv.DictReader(f)
            ]
        curve[0]["seed"] = seed
        curves.append(curve)
        s = json.loads((OUT / f"{layout}_seed{seed}.json").read_text())
        h = s["hold_the_door"]
        rows.append(
            b.markdown_row(s) + f" {h['episodes_with_hold_the_door']}/{h['episodes']} "
            f"(untrained {h['untrained_episodes_with_hold_the_door']}/{h['episodes']}) |"
        )
    b.plot_curves(
        {"IPPO (shared params) + RAD": curves},
        OUT / f"{layout}.png",
        f"{layout}: held-out team success, 100 episodes per point",
    )
hdr = b.MARKDOWN_HEADER.split("\n")
print("\n".join([hdr[0] + " hold the door (trained vs untrained) |", hdr[1] + "---|", *rows]))
