"""``benchmarks/calibrate_head.py`` and the calibrated head shipped with ``rad-12-and``."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from _scripts import load_script  # noqa: E402

from rad_envs.embedding import EmbeddingCache  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder, shipped_path  # noqa: E402
from rad_envs.train import evaluate as ev  # noqa: E402

load_script("game_bound")
cal = load_script("calibrate_head")


def embeddings(enc, name, n=40, seed=3):
    left, right = ev.draw_pairs(ev.all_task_classes(10)[name], n, seed)
    cache = EmbeddingCache(enc)
    with torch.inference_mode():
        return ev._embed(cache, left).numpy(), ev._embed(cache, right).numpy()


def test_the_term_changes_the_head_only():
    torch.manual_seed(0)
    enc = RadEncoder(10, and_node=True).requires_grad_(False).eval()
    probe = cal.with_alpha(enc, 0.25)
    assert torch.equal(probe.policy_head_sym.weight, 0.25 * enc.policy_head.weight)
    for name in ("Reach", "cReachAvoid"):
        (a, b), (c, d) = embeddings(enc, name), embeddings(probe, name)
        assert np.array_equal(a, c) and np.array_equal(b, d)
        left, right = torch.from_numpy(a), torch.from_numpy(b)
        w, bias = enc.policy_head.weight, enc.policy_head.bias
        want = (1.25 * left - 0.75 * right) @ w.T + bias
        torch.testing.assert_close(probe.logits(left, right), want)
    back = probe.without_symmetric_head()
    assert back.policy_head_sym is None
    assert all(torch.equal(v, enc.state_dict()[k]) for k, v in back.state_dict().items())


def test_choose_takes_the_largest_smallest_share_and_the_first_of_a_tie():
    shares = {
        "0.0": {"A": 0.99, "B": 0.80},
        "0.1": {"A": 0.95, "B": 0.90},
        "0.2": {"A": 0.90, "B": 0.95},
        "0.3": {"A": 0.80, "B": 0.99},
    }
    assert cal.choose([0.0, 0.1, 0.2, 0.3], shares) == 0.1


def test_shares_are_solve_rates_over_the_best_possible():
    torch.manual_seed(1)
    enc = RadEncoder(10, and_node=True).requires_grad_(False).eval()
    classes = {n: ev.all_task_classes(10)[n] for n in ("Reach", "cReach")}
    best, shares = cal.shares_of(enc, classes, 30, 5, [0.0, 0.5])
    for name, sampler in classes.items():
        assert best[name] == cal.best_possible(sampler, 30, 5)
        for a in (0.0, 0.5):
            r = ev.evaluate_class(cal.with_alpha(enc, a), name, sampler, 30, 5, policy="acyclic")
            assert shares[str(a)][name] == pytest.approx(r.accepted / best[name])


def test_the_shipped_head_is_its_recorded_calibration():
    enc = RadEncoder.pretrained("rad-12-and", n_tokens=12)
    with open(shipped_path("rad-12-and").with_suffix(".json")) as f:
        record = json.load(f)["metadata"]["head_calibration"]
    a = record["alpha"]
    assert a == cal.choose(record["grid"], record["shares"])
    assert torch.equal(enc.policy_head_sym.weight, a * enc.policy_head.weight)
    assert record["seed"] != 1_000_003  # chosen on pairs other than the evaluation's
