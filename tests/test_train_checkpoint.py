"""Checkpoints: a run stopped and resumed ends as the same run straight through, both trainers."""

from dataclasses import replace
from types import SimpleNamespace

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from rad_envs.train import buttons_rooms, checkpoint, letter  # noqa: E402
from rad_envs.train.loggers import run_logged  # noqa: E402

# Columns that measure the machine, not the run.
TIMING = {"seconds", "train_seconds", "frames_per_s", "cache_hit_rate"}

LETTER = letter.LetterPPOConfig(
    sampler="reach",
    min_size=2,
    max_size=2,
    num_envs=4,
    steps_per_env=64,
    minibatch_size=64,
    total_frames=1024,
    eval_every=512,
    eval_episodes=16,
    lr=1e-3,
)
BUTTONS = buttons_rooms.ButtonsRoomsPPOConfig(
    layout="2rooms_2agents",
    tasks="rad",
    total_frames=1024,
    num_envs=4,
    steps_per_env=64,
    max_episode_steps=40,
    hidden=32,
    conv=(8, 8),
    eval_every=512,
    eval_episodes=8,
)


class Stop(Exception):
    """The interruption (a kill between two updates)."""


def _run(trainer, config, **kw):
    if trainer is letter:
        return trainer.train(config, ood=False, **kw)
    return trainer.train(config, **kw)


def _weights(trainer, result):
    mods = result.agent.network if trainer is letter else result.agent.modules
    return mods.state_dict()


def _comparable(curve):
    return [{k: v for k, v in row.items() if k not in TIMING} for row in curve]


@pytest.mark.parametrize(("trainer", "config"), [(letter, LETTER), (buttons_rooms, BUTTONS)])
def test_interrupted_and_resumed_equals_straight(tmp_path, trainer, config):
    straight = _run(trainer, config)

    def stop_at_768(row):
        if row["frames"] == 768:  # after update 3; the last checkpoint is update 2's
            raise Stop

    with pytest.raises(Stop):
        _run(trainer, config, on_update=stop_at_768, checkpoint_dir=tmp_path, checkpoint_every=512)
    saved = torch.load(checkpoint.path_in(tmp_path), weights_only=False)
    assert saved["progress"]["frames"] == 512 and saved["progress"]["update"] == 2
    seen = []
    resumed = _run(
        trainer,
        config,
        on_update=seen.append,
        checkpoint_dir=tmp_path,
        checkpoint_every=512,
        resume=True,
    )
    assert [r["frames"] for r in seen] == [768, 1024]  # only the rows after the checkpoint
    assert _comparable(resumed.curve) == _comparable(straight.curve)
    assert [r["frames"] for r in resumed.curve] == [0, 256, 512, 768, 1024]
    a, b = _weights(trainer, straight), _weights(trainer, resumed)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # the final checkpoint: resuming a finished run changes nothing
    again = _run(trainer, config, checkpoint_dir=tmp_path, checkpoint_every=512, resume=True)
    assert _comparable(again.curve) == _comparable(straight.curve)


def test_resume_refuses_another_config(tmp_path):
    _run(buttons_rooms, BUTTONS, checkpoint_dir=tmp_path, checkpoint_every=512)
    with pytest.raises(ValueError, match=r"differs in \['lr'\]"):
        _run(
            buttons_rooms,
            replace(BUTTONS, lr=1e-3),
            checkpoint_dir=tmp_path,
            checkpoint_every=512,
            resume=True,
        )
    with pytest.raises(ValueError, match="not 'letter'"):
        _run(letter, LETTER, checkpoint_dir=tmp_path, checkpoint_every=512, resume=True)


def test_bad_checkpoint_every_names_the_argument(tmp_path):
    with pytest.raises(ValueError, match="checkpoint_every"):
        _run(buttons_rooms, BUTTONS, checkpoint_dir=tmp_path, checkpoint_every=-1)
    with pytest.raises(ValueError, match="collectors=1"):
        _run(
            letter,
            replace(LETTER, collectors=2),
            checkpoint_dir=tmp_path,
            checkpoint_every=512,
        )


def _csv_log(directory):
    """Each metric's ``step,value`` lines in a run's CSV log (timings: the steps only)."""
    scalars = directory / "logs" / "letter" / "scalars"
    lines = {p.stem: p.read_text().splitlines() for p in scalars.glob("*.csv")}
    return {k: [x.split(",")[0] for x in v] if k in TIMING else v for k, v in lines.items()}


@pytest.fixture(scope="module")
def straight_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    opts = SimpleNamespace(output=out, logger="csv", progress=False)
    run_logged(letter.train, LETTER, opts, "letter", ood=False)
    return _csv_log(out)


# Where the run is killed: after update 3 has logged its row (the last checkpoint is update 2's,
# so the resumed run logs update 3 again), or after update 2 has written its checkpoint but
# before its row reached the log (the resumed run does not report that row).
KILLS = {"after-a-logged-row": (768, True), "between-checkpoint-and-log": (512, False)}


@pytest.mark.parametrize("kill", KILLS)
def test_a_resumed_runs_csv_log_equals_a_straight_runs(tmp_path, straight_log, kill):
    at, logged = KILLS[kill]
    opts = SimpleNamespace(output=tmp_path, logger="csv", progress=False)

    def killed(config, on_update, **kw):
        def hook(row):
            if row["frames"] == at and not logged:
                raise Stop
            on_update(row)
            if row["frames"] == at:
                raise Stop

        return letter.train(config, on_update=hook, **kw)

    kw = {"ood": False, "checkpoint_dir": tmp_path, "checkpoint_every": 512}
    with pytest.raises(Stop):
        run_logged(killed, LETTER, opts, "letter", **kw)
    before = ["0", "256", "512", "768"] if logged else ["0", "256"]
    assert [x.split(",")[0] for x in _csv_log(tmp_path)["update"]] == before
    run_logged(letter.train, LETTER, opts, "letter", resume=True, **kw)
    assert _csv_log(tmp_path) == straight_log
