"""Censored times: Kaplan-Meier by hand, medians beyond the data, the log-rank test, and the
two-level bootstrap's unit (the base, not the run)."""

import numpy as np
import pytest

from intersection_adapt.analysis.survival import (
    Times,
    kaplan_meier,
    logrank_p,
    two_level_bootstrap,
    two_level_means,
)


def test_a_run_that_never_got_there_is_censored_at_its_budget() -> None:
    t = Times.of([10_000, None, 30_000], [50_000, 60_000, 50_000])
    np.testing.assert_array_equal(t.steps, [10_000, 60_000, 30_000])
    np.testing.assert_array_equal(t.observed, [True, False, True])
    with pytest.raises(ValueError, match="one budget per run"):
        Times.of([1, 2], [5])


def test_kaplan_meier_by_hand_censored_runs_leave_the_risk_set() -> None:
    """Events at 10 and 50, censored at 20, 30, 40: S = 4/5 after 10, then 0 after 50 (one run
    at risk), so the median is 50. Dropping the censored runs would give 10, counting them as
    events 30."""
    km = kaplan_meier(Times.of([10, None, None, None, 50], [60, 20, 30, 40, 60]))
    np.testing.assert_array_equal(km.steps, [10, 20, 30, 40, 50])
    np.testing.assert_allclose(km.survival, [0.8, 0.8, 0.8, 0.8, 0.0], atol=1e-12)
    assert km.median == 50 and (km.runs, km.events) == (5, 2)


def test_the_median_ci_brackets_the_median_and_widens_with_the_level() -> None:
    rng = np.random.default_rng(0)
    events = rng.exponential(100.0, 40)
    budget = 150.0
    t = Times.of([e if e < budget else None for e in events], [budget] * 40)
    km95, km99 = kaplan_meier(t, 0.95), kaplan_meier(t, 0.99)
    assert km95.median_low <= km95.median <= km95.median_high
    assert km99.median_low <= km95.median_low and km95.median_high <= km99.median_high
    assert np.all(km95.low <= km95.survival + 1e-12) and np.all(km95.survival <= km95.high + 1e-12)


def test_a_median_beyond_the_data_is_none_not_a_number() -> None:
    """3 of 10 runs settle: the curve ends at 0.7, so the median (and its upper bound) lie
    beyond the budget; with no event at all the curve stays at 1."""
    t = Times.of([100, 200, 300] + [None] * 7, [1000] * 10)
    km = kaplan_meier(t)
    assert km.median is None and km.median_high is None
    assert km.survival.min() == pytest.approx(0.7)
    never = kaplan_meier(Times.of([None] * 4, [1000] * 4))
    assert never.median is None and never.events == 0 and never.survival.tolist() == [1.0]


def test_the_logrank_test_sees_separated_kinds_and_censoring() -> None:
    early = Times.of(list(range(1, 11)), [200] * 10)
    late = Times.of(list(range(100, 110)), [200] * 10)
    assert logrank_p(early, late) < 0.001
    assert logrank_p(early, early) == pytest.approx(1.0)
    censored_late = Times.of([None] * 10, [5] * 10)  # all censored at 5, before most events
    assert logrank_p(early, censored_late) > logrank_p(early, late)
    assert logrank_p(Times.of([None], [5]), Times.of([None], [9])) == 1.0
    same = Times.of([40] * 4, [100] * 4)  # every event at one step: no variance
    assert logrank_p(same, same) == 1.0


def test_the_two_level_bootstrap_resamples_bases_first() -> None:
    """Two bases, each three identical retraining runs (0s and 10s): a quarter of the draws
    pick base 0 twice, a quarter base 1 twice, so the 95% CI of the mean is [0, 10]. A
    bootstrap over the six runs alone would give about [1.7, 8.3]."""
    rng = np.random.default_rng(1)
    mean, low, high = two_level_bootstrap([np.zeros(3), np.full(3, 10.0)], rng)
    assert (mean, low, high) == (5.0, 0.0, 10.0)
    with pytest.raises(ValueError, match="at least one run"):
        two_level_bootstrap([np.zeros(3), np.zeros(0)], rng)


def test_the_two_level_mean_pools_runs_not_group_means() -> None:
    """Groups [0] and [10, 10, 10]: drawing both gives the pooled 30 / 4 = 7.5 (averaging
    group means would give 5); drawing one twice gives 0 or 10."""
    boots = two_level_means([np.zeros(1), np.full(3, 10.0)], np.random.default_rng(0), 800)
    assert set(np.round(boots, 9)) == {0.0, 7.5, 10.0}
    assert np.mean(boots == 7.5) == pytest.approx(0.5, abs=0.06)


def test_the_two_level_mean_resamples_runs_within_a_base() -> None:
    """One base of runs 0 and 10: its resampled means are 0, 5 and 10 at 1/4, 1/2, 1/4."""
    boots = two_level_means([np.array([0.0, 10.0])], np.random.default_rng(1), 4000)
    shares = [np.mean(boots == v) for v in (0.0, 5.0, 10.0)]
    assert shares == pytest.approx([0.25, 0.5, 0.25], abs=0.03)
    with pytest.raises(ValueError, match="at least one run"):
        two_level_means([np.zeros(2), np.zeros(0)], np.random.default_rng(0), 10)


