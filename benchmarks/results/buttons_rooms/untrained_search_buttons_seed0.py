"""Untrained-policy hold-the-door search for the Buttons-2 run (same config, seed 0)."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import torch

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[3]
spec = importlib.util.spec_from_file_location("b", ROOT / "benchmarks/ppo_buttons_rooms.py")
b = importlib.util.module_from_spec(spec)
sys.modules["b"] = b
spec.loader.exec_module(b)
p = ROOT / "benchmarks/results/buttons_rooms/2buttons_2agents_seed0.json"
s = json.loads(p.read_text())
c = s["config"]
c["conv"] = tuple(c["conv"])
config = b.Config(**c)
base = b.search_door_holding(config, b.untrained_agent(config), None, 100, 20_000)
s["hold_the_door"]["untrained_episodes_with_hold_the_door"] = sum(bool(e["events"]) for e in base)
s["hold_the_door"]["untrained_team_success"] = float(np.mean([e["team_success"] for e in base]))
p.write_text(json.dumps(s, indent=2))
print(
    s["hold_the_door"]["untrained_episodes_with_hold_the_door"],
    s["hold_the_door"]["untrained_team_success"],
)
