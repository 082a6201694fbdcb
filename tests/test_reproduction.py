"""benchmarks/reproduction.py: one run per call, its curve in the issue's columns, resumable."""

import csv
import json

import pytest

pytest.importorskip("torch")
pytest.importorskip("torchrl")

from _scripts import load_script  # noqa: E402

repro = load_script("reproduction")


def test_configs_follow_experiment_setting_and_arm():
    ours = repro.config_for("ac-rl", "ours", "no_rad", 3, None)
    assert (ours.layout, ours.encoder, ours.shaping, ours.seed) == ("token", "scratch", False, 3)
    assert ours.total_frames == 500_000 and ours.max_episode_steps == 100
    preset = repro.config_for("4rooms_4agents", "preset", "rad_no_pbrs", 0, 1000)
    assert (preset.num_envs, preset.steps_per_env, preset.entropy_coef) == (64, 1024, 0.05)
    assert preset.encoder == "frozen" and not preset.shaping and preset.total_frames == 1000
    with pytest.raises(SystemExit, match="arm"):
        repro.config_for("ac-rl", "ours", "rad_pbrs", 0, None)


def test_run_writes_the_curve_and_rerunning_continues_it(tmp_path, capsys):
    args = ["ac-rl", "rad", "--seed", "1", "--eval-every", "2048", "--eval-episodes", "8"]
    args += ["--checkpoint-every", "2048", "--output", str(tmp_path)]
    repro.main([*args, "--frames", "2048"])
    repro.main([*args, "--frames", "4096"])  # the same run, extended
    assert "resuming ours_rad_seed1 at 2,048 frames" in capsys.readouterr().out
    path = tmp_path / "ac-rl" / "ours_rad_seed1.csv"
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:5] == [
        "frames",
        "success_train",
        "success_heldout",
        "success_heldout_greedy",
        "frames_per_s",
    ]
    assert [int(r["frames"]) for r in rows] == [0, 2048, 4096]
    assert all(r["success_heldout"] != "" for r in rows)
    assert all(0 <= float(r["success_train"]) <= 1 for r in rows[1:])
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["frames"] == 4096 and meta["arm"] == "rad"


def test_set_overrides_config_fields():
    assert repro.overrides(["lr=1e-3", "conv=(8, 16)", "tasks=reach"]) == {
        "lr": 1e-3,
        "conv": (8, 16),
        "tasks": "reach",
    }
    for bad in ("lr", "nonsense=1"):
        with pytest.raises(SystemExit, match="--set"):
            repro.overrides([bad])
