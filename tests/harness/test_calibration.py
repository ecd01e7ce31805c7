"""The task family's calibration: the bounds hold, and the machinery behind them is exact."""

import numpy as np
import pytest

from intersection_adapt.config import ScenarioError, load_scenario
from intersection_adapt.harness.calibration import (
    accuracy,
    calibrate,
    expert_policy,
    max_steps,
    play,
    random_policy,
    threshold_policy,
    to_markdown,
)
from intersection_adapt.seeds import eval_seeds

FAMILY = load_scenario("family")
SEEDS = eval_seeds(FAMILY.evaluation.seed_offset, 7, 60)


@pytest.mark.parametrize(
    "policy",
    [
        random_policy(5, len(SEEDS), max_steps(FAMILY)),
        threshold_policy(np.arange(len(SEEDS)) % 10, np.linspace(-0.9, 0.9, len(SEEDS))),
        expert_policy(120.0),
    ],
    ids=["random", "thresholds", "expert"],
)
def test_cutting_the_simulator_down_changes_no_episode(policy) -> None:
    whole = play(FAMILY, policy, SEEDS, compact_below=0.0)
    cut = play(FAMILY, policy, SEEDS, compact_below=0.9)
    np.testing.assert_array_equal(whole[0], cut[0])
    np.testing.assert_array_equal(whole[1], cut[1])


def test_a_policy_is_judged_by_the_gap_it_crossed_through() -> None:
    crossed, gap = play(FAMILY, expert_policy(160.0), SEEDS)
    assert crossed.mean() > 0.95 and (gap[crossed] >= 160).all()
    assert accuracy(crossed, gap, 160.0) == 1.0
    assert accuracy(crossed, gap, 170.0) < 1.0  # some crossed through gaps of 160..170 px


def test_the_family_meets_its_bounds_on_a_few_hundred_episodes() -> None:
    table = calibrate(FAMILY, [80.0, 120.0, 160.0], episodes=300, search_episodes=20)
    failed = [c for c in table["checks"] if not c["met"]]
    assert not failed, failed
    rows = table["rows"]
    # the rules really differ: the source expert degrades as the rule widens
    assert rows["expert80"]["80"] > rows["expert80"]["120"] > rows["expert80"]["160"]
    single = table["single_input"]
    assert single["paper"]["160"]["accuracy"] <= 0.60
    # the oracle's own flag solves its rule: the leak the paper and none modes remove
    assert single["oracle"]["120"]["accuracy"] >= 0.95
    assert single["oracle"]["120"]["input_name"] == "flag 120 px"
    assert "| check |" in to_markdown(table)


def test_a_rule_no_gap_reaches_is_refused() -> None:
    with pytest.raises(ScenarioError, match="largest reachable gap is 250 px"):
        calibrate(FAMILY, [80.0, 300.0], episodes=10, search_episodes=10)
