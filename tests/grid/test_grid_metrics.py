"""Accuracy, Q errors, the paper's EPI / "settles at" wording, and confidence intervals."""

import numpy as np
import pytest

from grid.dp import true_q
from grid.metrics import bootstrap_ci, exact_accuracy, mse_q, mse_star, sampled_accuracy, settling
from grid.world import ORIGINAL, SWAPPED


@pytest.mark.parametrize(
    ("curve", "episodes", "label"),
    [
        ([0, 0.5, 1, 1, 1, 1], 20, "20"),
        ([0, 1, 0.5, 1, 1, 1], 30, "30"),
        ([1, 1, 1, 1, 1, 1], 0, "0"),
        ([0, 0.5, 0.23, 0.23, 0.23, 0.23], None, "settles at 23%"),
        ([0, 1, 1, 1, 1, 0], None, "does not settle"),
        ([0, 0.2, 0.4, 0.2, 0.4, 0.2], None, "does not settle"),
        ([0.3, 0, 0, 0, 0, 0], None, "settles at 0%"),
    ],
)
def test_settling(curve, episodes, label) -> None:
    s = settling(np.array(curve), eval_every=10, window=3)
    assert (s.episodes, s.label) == (episodes, label)


def test_mse_on_the_truth_is_zero_and_counts_the_right_pairs() -> None:
    q = true_q(ORIGINAL)
    q_hat = np.nan_to_num(q)[None]
    assert mse_star(q_hat, q)[0] == 0.0
    assert mse_q(q_hat, q)[0] == 0.0
    shifted = q_hat + 2.0
    assert mse_q(shifted, q)[0] == pytest.approx(4.0)
    # only optimal pairs count for MSE*: perturb a sub-optimal entry
    bumped = q_hat.copy()
    bumped[0, 1, 0] += 10.0  # (0, 1) up is off the grid, not optimal
    assert mse_star(bumped, q)[0] == 0.0
    assert mse_q(bumped, q)[0] == pytest.approx(100.0 / 28)
    assert mse_star(q_hat, true_q(SWAPPED))[0] > 0


def test_sampled_accuracy_is_close_to_exact() -> None:
    success = np.array([True, True, False, True, False, True, True])
    rng = np.random.default_rng(0)
    est = sampled_accuracy(np.tile(success, (2000, 1)), 250, rng)
    assert est.shape == (2000,)
    assert abs(est.mean() - exact_accuracy(success)) < 0.01
    assert est.std() > 0.01  # it is a noisy estimate


def test_bootstrap_ci() -> None:
    rng = np.random.default_rng(0)
    mean, lo, hi = bootstrap_ci(np.array([1.0, 2.0, 3.0, 4.0]), rng)
    assert mean == 2.5
    assert 1.0 <= lo < 2.5 < hi <= 4.0
    assert bootstrap_ci(np.array([3.0, 3.0]), rng) == (3.0, 3.0, 3.0)
    assert np.isnan(bootstrap_ci(np.array([]), rng)[0])


def test_the_grid_bootstrap_ci_replayed_by_hand() -> None:
    values = np.array([1.0, 4.0, 2.0, 8.0, 5.0])
    got = bootstrap_ci(values, np.random.default_rng(7), resamples=400, level=0.9)
    idx = np.random.default_rng(7).integers(0, 5, size=(400, 5))
    lo, hi = np.quantile(values[idx].mean(axis=1), [0.05, 0.95])
    assert got == (4.0, float(lo), float(hi))
    assert bootstrap_ci([3.0], np.random.default_rng(0), resamples=50) == (3.0, 3.0, 3.0)
    assert all(np.isnan(bootstrap_ci([], np.random.default_rng(0))))


def test_sampled_accuracy_keeps_the_leading_axes() -> None:
    success = np.zeros((2, 3, 4), bool)
    success[1, 2] = True  # every start of one cell succeeds
    success[0, 1, :2] = True  # half the starts of another
    got = sampled_accuracy(success, 1000, np.random.default_rng(0))
    assert got.shape == (2, 3)
    assert got[1, 2] == 1.0 and got[0, 0] == 0.0
    assert 0.45 < got[0, 1] < 0.55


def test_settling_reads_the_last_dip_the_final_value_and_the_window() -> None:
    s = settling(np.array([0.2, 1.0, 0.5, 1.0, 1.0]), eval_every=10, window=3)
    assert (s.episodes, s.final, s.label) == (30, 1.0, "30")  # after the last dip, not the first
    s = settling(np.array([0.1, 0.2, 0.857, 0.857, 0.857]), eval_every=10, window=3)
    assert (s.episodes, s.final, s.label) == (None, 0.857, "settles at 86%")
    s = settling(np.array([0.857, 0.857, 0.5, 0.857, 0.857]), eval_every=10, window=3)
    assert (s.final, s.label) == (0.857, "does not settle")  # the last 3 evaluations, not 2


def test_settling_counts_from_the_last_of_three_dips() -> None:
    s = settling(np.array([0.2, 1.0, 0.5, 1.0, 0.9, 1.0]), eval_every=10, window=3)
    assert s.episodes == 50  # after the dip at index 4, not the one at index 2