def test_the_two_level_mean_of_curves_is_the_mean_of_each_point() -> None:
    """Curves (one vector per run) resample whole runs: each point's bootstrap means equal the
    scalar bootstrap of that point's values under the same draws, and a run's points move
    together (the two points of every resample differ by the runs' common offset of 1)."""
    groups = [np.array([[0.0, 1.0], [4.0, 5.0]]), np.array([[10.0, 11.0]])]
    curves = two_level_means(groups, np.random.default_rng(3), 500)
    assert curves.shape == (500, 2)
    for t in range(2):
        column = two_level_means([g[:, t] for g in groups], np.random.default_rng(3), 500)
        np.testing.assert_array_equal(curves[:, t], column)
    np.testing.assert_allclose(curves[:, 1] - curves[:, 0], 1.0)
    with pytest.raises(ValueError, match="one shape"):
        two_level_means([np.zeros((1, 2)), np.zeros((1, 3))], np.random.default_rng(0), 10)


def test_total_time_counts_the_bases_training_and_says_when_it_cannot_tell() -> None:
    """Rule 7: base 100 training steps + its median 30 = 130 against scratch's median; a
    scratch median beyond a budget that covers the base's total is later; a budget that
    ends before it, or a base beyond its data, cannot tell."""
    from intersection_adapt.analysis.survival import Times, total_time_text

    base = Times.of([20, 30, 40], [200] * 3)
    assert total_time_text(100, base, Times.of([50, 60, 70], [200] * 3), "hold").endswith(
        "DQN base 130, scratch 60: scratch sooner"
    )
    assert total_time_text(100, base, Times.of([150, 160, 170], [200] * 3), "hold").endswith(
        "scratch 160: DQN base sooner"
    )
    never = Times.of([None] * 3, [200] * 3)
    assert total_time_text(100, base, never, "hold").endswith("scratch beyond 200: DQN base sooner")
    short = Times.of([None] * 3, [120] * 3)
    assert "which end before that: cannot tell" in total_time_text(100, base, short, "hold")
    assert total_time_text(100, never, short, "hold").endswith(
        "DQN base beyond its data: cannot tell"
    )


def test_the_pointwise_ci_is_scipys_log_log_band_at_the_asked_level() -> None:
    """The band is scipy's ``log-log`` one at ``level`` (not its default 0.95 or its linear
    band); where it is undefined (the curve at 0) the upper bound reads 1 and the lower 0."""
    from scipy import stats

    t = Times.of([10, 20, 30, 40], [100] * 4)
    km = kaplan_meier(t, 0.8)
    with pytest.warns(RuntimeWarning):
        ci = stats.ecdf(t.censored_data()).sf.confidence_interval(0.8, method="log-log")
    np.testing.assert_allclose(km.low[:3], ci.low.probabilities[:3], rtol=1e-12)
    np.testing.assert_allclose(km.high[:3], ci.high.probabilities[:3], rtol=1e-12)
    assert np.isnan(ci.high.probabilities[3]) and (km.low[3], km.high[3]) == (0.0, 1.0)
    assert km.median == 20  # the survival reaches exactly one half at 20: at most one half


def test_without_an_event_the_curve_is_one_point_at_the_longest_run() -> None:
    never = kaplan_meier(Times.of([None] * 3, [500, 900, 700]))
    assert never.steps.tolist() == [900.0]
    assert (never.survival.tolist(), never.low.tolist(), never.high.tolist()) == ([1.0],) * 3
    assert (never.median_low, never.median_high, never.runs) == (None, None, 3)


def test_the_bootstrap_ci_is_the_percentiles_of_its_two_level_means() -> None:
    """At level 0.5 the CI is the 25th and 75th percentiles of ``two_level_means`` under the
    same draws, 2,000 of them unless asked otherwise."""
    groups = [np.array([0.0, 3.0]), np.array([5.0, 9.0, 1.0]), np.array([7.0])]
    mean, low, high = two_level_bootstrap(groups, np.random.default_rng(4), level=0.5)
    boots = two_level_means(groups, np.random.default_rng(4), 2000)
    assert mean == pytest.approx(25.0 / 6)
    assert (low, high) == (np.quantile(boots, 0.25), np.quantile(boots, 0.75))


def test_the_errors_say_exactly_what_is_wrong() -> None:
    with pytest.raises(ValueError, match=r"^one budget per run$"):
        Times.of([1, 2], [5])
    with pytest.raises(ValueError, match=r"^every group needs at least one run$"):
        two_level_means([np.zeros(0)], np.random.default_rng(0), 10)
    with pytest.raises(ValueError, match=r"^every run needs values of one shape$"):
        two_level_means([np.zeros((1, 2)), np.zeros((1, 3))], np.random.default_rng(0), 10)


def test_a_scratch_budget_that_ends_at_the_bases_total_still_says_the_base_is_sooner() -> None:
    """Scratch censored at 130 steps has a median beyond 130, the base's total exactly."""
    from intersection_adapt.analysis.survival import total_time_text

    base = Times.of([20, 30, 40], [200] * 3)
    at_total = Times.of([None] * 3, [130] * 3)
    assert total_time_text(100, base, at_total, "hold").endswith(
        "scratch beyond 130: DQN base sooner"
    )


def test_a_tie_in_total_time_is_neither_sooner() -> None:
    from intersection_adapt.analysis.survival import total_time_text

    base = Times.of([20, 30, 40], [200] * 3)
    tie = Times.of([120, 130, 140], [200] * 3)  # scratch's median 130, the base's total
    assert total_time_text(100, base, tie, "hold").endswith("scratch 130: neither sooner")
