"""The grid's budget pilot off its floor (docs/statistics.md, rule 6; ``python -m grid --pilot``).

Only the untouched exact-Q bases of the interventions (``interventions.fit_exact_q``, the
same base seeds) are retrained on the swapped task under ``random+expert``, with the same
retraining seeds as the interventions' base variant. Each run trains for the largest budget
and is read at every budget of ``BUDGETS`` by the grid's settle rule on its curve cut there:
the learner has no schedule that depends on the budget (constant learning rate, no
exploration decay), so the first B episodes of a longer run are a B-episode run in
distribution. The grid's budget is the smallest budget, at the first learning rate of
``RATES`` that reaches one, at which at least ``SHARE`` of the runs settle; the next rate is
tried only if the first reaches none.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from grid.dose import retrain_curves
from grid.interventions import PHASE_BASE, PHASE_RETRAIN, fit_exact_q
from grid.learning import LearnerConfig, network_seed
from grid.metrics import settling
from grid.regimes import BY_NAME

#: the budgets read, in episodes (each a cut of the longest run)
BUDGETS: tuple[int, ...] = (20_000, 40_000, 80_000, 160_000)
#: the learning rates tried in turn: the paper's, then ten times it
RATES: tuple[float, ...] = (1e-4, 1e-3)
#: the share of runs that must settle at the chosen budget
SHARE = 0.8
REGIME = "random+expert"


@dataclass(frozen=True)
class PilotConfig:
    """The pilot's design: exact-Q bases, retraining seeds per base, budgets and rates."""

    base_seeds: int = 5
    retrain_seeds: int = 20
    budgets: tuple[int, ...] = BUDGETS
    rates: tuple[float, ...] = RATES
    share: float = SHARE
    fit_steps: int = 5000
    fit_lr: float = 3e-3
    learner: LearnerConfig = field(default_factory=LearnerConfig)

    def __post_init__(self) -> None:
        if list(self.budgets) != sorted(set(self.budgets)) or self.budgets[0] < 1:
            raise ValueError("budgets must be positive and increasing")
        if any(b % self.learner.eval_every for b in self.budgets):
            raise ValueError("every budget must be a multiple of the evaluation interval")
        if not 0.0 < self.share <= 1.0 or min(self.base_seeds, self.retrain_seeds) < 1:
            raise ValueError("share must be in (0, 1], base and retraining seeds at least 1")


def read_at(curve: np.ndarray, budget: int, eval_every: int) -> dict[str, object]:
    """One run's curve cut at ``budget`` episodes, read by the grid's settle rule: whether it
    settled, its episodes to settle (None if not) and its cost 1 - AUC over the cut."""
    cut = np.asarray(curve[: budget // eval_every + 1], dtype=float)
    settled = settling(cut, eval_every, max(1, round(0.1 * len(cut))))
    return {
        "budget": budget,
        "settled": settled.episodes is not None,
        "epi": settled.episodes,
        "cost": 1.0 - float(cut.mean()),
    }


def settled_share(rows: list[dict[str, object]], lr: float, budget: int) -> float | None:
    """The share of the runs at learning rate ``lr`` that settled by ``budget`` (None: none ran)."""
    cell = [r["settled"] for r in rows if r["lr"] == lr and r["budget"] == budget]
    return float(np.mean(cell)) if cell else None


def choose(rows: list[dict[str, object]], cfg: PilotConfig) -> dict[str, object]:
    """The rule: the first rate, then the smallest budget, whose settled share is at least
    ``cfg.share``; else the largest budget at the first rate, flagged ``censored``."""
    for lr in cfg.rates:
        for budget in cfg.budgets:
            share = settled_share(rows, lr, budget)
            if share is not None and share >= cfg.share:
                return {"lr": lr, "budget": budget, "censored": False}
    return {"lr": cfg.rates[0], "budget": cfg.budgets[-1], "censored": True}


def run_pilot(cfg: PilotConfig, parts: Path | None = None) -> dict[str, object]:
    """Every base x seed retrained at each rate (until one reaches the share), read at every
    budget; the rows, the shares per (rate, budget), the chosen budget and the wall times."""
    t0 = time.perf_counter()
    bases = [
        fit_exact_q(network_seed(s, PHASE_BASE), cfg.fit_steps, cfg.fit_lr)
        for s in range(cfg.base_seeds)
    ]
    regime = BY_NAME[REGIME]
    jobs = [(b, t) for b in range(cfg.base_seeds) for t in range(cfg.retrain_seeds)]
    seeds = [network_seed(b, PHASE_RETRAIN, regime.number, t) for b, t in jobs]
    start = np.stack([bases[b] for b, _ in jobs])
    rows: list[dict[str, object]] = []
    for lr in cfg.rates:
        lc = replace(cfg.learner, episodes=cfg.budgets[-1], lr=lr)
        curves = retrain_curves(start, [regime] * len(jobs), seeds, lc, parts)
        for (b, t), curve in zip(jobs, curves, strict=True):
            for budget in cfg.budgets:
                rows.append(
                    {"lr": lr, "base": b, "retrain_seed": t} | read_at(curve, budget, lc.eval_every)
                )
        if not choose(rows, cfg)["censored"]:
            break
    shares = {
        f"{lr:g}/{budget}": settled_share(rows, lr, budget)
        for lr in sorted({r["lr"] for r in rows})
        for budget in cfg.budgets
    }
    wall = time.perf_counter() - t0
    return {
        "runs": rows,
        "shares": shares,
        "chosen": choose(rows, cfg),
        "wall_seconds": {"total": wall},
    }
