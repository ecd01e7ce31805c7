"""Study statistics on hand-made arrays."""

import numpy as np
import pytest

from intersection_adapt.analysis.stats import (
    bootstrap_ci,
    iqm,
    prob_improvement,
    prob_improvement_ci,
    ranks,
    spearman,
    spearman_ci,
)


def test_iqm_trims_a_quarter_each_side() -> None:
    assert iqm(np.array([0, 1, 2, 3, 100, -100, 2, 1])) == pytest.approx(1.5)
    assert iqm(np.array([5.0])) == 5.0


def test_bootstrap_ci_brackets_the_statistic() -> None:
    rng = np.random.default_rng(0)
    mean, lo, hi = bootstrap_ci(np.arange(10.0), np.mean, rng)
    assert lo < mean == 4.5 < hi
    assert bootstrap_ci(np.ones(4), np.mean, rng) == (1.0, 1.0, 1.0)
    # the percentile CI of a mean of 100 values is close to mean +- 1.96 sd / sqrt(n)
    x = np.arange(100.0)
    mean, lo, hi = bootstrap_ci(x, np.mean, np.random.default_rng(1), resamples=4000)
    half = 1.96 * x.std() / np.sqrt(len(x))
    assert lo == pytest.approx(mean - half, abs=0.6) and hi == pytest.approx(mean + half, abs=0.6)


@pytest.mark.parametrize(
    ("x", "y", "p"),
    [([2, 3], [0, 1], 1.0), ([0, 1], [2, 3], 0.0), ([1, 1], [1, 1], 0.5), ([1, 3], [2, 2], 0.5)],
)
def test_probability_of_improvement(x, y, p) -> None:
    assert prob_improvement(np.array(x), np.array(y)) == p


def test_probability_of_improvement_ci() -> None:
    p, lo, hi = prob_improvement_ci(np.arange(5.0) + 10, np.arange(5.0), np.random.default_rng(0))
    assert p == lo == hi == 1.0


def test_ranks_and_spearman() -> None:
    np.testing.assert_array_equal(ranks(np.array([3.0, 1.0, 1.0, 2.0])), [4, 1.5, 1.5, 3])
    assert spearman(np.array([1, 2, 3]), np.array([10, 20, 30])) == pytest.approx(1.0)
    assert spearman(np.array([1, 2, 3]), np.array([3, 2, 1])) == pytest.approx(-1.0)
    assert np.isnan(spearman(np.array([1, 1, 1]), np.array([1, 2, 3])))
    rho, lo, _ = spearman_ci(np.arange(20.0), np.arange(20.0) ** 2, np.random.default_rng(0))
    assert rho == pytest.approx(1.0) and lo == pytest.approx(1.0)
