"""What a learning curve says: first reach, settle, the summary and the CSV round trip."""

from __future__ import annotations

import pytest

from intersection_adapt.records.curves import (
    CurvePoint,
    first_reach,
    from_csv,
    settle,
    summarise,
    to_csv,
)


def _points(accuracies, every: int = 1000) -> list[CurvePoint]:
    return [
        CurvePoint(i * every, i * 10, float(i), a, 0.0, 1 - a, 0.0, -1.0)
        for i, a in enumerate(accuracies)
    ]


@pytest.mark.parametrize(
    ("acc", "reach", "settled"),
    [
        ([0.5, 0.95, 0.8, 0.92, 0.99], 1000, 3000),  # a relapse delays settling
        ([0.95, 0.96, 0.97], 0, 0),  # at the threshold from step 0: 0 steps, not "never"
        ([0.5, 0.6, 0.7], None, None),  # never
        ([0.5, 0.95, 0.5], 1000, None),  # reached, then fell: never settled
        ([0.5, 0.9, 0.9], 1000, 1000),  # at the threshold counts
    ],
)
def test_reach_and_settle(acc, reach, settled) -> None:
    points = _points(acc)
    hit = first_reach(points, 0.9)
    assert (None if hit is None else hit.steps) == reach
    s = settle(points, 0.9)
    assert (None if s is None else s.steps) == settled
    summary = summarise(points, 0.9)
    assert summary["steps_to_reach"] == reach and summary["steps_to_settle"] == settled
    assert summary["initial_accuracy"] == acc[0] and summary["final_accuracy"] == acc[-1]


def test_normalised_auc_is_the_mean_height_of_the_curve() -> None:
    assert summarise(_points([1.0, 1.0, 1.0]), 0.9)["normalised_auc"] == pytest.approx(1.0)
    assert summarise(_points([0.0, 1.0]), 0.9)["normalised_auc"] == pytest.approx(0.5)
    assert summarise(_points([0.3]), 0.9)["normalised_auc"] == 0.0  # one point: no area


def test_csv_round_trip_is_exact() -> None:
    points = _points([0.123456789, 0.5, 1.0])
    assert from_csv(to_csv(points)) == points
