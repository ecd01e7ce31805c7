"""What a learning curve says: first reach, settle, the summary, the CSV round trip, and the
test-while-train callback's schedule."""

from __future__ import annotations

import numpy as np
import pytest

from intersection_adapt.harness.curves import (
    CurveCallback,
    CurvePoint,
    first_reach,
    from_csv,
    settle,
    summarise,
    to_csv,
)
from intersection_adapt.harness.evaluate import evaluate, greedy
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import GO, make_env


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


class _AlwaysGo:
    """The least a callback needs of a model: a step count and a greedy action."""

    num_timesteps = 0
    episodes_started = np.array([3])

    def predict(self, obs, deterministic=True):
        return np.int64(GO), None


def test_callback_evaluates_at_start_then_every_k_steps() -> None:
    env, seeds = make_env("smoke"), eval_seeds(1_000_000, 4, 3)
    cb = CurveCallback(lambda m: evaluate(greedy(m), env, seeds), every_steps=250)
    model = _AlwaysGo()
    cb.init_callback(model)
    cb.on_training_start({}, {})
    for t in range(1, 1001):
        model.num_timesteps = t
        cb.on_step()
    assert [p.steps for p in cb.points] == [0, 250, 500, 750, 1000]
    assert all(p.episodes == 3 for p in cb.points)
    # the same fixed episodes each time: an unchanged policy scores the same
    assert len({(p.accuracy, p.unsafe, p.collision) for p in cb.points}) == 1
