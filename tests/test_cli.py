"""The ``rad-envs`` command: generated options, usage errors, config files, every trainer."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rad_envs import __version__
from rad_envs.cli import main

ROOT = Path(__file__).resolve().parents[1]
#: Prepended to a subprocess's code: importing torch fails there.
NO_TORCH = """import sys
class _NoTorch:  # any `import torch` fails, as in an install without torch
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r}")
sys.meta_path.insert(0, _NoTorch())
"""


def _usage_error(capsys, argv):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2, argv
    return capsys.readouterr().err


def test_version_and_help(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"rad-envs {__version__}"
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for command in ("demo", "train", "pretrain", "evaluate-encoder", "explain", "record"):
        assert f"  {command} " in out
    assert "unknown command" in _usage_error(capsys, ["nope"])


def test_help_shows_every_field_with_its_default(capsys):
    with pytest.raises(SystemExit) as e:
        main(["explain", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--n-tokens" in out and "(default: 10)" in out and "-n INT" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["explain", "--n-tokens", "0"], "--n-tokens: expected 2 to 64, got 0"),
        (["explain", "--n-tokens", "-5"], "--n-tokens: expected 2 to 64, got -5"),
        (["explain", "--n-tokens", str(10**8)], "--n-tokens: expected 2 to 64"),
        (["explain", "-n", "1", "--n-tokens", "1"], "--n-tokens: expected 2 to 64, got 1"),
        (["explain", "--seed", "-1"], "--seed: expected 0 to"),
        (["explain", "--seed", str(2**64)], "--seed: expected 0 to"),
        (["explain", "-n", "0"], "--n: expected 1 to 1000"),
        (["record", "--seed", "-1"], "--seed: expected 0 to"),
        (["record", "--env-kwargs", "[1]"], "--env-kwargs: expected a JSON object"),
        (["pretrain", "--steps", "-5"], "total_frames: must be in 1..2**62, got -5"),
        (["pretrain", "--lr", "0"], "lr: must be a finite number in (0, 1e+06]"),
        (["evaluate-encoder", "--encoder", "missing.safetensors"], "neither a file nor"),
        (["evaluate-encoder", "--pairs", "0"], "--pairs: expected 1 to"),
        (["train", "--env", "RadBisim-v0"], "rad-envs pretrain"),
        (["train", "--env", "rad/Rooms2-v0", "--layout", "4rooms_4agents"], "--layout"),
        (["train", "--config", "missing.toml"], "--config: cannot read missing.toml"),
    ],
)
def test_bad_values_are_usage_errors(capsys, argv, message):
    err = _usage_error(capsys, argv)
    assert message in err and "Traceback" not in err, err


def test_type_errors_are_usage_errors(capsys):
    err = _usage_error(capsys, ["explain", "--seed", "x"])
    assert "--seed" in err and "Traceback" not in err


def test_explain_runs_without_torch():
    code = NO_TORCH + (
        "from rad_envs.cli import main\nsys.exit(main(['explain', '-n', '2', '--seed', '5']))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "DFA 1:" in out.stdout and "shortest accepted word" in out.stdout


TINY_LETTER = ["--frames", "1024", "--num-envs", "8", "--steps-per-env", "64"]
TINY_LETTER += ["--minibatch-size", "256", "--eval-every", "1024", "--eval-episodes", "8"]
TINY_LETTER += ["--ood-episodes", "8", "--no-progress"]


def test_train_letter_config_file_round_trip(tmp_path, capsys):
    pytest.importorskip("torchrl")
    first = tmp_path / "first"
    assert main(["train", *TINY_LETTER, "--seed", "3", "--output", str(first)]) == 0
    config = json.loads((first / "config.json").read_text())
    assert config["env"] == "RadLetter-v0" and config["seed"] == 3
    assert config["total_frames"] == 1024 and config["logger"] == "csv"
    for name in ("policy.safetensors", "policy.json", "learning_curve.png"):
        assert (first / name).stat().st_size > 0, name
    assert (first / "logs" / "letter" / "scalars" / "success_rate.csv").exists()
    # The resolved config reruns the same run; the command line overrides it.
    again = tmp_path / "again"
    assert main(["train", "--config", str(first / "config.json"), "--output", str(again)]) == 0
    assert json.loads((again / "config.json").read_text()) == {**config, "output": str(again)}
    a = (first / "logs/letter/scalars/success_rate.csv").read_text()
    b = (again / "logs/letter/scalars/success_rate.csv").read_text()
    assert a == b  # same seed, same run
    toml = tmp_path / "run.toml"
    toml.write_text('seed = 4\nlogger = "none"\n')
    third = tmp_path / "third"
    args = ["train", "--config", str(toml), *TINY_LETTER, "--output", str(third)]
    assert main(args) == 0
    resolved = json.loads((third / "config.json").read_text())
    assert resolved["seed"] == 4 and resolved["logger"] == "none"
    assert not (third / "logs").exists()
    toml.write_text("sed = 4\n")
    assert "unknown keys ['sed']" in _usage_error(capsys, ["train", "--config", str(toml)])


def test_train_buttons_rooms_and_record_its_agent(tmp_path, capsys):
    pytest.importorskip("torchrl")
    pytest.importorskip("rerun")
    out = tmp_path / "rooms"
    args = ["train", "--env", "rad/Rooms2-v0", "--tasks", "reach", "--frames", "512"]
    args += ["--num-envs", "8", "--steps-per-env", "32", "--max-episode-steps", "8"]
    args += ["--hidden", "32", "--conv", "8", "8", "--eval-every", "512", "--eval-episodes", "4"]
    assert main([*args, "--no-progress", "--output", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["layout"] == "2rooms_2agents" and config["conv"] == [8, 8]
    assert (out / "logs" / "2rooms_2agents" / "scalars" / "team_success.csv").exists()
    rrd = tmp_path / "rooms.rrd"
    argv = ["record", "--agent", str(out / "policy.safetensors"), "--episodes", "2"]
    assert main([*argv, "--out", str(rrd)]) == 0
    assert rrd.stat().st_size > 0 and "episode 1:" in capsys.readouterr().out
    err = _usage_error(capsys, [*argv, "--sampler", "rad", "--out", str(rrd)])
    assert "--sampler: a buttons-and-rooms agent's env comes from its config" in err


def test_pretrain_logs_through_torchrl_and_keeps_the_bar_clean(tmp_path):
    pytest.importorskip("torchrl")
    out = tmp_path / "pre"
    code = (
        "import sys\nfrom rad_envs.cli import main\n"
        f"sys.exit(main(['pretrain', '--steps', '1024', '--num-envs', '4', '--steps-per-env',"
        f" '256', '--minibatches', '4', '--sampler', 'reach', '--max-size', '4', '--n-tokens', "
        f"'4', '--output', {str(out)!r}]))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    assert run.returncode == 0, run.stderr
    # torchrl's INFO lines (its replay buffer's "Initialized ...") never reach the bar's stream
    assert "[torchrl][INFO]" not in run.stderr, run.stderr
    info = json.loads((out / "rad_encoder.json").read_text())
    assert info["metadata"]["trained_by"].startswith("rad-envs pretrain --steps 1024")
    steps = (out / "logs" / "pretrain" / "scalars" / "return_mean_last.csv").read_text().split()
    assert [int(r.split(",")[0]) for r in steps] == [1024]


def test_config_file_values_of_the_wrong_kind_are_usage_errors(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('seed = "abc"\n')
    err = _usage_error(capsys, ["pretrain", "--config", str(bad)])
    assert "seed: expected a value like 0, got 'abc'" in err
    bad.write_text("progress = 1\n")
    assert "progress: expected a value like True" in _usage_error(
        capsys, ["pretrain", "--config", str(bad)]
    )
    bad.write_text("[table\n")
    assert "is not valid toml" in _usage_error(capsys, ["pretrain", "--config", str(bad)])


#: Every --help of a trainer and a usage error of each: none may import torch.
NO_TORCH_ARGVS = [
    ["train", "--help"],
    ["train", "--env", "rad/Rooms2-v0", "--help"],
    ["pretrain", "--help"],
    ["demo", "--help"],
    ["train", "--num-envs", "0"],
    ["train", "--grid-size", "4"],
    ["train", "--env", "rad/Buttons2-v0", "--hidden", "-1"],
    ["pretrain", "--max-size", "300"],
    ["demo", "--episodes", "-1"],
    ["train", "--bogus-option"],
]


def test_help_and_usage_errors_never_import_torch():
    # One interpreter for all: torch imported by any of them stays in sys.modules.
    code = (
        "import sys\nfrom rad_envs.cli import main\n"
        f"for argv in {NO_TORCH_ARGVS!r}:\n"
        "    try:\n        main(argv)\n    except SystemExit as e:\n"
        "        assert e.code in (0, 2), (argv, e.code)\n"
        "    assert 'torch' not in sys.modules, argv\n"
        "print('ok')\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-3000:]
    assert "Traceback" not in run.stderr


@pytest.mark.parametrize(
    "argv, toml, message",
    [
        (["train", "--seed", str(2**64)], None, "seed: must be in 0..2**64-1"),
        (["train", "--num-envs", str(2**40)], None, "num_envs: must be in 1..4096"),
        (["train", "--eval-episodes", str(10**9)], None, "eval_episodes: must be in 1..4096"),
        (["train", "--n-letters", "27"], None, "n_letters: must be in 2..26"),
        (["train", "--grid-size", "4"], None, "grid_size"),
        (["train"], "grid_size = 4\n", "grid_size"),
        (["train"], 'logger = "bogus"\n', "logger: expected one of"),
        (["train"], "seed = 18446744073709551616\n", "seed: must be in 0..2**64-1"),
        (["pretrain", "--max-size", "300"], None, "max_size: must be in 1..255"),
        (["pretrain", "--max-conjuncts", "2"], None, "max_conjuncts: conjunction games need"),
        (
            ["pretrain", "--and-node", "--max-conjuncts", "3", "--min-conjuncts", "4"],
            None,
            "min_conjuncts: must be in 1..3, got 4",
        ),
        (
            ["pretrain", "--and-node", "--max-conjuncts", "2", "--p-conjuncts", "-1"],
            None,
            "p_conjuncts: must be a finite number in (0, 1e+06]",
        ),
        (["demo", "--episodes", "-1"], None, "episodes: must be in 1..1000"),
    ],
)
def test_config_bounds_are_usage_errors_before_any_work(tmp_path, capsys, argv, toml, message):
    out = tmp_path / "run"
    argv = [*argv, "--output", str(out)]
    if toml is not None:
        (tmp_path / "c.toml").write_text(toml)
        argv += ["--config", str(tmp_path / "c.toml")]
    err = _usage_error(capsys, argv)
    assert message in err and "Traceback" not in err, err
    assert not out.exists()  # nothing written: the check came first


def test_config_file_that_is_not_utf8_is_a_usage_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"seed = 1\n\xff\xfe\n")
    err = _usage_error(capsys, ["train", "--config", str(bad)])
    assert "is not UTF-8 text" in err and "Traceback" not in err


def test_record_agent_given_an_encoder_file_is_a_usage_error(capsys):
    pytest.importorskip("torchrl")
    encoder = ROOT / "rad_envs" / "data" / "rad_12.safetensors"
    err = _usage_error(capsys, ["record", "--agent", str(encoder), "--out", "/dev/null"])
    assert "--agent: cannot load" in err and "Traceback" not in err


def test_tensorboard_logger_without_tensorboard_is_a_usage_error(tmp_path, capsys, monkeypatch):
    from rad_envs import cli

    real = cli.importlib.util.find_spec
    monkeypatch.setattr(
        cli.importlib.util, "find_spec", lambda n, *a: None if n == "tensorboard" else real(n, *a)
    )
    out = tmp_path / "run"
    err = _usage_error(capsys, ["train", "--logger", "tensorboard", "--output", str(out)])
    assert "logger: tensorboard needs the tensorboard package" in err, err
    assert "Traceback" not in err and not (out / "config.json").exists()


def test_config_file_alias_frames_and_budget_note(tmp_path, capsys):
    from rad_envs.cli import TrainOptions, parse_command
    from rad_envs.train.config import LetterPPOConfig

    toml = tmp_path / "run.toml"
    toml.write_text("frames = 4096\n")
    _, config = parse_command(
        ["--config", str(toml)], "rad-envs train", TrainOptions, LetterPPOConfig()
    )
    assert config.total_frames == 4096
    assert capsys.readouterr().err == ""  # a whole number of batches: nothing to say
    toml.write_text("frames = 4096\ntotal_frames = 2048\n")
    assert "repeats total_frames" in _usage_error(capsys, ["train", "--config", str(toml)])
    # 3000 frames are one batch of 2048 and a part: the run says what it trains.
    parse_command(["--frames", "3000"], "rad-envs train", TrainOptions, LetterPPOConfig())
    err = capsys.readouterr().err
    assert "--total-frames 3000 is not a whole number of batches of 2048" in err, err
    assert "the run trains 2048 frames (1 update)" in err, err


def test_train_resume_continues_an_interrupted_run(tmp_path, monkeypatch, capsys):
    pytest.importorskip("torchrl")
    from safetensors.torch import load_file

    from rad_envs.train import loggers

    args = ["train", "--env", "rad/Rooms2-v0", "--frames", "768", "--num-envs", "4"]
    args += ["--steps-per-env", "64", "--max-episode-steps", "40", "--hidden", "32"]
    args += ["--conv", "8", "8", "--eval-every", "512", "--eval-episodes", "4", "--no-progress"]
    assert main([*args, "--output", str(tmp_path / "straight")]) == 0

    class Stop(Exception):
        pass

    log = loggers.RunLog.log

    def stop_at_512(self, row, step):
        log(self, row, step)
        if step == 512:
            raise Stop

    run = tmp_path / "run"
    monkeypatch.setattr(loggers.RunLog, "log", stop_at_512)
    with pytest.raises(Stop):
        main([*args, "--checkpoint-every", "256", "--output", str(run)])
    monkeypatch.undo()
    assert not (run / "policy.safetensors").exists()
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    a = load_file(str(tmp_path / "straight" / "policy.safetensors"))
    b = load_file(str(run / "policy.safetensors"))
    assert a.keys() == b.keys() and all(torch_equal(a[k], b[k]) for k in a)
    err = _usage_error(capsys, ["train", "--resume", str(tmp_path / "nowhere")])
    assert "--resume" in err and "no config.json" in err


def torch_equal(a, b):
    import torch

    return torch.equal(a, b)


def test_pretrain_prints_its_resolved_config_with_conjunction_games(capsys, tmp_path):
    argv = ["pretrain", "--and-node", "--max-conjuncts", "3", "--sampler", "rad,reach"]
    assert main([*argv, "--print-config"]) == 0
    resolved = json.loads(capsys.readouterr().out)
    assert resolved["max_conjuncts"] == 3 and resolved["min_conjuncts"] == 1
    assert resolved["p_conjuncts"] == 0.5 and resolved["and_node"] is True
    assert resolved["print_config"] is False  # the output reruns the run as a --config file
    config = tmp_path / "c.json"
    config.write_text(json.dumps(resolved))
    assert main(["pretrain", "--config", str(config), "--print-config"]) == 0
    assert json.loads(capsys.readouterr().out) == resolved
