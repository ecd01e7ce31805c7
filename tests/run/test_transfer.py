"""Transfer metrics: Wilson bounds, robust reach/settle, AUC, and the summary block."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binomtest

from intersection_adapt.records.curves import CurvePoint, hold_window, robust_hold
from intersection_adapt.run.transfer import (
    auc,
    base_env_steps,
    lower_bounds,
    robust_reach,
    robust_settle,
    transfer_metrics,
    wilson,
)


def _curve(accs: list[float], every: int = 1000) -> list[CurvePoint]:
    return [CurvePoint(i * every, i, 0.0, a, 0.0, 0.0, 1 - a, 0.0) for i, a in enumerate(accs)]


@pytest.mark.parametrize("k, n", [(0, 10), (9, 10), (180, 200), (500, 500), (37, 113)])
def test_wilson_matches_scipy(k, n) -> None:
    ci = binomtest(k, n).proportion_ci(method="wilson")
    assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_lower_bound_of_90_percent_over_200_episodes_is_085() -> None:
    # the documented equivalence: over 200 episodes, lower bound >= 0.85 iff >= 90% safe
    assert wilson(180, 200)[0] >= 0.85 > wilson(179, 200)[0]


def test_one_lucky_evaluation_does_not_reach_or_settle() -> None:
    # 50 episodes at 0.92 has a lower bound of 0.81: not enough; 200 episodes at 0.92 is.
    lucky = _curve([0.5, 0.92, 0.6, 0.7])
    assert robust_reach(lucky, 50, 0.85) is None
    assert robust_reach(lucky, 200, 0.85) == 1000
    assert robust_settle(lucky, 200, 0.85) is None  # it fell back


def test_settle_is_the_first_evaluation_after_which_the_bound_stays_up() -> None:
    points = _curve([0.2, 0.95, 0.5, 0.93, 0.96, 0.95])
    assert robust_reach(points, 200, 0.85) == 1000
    assert robust_settle(points, 200, 0.85) == 3000
    assert robust_settle(_curve([0.95, 0.96]), 200, 0.85) == 0


def test_auc_is_the_normalised_trapezoid() -> None:
    assert auc(_curve([0.0, 1.0])) == pytest.approx(0.5)
    assert auc(_curve([1.0, 1.0, 1.0])) == pytest.approx(1.0)
    assert auc(_curve([0.0, 0.5, 1.0, 1.0])) == pytest.approx((0.25 + 0.75 + 1.0) / 3)


def test_base_env_steps_reads_the_record_beside_the_checkpoint(tmp_path) -> None:
    zip_ = tmp_path / "dqn-gap80.zip"
    zip_.write_bytes(b"")
    assert base_env_steps(zip_) is None
    (tmp_path / "dqn-gap80.json").write_text(json.dumps({"env_steps": 60000}))
    assert base_env_steps(zip_) == 60000
    (tmp_path / "dqn-gap80.json").write_text(json.dumps({"env_steps": None, "labelled_states": 7}))
    assert base_env_steps(zip_) == 7
    assert base_env_steps(None) == 0


@pytest.mark.parametrize(
    ("k", "n", "low"),
    # k / n * n falls just below k for these: int() would count one safe episode fewer
    [(57, 100, 0.4722), (58, 100, 0.4821), (29, 50, 0.4423), (113, 200, 0.4958)],
)
def test_lower_bounds_count_the_episodes_the_accuracy_came_from(k, n, low) -> None:
    (point,) = _curve([k / n])
    assert k / n * n < k  # the floating-point trap
    (bound,) = lower_bounds([point], n)
    scipy_low = binomtest(k, n).proportion_ci(method="wilson").low  # an independent Wilson
    assert bound == pytest.approx(scipy_low, abs=1e-12)
    assert bound == pytest.approx(low, abs=1e-4)
    assert bound > binomtest(k - 1, n).proportion_ci(method="wilson").low + 1e-3


def test_auc_by_hand() -> None:
    # accuracies 0.2, 0.6, 1.0 at 0, 1000, 3000 steps: trapezoids 400 + 1600 = 2000 over 3000
    points = [
        CurvePoint(s, 0, 0.0, a, 0.0, 0.0, 0.0, 0.0)
        for s, a in ((0, 0.2), (1000, 0.6), (3000, 1.0))
    ]
    assert auc(points) == pytest.approx(2000 / 3000)
    assert auc(points[:1]) == 0.2  # one evaluation: its accuracy


# --- properties ------------------------------------------------------------------------------


@given(n=st.integers(1, 2000), data=st.data())
def test_wilson_bounds_are_monotone_in_k_and_contain_the_proportion(n, data) -> None:
    k = data.draw(st.integers(0, n - 1))
    lo, hi = wilson(k, n)
    lo2, hi2 = wilson(k + 1, n)
    assert (lo < lo2 and hi < hi2) or (hi == hi2 == 1.0)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_of_no_episodes_is_undefined_and_of_one_is_an_interval() -> None:
    assert all(np.isnan(wilson(0, 0)))
    lo, hi = wilson(1, 1)
    assert hi == 1.0 and 0.0 < lo < 0.5
    lo, hi = wilson(0, 1)
    assert lo == 0.0 and 0.5 < hi < 1.0
    ref = binomtest(1, 1).proportion_ci(method="wilson")
    assert (lo, hi) == pytest.approx((1 - ref.high, 1 - ref.low))


def test_every_field_of_the_transfer_block_by_hand() -> None:
    # curve 0.6, 0.8, 0.95, 0.96 at 0..3000 steps over 200 episodes: bounds 0.53, 0.74, 0.91, 0.92
    m = transfer_metrics(
        points=_curve([0.6, 0.8, 0.95, 0.96]),
        curve_episodes=200,
        bound=0.85,
        final={
            "accuracy": 0.9,
            "episodes": 500,
            "frozen": 0.04,
            "rejected_gaps_mean": 0.3,
            "median_delay_s": 1.2,
        },
        scratch_initial_accuracy=0.1,
        scratch=SimpleNamespace(transfer=SimpleNamespace(auc=0.4)),
        base_steps=60000,
        safety={
            "policy": {"safe": 3, "collision": 2, "unsafe": 1},
            "expert": {"safe": 5, "frozen": 4},  # one outcome in both behaviours, one in one
        },
        source={"gap_px": 80.0, "before": 0.97, "after": 0.7},
    )
    area = (700 + 875 + 955) / 3000  # trapezoids of 1000 steps each
    ci = binomtest(450, 500).proportion_ci(method="wilson")
    assert m.criterion == "Wilson 95% lower bound >= 0.85 over 200 episodes"
    assert (m.initial_accuracy, m.scratch_initial_accuracy) == (0.6, 0.1)
    assert m.jumpstart == pytest.approx(0.5)
    assert (m.steps_to_reach, m.steps_to_settle) == (2000, 2000)
    assert m.auc == pytest.approx(area, abs=1e-12)
    assert m.final_accuracy == 0.9 and m.final_episodes == 500
    assert m.final_accuracy_ci == pytest.approx([ci.low, ci.high], abs=1e-12)
    assert m.scratch_auc == 0.4 and m.transfer_ratio == pytest.approx(area / 0.4)
    assert (m.base_env_steps, m.adapt_env_steps, m.total_env_steps) == (60000, 3000, 63000)
    assert m.training_outcomes == {"safe": 8, "unsafe": 1, "collision": 2, "frozen": 4}
    assert m.training_outcomes_by_behaviour["expert"] == {"safe": 5, "frozen": 4}
    assert (m.source_gap_px, m.source_accuracy_before, m.source_accuracy_after) == (80.0, 0.97, 0.7)
    assert m.forgetting == pytest.approx(0.27, abs=1e-12)
    assert (m.frozen_share, m.rejected_gaps_mean, m.median_delay_s) == (0.04, 0.3, 1.2)


def test_the_transfer_block_without_scratch_base_record_or_source_before() -> None:
    common = dict(
        points=_curve([0.1, 0.3]),
        curve_episodes=50,
        bound=0.85,
        final={"accuracy": 0.3, "episodes": 50},
        scratch_initial_accuracy=0.1,
        safety={},
    )
    m = transfer_metrics(
        **common, scratch=None, base_steps=None, source={"gap_px": 120.0, "after": 0.2}
    )
    assert m.scratch_auc is None and m.transfer_ratio is None
    assert m.base_env_steps is None and m.total_env_steps is None
    assert m.source_accuracy_before is None and m.forgetting is None
    assert m.steps_to_reach is None and m.steps_to_settle is None
    assert m.training_outcomes == {"safe": 0, "unsafe": 0, "collision": 0, "frozen": 0}
    zero = SimpleNamespace(transfer=SimpleNamespace(auc=0.0))
    m = transfer_metrics(**common, scratch=zero, base_steps=0, source={"gap_px": 1.0, "after": 0})
    assert m.scratch_auc == 0.0 and m.transfer_ratio is None  # no ratio to a zero area
    assert m.total_env_steps == 1000


def test_auc_of_a_curve_that_never_left_step_zero_is_its_last_accuracy() -> None:
    points = [CurvePoint(0, 0, 0.0, a, 0.0, 0.0, 0.0, 0.0) for a in (0.2, 0.7)]
    assert auc(points) == 0.7
    assert auc(_curve([0.2, 0.4])) == pytest.approx(0.3)  # two points: one trapezoid


def test_base_env_steps_falls_back_to_the_run_folders_summary(tmp_path) -> None:
    zip_ = tmp_path / "run" / "final.zip"
    zip_.parent.mkdir()
    (zip_.parent / "summary.json").write_text(json.dumps({"env_steps": 1234}))
    assert base_env_steps(zip_) == 1234
    zip_.with_suffix(".json").write_text("not json")  # an unreadable record is skipped
    assert base_env_steps(zip_) == 1234
    zip_.with_suffix(".json").write_text(json.dumps({"env_steps": 99, "labelled_states": 5}))
    assert base_env_steps(zip_) == 99  # the record beside the checkpoint comes first
    zip_.with_suffix(".json").write_text(json.dumps({"other": 1}))
    assert base_env_steps(zip_) is None  # a record without either count: unknown


def test_a_lower_bound_exactly_at_the_bound_counts_as_reached_and_settled() -> None:
    points = _curve([0.3, 0.9, 0.9])
    (exact,) = lower_bounds(points[1:2], 200)  # 180/200: the bound itself
    assert robust_reach(points, 200, exact) == 1000
    assert robust_settle(points, 200, exact) == 1000
    assert robust_settle(_curve([0.2, 0.95]), 200, 0.85) == 1000  # up only at the last one
    assert robust_settle(_curve([0.95, 0.2]), 200, 0.85) is None  # down at the last one


def test_auc_of_curves_with_a_repeated_or_a_one_step_end() -> None:
    repeated = [
        CurvePoint(s, 0, 0.0, a, 0.0, 0.0, 0.0, 0.0) for s, a in ((0, 0), (0, 0.5), (1000, 1))
    ]
    assert auc(repeated) == pytest.approx(750 / 1000)  # the zero-width trapezoid adds nothing
    assert auc(_curve([0.0, 1.0], every=1)) == pytest.approx(0.5)  # a one-step curve


def test_wilson_is_exactly_one_at_k_equal_n_where_the_formula_falls_short() -> None:
    # at n = 10 the formula's upper bound is 1 - 1e-16: the bound at k = n is exactly 1
    assert wilson(10, 10)[1] == 1.0 and wilson(13, 13)[1] == 1.0


def test_hold_needs_the_window_of_consecutive_evaluations_and_ends_it() -> None:
    points = _curve([0.95, 0.95, 0.5, 0.95, 0.95, 0.95, 0.2])
    assert robust_hold(points, 200, 0.85, 3) == 5000  # the window's end, not its start
    assert robust_hold(points, 200, 0.85, 4) is None
    assert robust_hold(points, 200, 0.85, 1) == 0
    assert robust_settle(points, 200, 0.85) is None  # the old event: gone by the last point
    assert hold_window(_curve([0.0] * 5, every=10_000), 100_000) == 10
    assert hold_window(_curve([0.0]), 100_000) == 1


@given(
    st.lists(st.integers(170, 200), min_size=1, max_size=40),
    st.integers(1, 6),
    st.integers(0, 39),
)
def test_cutting_a_curve_later_never_changes_a_hold_it_already_had(counts, window, cut) -> None:
    """Rule 1's property: ``steps_to_hold`` is a stopping time. For every budget cut after
    the event, the cut curve has the same event; the old settle event has no such property
    (some cut changes it, over these curves: the test's witness)."""
    points = _curve([k / 200 for k in counts])
    full = robust_hold(points, 200, 0.85, window)
    cut = min(cut, len(points) - 1)
    shorter = robust_hold(points[: cut + 1], 200, 0.85, window)
    if full is not None and full <= points[cut].steps:
        assert shorter == full
    elif full is None:
        assert shorter is None
    else:  # the cut comes before the event: the shorter curve has not seen it
        assert shorter is None


def test_the_old_settle_event_is_not_a_stopping_time() -> None:
    """The witness the property test's docstring names: cut later, settle moves."""
    points = _curve([0.95, 0.95, 0.95, 0.5, 0.95])
    assert robust_settle(points[:3], 200, 0.85) == 0
    assert robust_settle(points, 200, 0.85) == 4000
    assert robust_hold(points[:3], 200, 0.85, 2) == robust_hold(points, 200, 0.85, 2) == 1000
