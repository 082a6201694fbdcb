"""``benchmarks/game_ties.py``: its first-move outcomes agree with the game env's first step."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from _scripts import load_script  # noqa: E402

from rad_envs.embedding import EmbeddingCache  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.train import evaluate as ev  # noqa: E402

ties = load_script("game_ties")


@pytest.mark.parametrize("name", ["ReachAvoid", "cReachAvoid"])
def test_first_moves_agree_with_one_step_of_the_game(name):
    torch.manual_seed(2)
    enc = RadEncoder(10, and_node=True).requires_grad_(False).eval()
    n, seed = 300, 11
    counts = ties.first_moves(enc, name, n, seed)
    sampler = ev.all_task_classes(10)[name]
    final, _, _ = ev.play(enc, EmbeddingCache(enc), sampler, n, seed, 1, policy="head")
    assert counts["win"] == (final > 0).sum() and counts["lose"] == (final < 0).sum()
    assert counts["tie"] + counts["go"] == (final == 0).sum()
    assert counts["tie"] == counts["tie, a win was there"] + counts["tie, no win there"]
    assert counts["tie"] > 0  # an untrained head plays into ties on these classes
    assert np.isclose(sum(counts[k] for k in ("win", "lose", "tie", "go")), n)
