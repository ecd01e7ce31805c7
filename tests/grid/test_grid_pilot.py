"""The grid's budget pilot (docs/statistics.md, rule 6): a curve read at each budget, the rule
that picks the budget, and a tiny pilot end to end."""

from __future__ import annotations

import numpy as np
import pytest

from grid.learning import LearnerConfig
from grid.pilot import PilotConfig, choose, read_at, run_pilot


def test_a_curve_is_read_at_each_budget_as_a_run_of_that_length() -> None:
    curve = np.array([0.0, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])  # every 10 episodes
    early, late = read_at(curve, 20, 10), read_at(curve, 80, 10)
    assert early == {"budget": 20, "settled": False, "epi": None, "cost": pytest.approx(2 / 3)}
    assert late["settled"] and late["epi"] == 30
    assert late["cost"] == pytest.approx(1 - curve.mean())
    dip = np.array([0.0, 1.0, 1.0, 0.5, 1.0])  # settles only after its last dip
    assert read_at(dip, 20, 10)["epi"] == 10 and read_at(dip, 40, 10)["epi"] == 40


def _rows(shares: dict[tuple[float, int], float], n: int = 10) -> list[dict]:
    return [
        {"lr": lr, "budget": b, "settled": i < round(share * n)}
        for (lr, b), share in shares.items()
        for i in range(n)
    ]


def test_the_rule_takes_the_first_rate_then_the_smallest_budget_at_the_share() -> None:
    cfg = PilotConfig(budgets=(20, 40), rates=(1e-4, 1e-3), learner=LearnerConfig(eval_every=10))
    first = _rows({(1e-4, 20): 0.7, (1e-4, 40): 0.8, (1e-3, 20): 1.0, (1e-3, 40): 1.0})
    assert choose(first, cfg) == {"lr": 1e-4, "budget": 40, "censored": False}
    second = _rows({(1e-4, 20): 0.1, (1e-4, 40): 0.7, (1e-3, 20): 0.9, (1e-3, 40): 1.0})
    assert choose(second, cfg) == {"lr": 1e-3, "budget": 20, "censored": False}
    never = _rows({(1e-4, 20): 0.0, (1e-4, 40): 0.7, (1e-3, 20): 0.5, (1e-3, 40): 0.6})
    assert choose(never, cfg) == {"lr": 1e-4, "budget": 40, "censored": True}


def test_a_tiny_pilot_reads_every_run_at_every_budget() -> None:
    cfg = PilotConfig(
        base_seeds=1,
        retrain_seeds=2,
        budgets=(20, 40),
        rates=(1e-4, 1e-3),
        fit_steps=20,
        learner=LearnerConfig(eval_every=10),
    )
    out = run_pilot(cfg)
    tried = len({r["lr"] for r in out["runs"]})
    assert len(out["runs"]) == tried * 1 * 2 * 2
    assert set(out["shares"]) == {f"{lr:g}/{b}" for lr in cfg.rates[:tried] for b in (20, 40)}
    assert all(0.0 <= r["cost"] <= 1.0 for r in out["runs"])
    assert out["chosen"]["budget"] in (20, 40)
    with pytest.raises(ValueError, match="increasing"):
        PilotConfig(budgets=(40, 20))
