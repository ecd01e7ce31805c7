"""Full-budget learning checks, kept out of CI (``make test-slow`` / ``pytest -m slow``)."""

import pytest

from intersection_adapt.config import load_scenario
from intersection_adapt.run.evaluate import evaluate, greedy
from intersection_adapt.run.train import run_dqn
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import make_env


@pytest.mark.slow
def test_dqn_base_learns_the_gap80_rule_with_the_default_regime() -> None:
    scenario = load_scenario("gap80")
    model, points, _ = run_dqn(scenario, seed=1, steps=30_000, progress=False)
    result = evaluate(
        greedy(model), make_env(scenario), eval_seeds(scenario.evaluation.seed_offset, 0, 200)
    )
    assert result.accuracy >= 0.9
    assert points[-1].accuracy >= 0.9
