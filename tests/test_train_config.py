"""The trainers' configs: every config either fails ``validate()`` naming a field or starts.

A run that validates must reach its first PPO update without an error: every bound the run
relies on is checked by ``validate()`` before any work. The property test draws hostile values
(wrong types, out-of-range and boundary ints, NaN and infinities, unknown names) for one or two
fields of a tiny valid config at a time and runs each config that validates up to its first
update.
"""

import dataclasses
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("torchrl")

from rad_envs.train import buttons_rooms, letter, pretrain  # noqa: E402
from rad_envs.train.config import (  # noqa: E402
    ButtonsRoomsPPOConfig,
    LetterPPOConfig,
    PretrainConfig,
)

TINY = {
    "letter": LetterPPOConfig(
        total_frames=512,
        num_envs=8,
        steps_per_env=64,
        minibatch_size=256,
        eval_every=512,
        eval_episodes=4,
        ood_episodes=4,
    ),
    "buttons_rooms": ButtonsRoomsPPOConfig(
        layout="2rooms_2agents",
        tasks="reach",
        total_frames=256,
        num_envs=4,
        steps_per_env=16,
        max_episode_steps=8,
        hidden=16,
        conv=(4, 4),
        eval_every=256,
        eval_episodes=2,
    ),
    "pretrain": PretrainConfig(
        total_frames=256,
        num_envs=4,
        steps_per_env=64,
        minibatches=4,
        sampler="reach",
        max_size=4,
        n_tokens=4,
    ),
}
TRAIN = {
    "letter": letter.train,
    "buttons_rooms": buttons_rooms.train,
    "pretrain": pretrain.pretrain,
}
MODULES = {"letter": letter, "buttons_rooms": buttons_rooms, "pretrain": pretrain}

#: Ints near every bound the configs have (0, 1, the powers of two of the core's types, ...).
EDGE_INTS = [0, -1, 1, 2, 3, 27, 255, 256, 300, 4097, 2**20 + 1, 2**31, 2**32 - 1, 2**40]
EDGE_INTS += [10**9, 2**62 + 1, 2**63, 2**64 - 1, 2**64]
HOSTILE = st.one_of(
    st.integers(-3, 40),
    st.sampled_from(EDGE_INTS),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), -0.5, 0.0, 0.5, 1.0, 2.0]),
    st.sampled_from([None, True, "", "bogus", "rad", "reach", (), (0,), (4, 4), (2**40,)]),
)
#: Values of the fields whose valid settings start worker processes (or other nodes): only
#: ``1``/``None`` of those is drawn valid, so that a drawn run stays in this process.
SPECIAL = {
    "collectors": st.sampled_from([1, 0, -1, 3, 2**40, "2", None]),
    "distributed": st.sampled_from([None, "bogus", 1]),
    "threads": st.sampled_from([1, 0, -1, 2**40, 1.5]),
}


class _Started(Exception):
    """Raised in place of the first PPO update: the run got that far."""


def _names_a_field(message: str, config) -> bool:
    """Whether ``message`` starts with ``field[, field...]:`` of ``config``'s fields."""
    head = re.match(r"([a-z_]+(?:, [a-z_]+)*)(?: \([^)]*\))?:", message)
    fields = {f.name for f in dataclasses.fields(config)}
    return head is not None and all(n in fields for n in head.group(1).split(", "))


@settings(max_examples=30, deadline=None)
@given(data=st.data(), kind=st.sampled_from(sorted(TINY)))
def test_every_config_fails_validate_naming_a_field_or_starts(data, kind):
    base = TINY[kind]
    names = [f.name for f in dataclasses.fields(base)]
    drawn = data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=2, unique=True))
    values = {n: data.draw(SPECIAL.get(n, HOSTILE), label=n) for n in drawn}
    config = dataclasses.replace(base, **values)
    try:
        config.validate()
    except (ValueError, TypeError) as e:
        assert _names_a_field(str(e), config), str(e)
        return
    mp = pytest.MonkeyPatch()

    def started(*args, **kwargs):
        raise _Started

    mp.setattr(MODULES[kind], "ppo_update", started)
    try:
        with pytest.raises(_Started):
            TRAIN[kind](config)
    finally:
        mp.undo()


@pytest.mark.parametrize(
    "kind, values, field",
    [
        ("letter", {"seed": 2**64}, "seed"),
        ("letter", {"num_envs": 2**40}, "num_envs"),
        ("letter", {"eval_episodes": 10**9}, "eval_episodes"),
        ("letter", {"n_letters": 27}, "n_letters"),
        ("letter", {"n_letters": 1}, "n_letters"),
        ("letter", {"n_letters": 13, "encoder": "frozen"}, "n_letters"),
        ("letter", {"n_letters": 11, "pretrained": "rad-paper"}, "n_letters"),
        ("letter", {"grid_size": 4}, "grid_size"),
        ("letter", {"lr": float("nan")}, "lr"),
        ("letter", {"gamma": float("inf")}, "gamma"),
        ("letter", {"num_envs": True}, "num_envs"),
        ("letter", {"encoder": "bogus"}, "encoder"),
        ("pretrain", {"max_size": 300}, "max_size"),
        ("pretrain", {"n_tokens": 1}, "n_tokens"),
        ("pretrain", {"init": "missing.safetensors"}, "init"),
        ("buttons_rooms", {"conv": (4,) * 9}, "conv"),  # a 9x9 layout
        ("buttons_rooms", {"layout": "bogus"}, "layout"),
        ("buttons_rooms", {"seed": 2**64 - 1}, "eval_seed"),
    ],
)
def test_bounds_a_run_relies_on_fail_validate_naming_the_field(kind, values, field):
    config = dataclasses.replace(TINY[kind], **values)
    with pytest.raises((ValueError, TypeError)) as e:
        config.validate()
    assert str(e.value).startswith(field) or f", {field}" in str(e.value).split(":")[0], e.value


def test_frozen_encoders_serve_every_alphabet_they_cover():
    # rad-12 reads 12 tokens, rad-paper 10: a world of that many letters validates.
    dataclasses.replace(TINY["letter"], n_letters=12, pretrained="rad-12").validate()
    dataclasses.replace(TINY["letter"], n_letters=10, pretrained="rad-paper").validate()
