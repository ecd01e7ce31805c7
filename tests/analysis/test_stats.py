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
    mean, lo, hi = bootstrap_ci(np.arange(10.0), np.mean, rng, 2000)
    assert lo < mean == 4.5 < hi
    assert bootstrap_ci(np.ones(4), np.mean, rng, 2000) == (1.0, 1.0, 1.0)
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
    p, lo, hi = prob_improvement_ci(
        np.arange(5.0) + 10, np.arange(5.0), np.random.default_rng(0), 500
    )
    assert p == lo == hi == 1.0


def test_ranks_and_spearman() -> None:
    np.testing.assert_array_equal(ranks(np.array([3.0, 1.0, 1.0, 2.0])), [4, 1.5, 1.5, 3])
    assert spearman(np.array([1, 2, 3]), np.array([10, 20, 30])) == pytest.approx(1.0)
    assert spearman(np.array([1, 2, 3]), np.array([3, 2, 1])) == pytest.approx(-1.0)
    assert np.isnan(spearman(np.array([1, 1, 1]), np.array([1, 2, 3])))
    rho, lo, _ = spearman_ci(np.arange(20.0), np.arange(20.0) ** 2, np.random.default_rng(0), 500)
    assert rho == pytest.approx(1.0) and lo == pytest.approx(1.0)


def test_the_mean_statistics_run_in_float64_whatever_the_input_precision() -> None:
    # float32 scores (as a torch evaluation gives them): the answer is the float64 one, bit for
    # bit; a float32 mean rounds differently (checked: the two differ on these values)
    x32 = np.random.default_rng(2).uniform(0, 1, 101).astype(np.float32)
    x64 = x32.astype(np.float64)
    assert float(np.sort(x32)[25:76].mean()) != float(np.sort(x64)[25:76].mean())  # can fail
    assert iqm(x32) == iqm(x64) == float(np.sort(x64)[25:76].mean())
    got = bootstrap_ci(x32, np.mean, np.random.default_rng(5), 300)
    assert got == bootstrap_ci(x64, np.mean, np.random.default_rng(5), 300)
    idx = np.random.default_rng(5).integers(101, size=(300, 101))  # the same draws, by hand
    boots = x64[idx].mean(axis=1)
    assert got == (
        float(x64.mean()),
        float(np.quantile(boots, 0.025)),
        float(np.quantile(boots, 0.975)),
    )


# --- against independent implementations and by hand ------------------------------------------
def test_iqm_matches_scipy_trim_mean_and_a_hand_case() -> None:
    from scipy.stats import trim_mean

    rng = np.random.default_rng(0)
    for n in (4, 8, 20, 100):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25), abs=1e-12)
    assert iqm(np.array([5, 1, 100, 2, 3])) == pytest.approx((2 + 3 + 5) / 3)  # 1 trimmed each
    assert iqm([1, 2, 3]) == 2.0  # a list of ints


def test_ranks_and_spearman_match_scipy_with_ties() -> None:
    from scipy.stats import rankdata, spearmanr

    rng = np.random.default_rng(1)
    x = rng.integers(0, 5, 30).astype(float)
    y = x + rng.integers(0, 3, 30)
    np.testing.assert_allclose(ranks(x), rankdata(x))
    assert spearman(x, y) == pytest.approx(spearmanr(x, y).statistic, abs=1e-12)
    assert np.isnan(spearman(np.ones(5), np.arange(5.0)))
    assert np.isnan(spearman(np.arange(5.0), np.ones(5)))


def test_the_bootstrap_draws_are_percentiles_of_resampled_runs() -> None:
    x = np.random.default_rng(2).normal(size=12)
    stat, low, high = bootstrap_ci(x, np.mean, np.random.default_rng(7), resamples=500)
    idx = np.random.default_rng(7).integers(0, 12, size=(500, 12))  # the same draws, by hand
    boots = x[idx].mean(axis=1)
    assert stat == pytest.approx(x.mean())
    assert (low, high) == pytest.approx((np.quantile(boots, 0.025), np.quantile(boots, 0.975)))
    _, lo90, hi90 = bootstrap_ci(x, np.mean, np.random.default_rng(7), 500, level=0.9)
    assert low < lo90 < stat < hi90 < high


def test_the_probability_ci_resamples_each_condition_on_its_own() -> None:
    x, y = np.array([3.0, 1.0, 4.0, 1.0, 5.0]), np.array([2.0, 7.0, 1.0])
    p, low, high = prob_improvement_ci(x, y, np.random.default_rng(3), resamples=400)
    rng, boots = np.random.default_rng(3), []
    for _ in range(400):
        xs = x[rng.integers(0, 5, 5)]
        ys = y[rng.integers(0, 3, 3)]
        boots.append(prob_improvement(xs, ys))
    assert p == pytest.approx(prob_improvement(x, y))
    assert (low, high) == pytest.approx((np.quantile(boots, 0.025), np.quantile(boots, 0.975)))
    assert prob_improvement([1.0], [1.0]) == 0.5 and prob_improvement([2.0], [1.0]) == 1.0


def test_the_spearman_ci_resamples_pairs() -> None:
    x = np.arange(10.0)
    rho, low, high = spearman_ci(x, 2 * x + 1, np.random.default_rng(4), resamples=300)
    assert (rho, low, high) == pytest.approx((1.0, 1.0, 1.0))  # resampled pairs stay monotone
    rng = np.random.default_rng(5)
    y = x + rng.normal(size=10) * 3
    rho, low, high = spearman_ci(x, y, np.random.default_rng(6), resamples=300)
    rng, boots = np.random.default_rng(6), []
    for _ in range(300):
        i = rng.integers(0, 10, 10)
        boots.append(spearman(x[i], y[i]))
    boots = np.array(boots)
    boots = boots[~np.isnan(boots)]
    assert (low, high) == pytest.approx((np.quantile(boots, 0.025), np.quantile(boots, 0.975)))
    assert rho == pytest.approx(spearman(x, y))
    rho, low, high = spearman_ci(np.ones(6), x[:6], np.random.default_rng(0), resamples=50)
    assert np.isnan(rho) and np.isnan(low) and np.isnan(high)


def test_spearman_with_tied_ranks_of_unit_spread_and_of_a_constant() -> None:
    import warnings

    from scipy.stats import spearmanr

    from intersection_adapt.analysis.stats import spearman

    x, y = [0, 0, 1, 1], [0, 1, 2, 3]  # x's ranks 1.5, 1.5, 3.5, 3.5 have a spread of exactly 1
    assert spearman(x, y) == pytest.approx(spearmanr(x, y).statistic, abs=1e-12)
    assert spearman(y, x) == pytest.approx(spearmanr(y, x).statistic, abs=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a constant side is undefined, without dividing by 0
        assert np.isnan(spearman([2, 2, 2, 2], y)) and np.isnan(spearman(y, [5, 5, 5, 5]))
