"""The authors' presets: values equal to docs/semantics.md's table, --print-config, learning."""

import ast
import json
import re
from dataclasses import fields, replace
from pathlib import Path

import pytest

from rad_envs.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _table() -> dict[str, dict[str, object]]:
    """docs/semantics.md's preset table: preset -> field -> value (absent: "—")."""
    text = (ROOT / "docs" / "semantics.md").read_text()
    section = text.split("## The authors' training presets", 1)[1].split("\n## ", 1)[0]
    out: dict[str, dict[str, object]] = {"ac-rl": {}, "acc-marl": {}}
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \| (.+?) \| (.+?) \|", line)
        if m is None:
            continue
        name, *cells = m.groups()
        for preset, cell in zip(("ac-rl", "acc-marl"), cells, strict=True):
            if cell != "—":
                out[preset][name] = ast.literal_eval(cell.strip("`"))
    return out


def test_presets_equal_the_documented_values():
    presets = pytest.importorskip("rad_envs.train.presets")
    table = _table()
    assert table["ac-rl"] == presets.AC_RL
    assert table["acc-marl"] == presets.ACC_MARL
    assert presets.values("acc-marl", "4rooms_4agents")["entropy_coef"] == 0.05
    assert presets.values("acc-marl", "2rooms_2agents")["entropy_coef"] == 0.02
    config = pytest.importorskip("rad_envs.train.buttons_rooms").ButtonsRoomsPPOConfig
    names = {f.name for f in fields(config)}
    assert set(presets.AC_RL) <= names and set(presets.ACC_MARL) <= names


@pytest.mark.parametrize(
    "env, preset, expect",
    [
        ("RadToken-v0", "ac-rl", {"layout": "token", "num_envs": 16, "task_mlp": False}),
        ("rad/Buttons4-v0", "acc-marl", {"layout": "4buttons_4agents", "entropy_coef": 0.05}),
    ],
)
def test_print_config_shows_the_preset_and_overrides(capsys, env, preset, expect):
    pytest.importorskip("torchrl")
    argv = ["train", "--env", env, "--preset", preset, "--seed", "7", "--print-config"]
    assert main(argv) == 0
    resolved = json.loads(capsys.readouterr().out)
    assert {k: resolved[k] for k in expect} == expect
    assert resolved["seed"] == 7 and resolved["preset"] == preset
    assert resolved["print_config"] is False  # the output reruns the run as a --config file


def test_preset_for_another_env_is_a_usage_error(capsys):
    pytest.importorskip("torchrl")
    with pytest.raises(SystemExit) as e:
        main(["train", "--env", "rad/Rooms2-v0", "--preset", "ac-rl", "--print-config"])
    assert e.value.code == 2 and "RadToken-v0" in capsys.readouterr().err


@pytest.mark.parametrize("preset", ["ac-rl", "acc-marl"])
def test_preset_learns(preset):
    """The preset's network and loss, on a small batch and one-token tasks, beat the untrained
    policy: shorter episodes on held-out tasks, at least as many successes."""
    pytest.importorskip("torchrl")
    from rad_envs.train import buttons_rooms, presets

    if preset == "ac-rl":
        base = buttons_rooms.token_config()
        small = {"num_envs": 8, "steps_per_env": 64, "total_frames": 8192, "lr": 1e-3}
    else:
        base = buttons_rooms.ButtonsRoomsPPOConfig(layout="2rooms_2agents")
        small = {"num_envs": 8, "steps_per_env": 32, "total_frames": 2048, "hidden": 64}
        small["max_episode_steps"] = 8
    config = replace(presets.apply(preset, base), tasks="reach", **small)
    config = replace(config, eval_every=config.total_frames, eval_episodes=64)
    result = buttons_rooms.train(config)
    first, last = result.curve[0], result.curve[-1]
    assert last["episode_length"] < 0.8 * first["episode_length"], (first, last)
    assert last["team_success"] >= first["team_success"], (first, last)
