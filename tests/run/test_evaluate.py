"""Evaluation tallies: rejected gaps, the wait at the line and the delay behind the expert."""

from __future__ import annotations

import numpy as np
import pytest

from intersection_adapt.config import load_scenario
from intersection_adapt.run.evaluate import (
    Episodes,
    evaluate,
    evaluate_batched,
    expert_batch,
    expert_waits,
    tally,
)
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.batched import BatchedCrossing
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import GapExpert


def test_the_traffic_does_not_react_to_a_waiting_ego() -> None:
    """Two egos on the same seeds, one that never goes and the 80-px expert: every ado car is at
    the same place at every step, before and after the expert's ego went (cars follow only each
    other). So the delay of one policy behind another compares waits on the same gaps."""
    scenario = load_scenario("family-v1")
    seeds = list(range(12))
    waiting, going = BatchedCrossing(scenario, len(seeds)), BatchedCrossing(scenario, len(seeds))
    for i, s in enumerate(seeds):
        waiting.reset_scene(i, s)
        going.reset_scene(i, s)
    live = np.ones(len(seeds), bool)
    went = np.zeros(len(seeds), bool)
    for _ in range(150):
        went |= going.expert_actions(80.0) == 1
        waiting.step(np.zeros(len(seeds), np.int64), live)
        out = going.step(going.expert_actions(80.0), live)
        live &= ~out["terminated"]
        rows = np.flatnonzero(live)
        np.testing.assert_array_equal(waiting.alive[rows], going.alive[rows])
        np.testing.assert_array_equal(waiting.y[rows], going.y[rows])
        np.testing.assert_array_equal(waiting.v[rows], going.v[rows])
    assert went.sum() >= 10 and not out["crashed"].any()


def test_delay_is_the_wait_behind_the_rules_expert_on_crossed_episodes() -> None:
    episodes = Episodes(
        ["safe", "unsafe", "frozen", "safe"],
        np.zeros(4),
        np.ones(4, np.int64),
        np.array([0, 1, 3, 2]),
        np.array([2.0, 5.0, 9.0, 10.0]),
    )
    r = tally(episodes, np.array([1.0, 1.0, 0.2, 4.0]))
    assert r.median_delay_s == pytest.approx(4.0)  # 1, 4, 6: frozen left out
    assert r.rejected_gaps_mean == pytest.approx(1.5)
    assert r.median_wait_s == pytest.approx(7.0)
    assert tally(episodes).median_delay_s is None
    none_crossed = Episodes(["frozen"], np.zeros(1), np.ones(1), np.ones(1), np.ones(1))
    assert tally(none_crossed, np.zeros(1)).median_delay_s is None


def test_a_cautious_expert_is_delayed_and_rejects_gaps_and_the_rules_own_is_not() -> None:
    scenario = load_scenario("family-v1")
    seeds = eval_seeds(scenario.evaluation.seed_offset, 3, 60)
    reference = expert_waits(scenario, seeds)
    own = evaluate_batched(expert_batch(80.0), scenario, seeds, reference)
    cautious = evaluate_batched(expert_batch(160.0), scenario, seeds, reference)
    assert own.median_delay_s == 0.0 and own.rejected_gaps_mean == 0.0
    assert cautious.median_delay_s > 3.0 and cautious.rejected_gaps_mean > 1.0
    assert cautious.median_wait_s > own.median_wait_s


def test_the_highway_evaluation_tallies_the_same_waits_and_rejections() -> None:
    scenario = load_scenario("family-v1")
    seeds = eval_seeds(scenario.evaluation.seed_offset, 3, 8)
    reference = expert_waits(scenario, seeds)
    expert = GapExpert(120.0)
    slow = evaluate(lambda obs, e: expert.act(e), make_env(scenario), seeds, reference)
    fast = evaluate_batched(expert_batch(120.0), scenario, seeds, reference)
    assert slow == fast
    assert slow.rejected_gaps_mean > 0
