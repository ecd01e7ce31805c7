"""The statistics that judge an intervention ladder: the effect over a base's own ladder (per base,
and the pooled slope it replaced) with its two-level BCa interval, the within-base permutation
test, and the verdicts of a ladder, of a ladder over cells and of the value and advantage parts
together (docs/dose.md, docs/statistics.md rule 4)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

from intersection_adapt.analysis.stats import bca_ci
from intersection_adapt.vocab import Ladder, Verdict

#: The untouched base's level on each ladder (no shift, no perturbation, no shrinking).
BASE_LEVEL = {Ladder.VALUE: 0.0, Ladder.ADVANTAGE: 0.0, Ladder.SHRINK: 1.0}
MARGIN = 0.05


#: The direction each ladder's prediction takes: +1 cost rises with the dose, -1 it falls.
DIRECTION = {Ladder.VALUE: 1, Ladder.ADVANTAGE: 1, Ladder.SHRINK: -1}


def _cells(base: np.ndarray, dose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (base, dose) cells: each run's cell index, each cell's base and dose."""
    keys = list(dict.fromkeys(zip(base.tolist(), dose.tolist(), strict=True)))
    index = {k: i for i, k in enumerate(keys)}
    run_cell = np.array([index[k] for k in zip(base.tolist(), dose.tolist(), strict=True)])
    return run_cell, np.array([k[0] for k in keys]), np.array([k[1] for k in keys], dtype=float)


def fixed_effect_slope(cell_cost: np.ndarray, cell_base: np.ndarray, cell_dose: np.ndarray):
    """Slope of cost on dose with one intercept per base.

    Args:
        cell_cost: mean cost per cell, shape ``(..., n_cells)`` (leading axes: resamples).
        cell_base: each cell's base, shape ``(n_cells,)``.
        cell_dose: each cell's dose, shape ``(n_cells,)``.

    Returns:
        the slope, shape ``(...)``; NaN when the doses do not vary within any base.
    """
    d = cell_dose.astype(float).copy()
    c = np.asarray(cell_cost, dtype=float)
    centred_c = np.empty_like(c)
    for b in np.unique(cell_base):
        m = cell_base == b
        d[m] -= d[m].mean()
        centred_c[..., m] = c[..., m] - c[..., m].mean(axis=-1, keepdims=True)
    denom = (d**2).sum()
    if denom == 0:
        return np.full(c.shape[:-1], np.nan)
    return (centred_c * d).sum(axis=-1) / denom


def _cell_means(cost: np.ndarray, run_cell: np.ndarray, n_cells: int) -> np.ndarray:
    return np.array([cost[run_cell == k].mean() for k in range(n_cells)])


def effect_ci(
    dose, cost, base, budget: float, seed: int = 0, resamples: int = 2000
) -> tuple[float, float, float]:
    """(effect, low, high): the ladder's effect as a share of the budget, with its BCa CI.

    Args:
        dose, cost, base: one entry per run: its variant's dose, its cost, its base.
        budget: the cost that is the whole budget (the grid's episodes; 1 for ``1 - AUC``).
    """
    dose, cost, base = np.asarray(dose, float), np.asarray(cost, float), np.asarray(base)
    run_cell, cell_base, cell_dose = _cells(base, dose)
    span = (cell_dose.max() - cell_dose.min()) / budget
    value = float(
        fixed_effect_slope(_cell_means(cost, run_cell, len(cell_base)), cell_base, cell_dose) * span
    )
    samples = tuple(cost[run_cell == k] for k in range(len(cell_base)))

    def statistic(*xs, axis=-1):
        means = np.stack([np.mean(x, axis=axis) for x in xs], axis=-1)
        return fixed_effect_slope(means, cell_base, cell_dose) * span

    return _bca(value, samples, statistic, seed, resamples)


def per_base_effect(cell_cost: np.ndarray, cell_base: np.ndarray, cell_dose: np.ndarray):
    """Rule 4 (docs/statistics.md): the mean over bases of each base's own effect, the
    least-squares slope of its cells' costs on their doses times its own dose range
    (``cell_cost`` ``(..., n_cells)``; bases whose doses do not vary are left out; NaN if
    none vary)."""
    c = np.asarray(cell_cost, dtype=float)
    effects = []
    for b in dict.fromkeys(cell_base.tolist()):
        m = cell_base == b
        d = cell_dose[m].astype(float)
        centred = d - d.mean()
        if not (centred**2).sum():
            continue
        own = c[..., m] - c[..., m].mean(axis=-1, keepdims=True)
        slope = (own * centred).sum(axis=-1) / (centred**2).sum()
        effects.append(slope * (d.max() - d.min()))
    return np.mean(effects, axis=0) if effects else np.full(c.shape[:-1], np.nan)


def per_base_effect_ci(
    dose, cost, base, budget: float, seed: int = 0, resamples: int = 2000
) -> tuple[float, float, float]:
    """(effect, low, high) of rule 4 as a share of the budget: ``per_base_effect`` with its
    two-level bootstrap 95% percentile CI (bases drawn with replacement, then the runs of
    each drawn (base, dose) cell with replacement)."""
    dose, cost, base = np.asarray(dose, float), np.asarray(cost, float), np.asarray(base)
    run_cell, cell_base, cell_dose = _cells(base, dose)
    means = _cell_means(cost, run_cell, len(cell_base))
    value = float(per_base_effect(means, cell_base, cell_dose) / budget)
    bases = list(dict.fromkeys(cell_base.tolist()))
    cells_of = {b: np.flatnonzero(cell_base == b) for b in bases}
    runs_of = [cost[run_cell == k] for k in range(len(cell_base))]
    rng = np.random.default_rng(seed)
    draws = np.empty(resamples)
    for i in range(resamples):
        picked = rng.integers(0, len(bases), len(bases))
        costs, owners, doses = [], [], []
        for j, g in enumerate(picked):
            for k in cells_of[bases[g]]:
                runs = runs_of[k]
                costs.append(runs[rng.integers(0, len(runs), len(runs))].mean())
                owners.append(j)  # a base drawn twice counts as two bases
                doses.append(cell_dose[k])
        draws[i] = per_base_effect(np.array(costs), np.array(owners), np.array(doses)) / budget
    low, high = np.nanquantile(draws, [0.025, 0.975])
    return value, float(low), float(high)


def _bca(value: float, samples, statistic, seed: int, resamples: int) -> tuple[float, float, float]:
    """(value, low, high): ``statistic``'s 95% BCa CI over runs resampled within each of
    ``samples`` (one sample per cell); ``value`` itself when no cell has run-to-run spread
    (every resample would give it)."""
    if all(np.ptp(s) == 0 for s in samples):
        return value, value, value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        low, high = bca_ci(samples, statistic, seed, resamples, vectorized=True)
    return value, low, high


def within_base_permutation(
    dose, cost, base, direction: int, seed: int = 0, resamples: int = 9999
) -> float:
    """One-sided p of the fixed-effect slope, costs shuffled among each base's runs.

    ``direction`` +1 tests a rising cost, -1 a falling one; p = (1 + #{as extreme}) /
    (1 + resamples), scipy's Monte-Carlo formula.
    """
    dose, cost, base = np.asarray(dose, float), np.asarray(cost, float), np.asarray(base)
    run_cell, cell_base, cell_dose = _cells(base, dose)
    n_cells, rng = len(cell_base), np.random.default_rng(seed)
    observed = direction * fixed_effect_slope(
        _cell_means(cost, run_cell, n_cells), cell_base, cell_dose
    )
    shuffled = np.broadcast_to(cost, (resamples, cost.size)).copy()
    for b in np.unique(base):
        idx = np.flatnonzero(base == b)
        perm = np.argsort(rng.random((resamples, idx.size)), axis=1)
        shuffled[:, idx] = cost[idx][perm]
    counts = np.bincount(run_cell, minlength=n_cells)
    sums = np.stack([shuffled[:, run_cell == k].sum(axis=1) for k in range(n_cells)], axis=-1)
    slopes = direction * fixed_effect_slope(sums / counts, cell_base, cell_dose)
    return float((1 + np.sum(slopes >= observed - 1e-12)) / (1 + resamples))


def ladder_verdict(
    effect: tuple[float, float, float], p: float, direction: int, base_censored: float = 0.0
) -> Verdict:
    """docs/dose.md: holds when the CI lies beyond 0 in the predicted direction with p < 0.05;
    does not hold when the CI excludes an effect of ``MARGIN`` in that direction, unless a rise
    was predicted and more than half of the untouched base's runs never settled (a cost at the
    budget cannot rise): then inconclusive."""
    _, low, high = (direction * x for x in effect)
    low, high = min(low, high), max(low, high)
    if not (np.isfinite(low) and np.isfinite(high)):
        return Verdict.INCONCLUSIVE
    if low > 0 and p < 0.05:
        return Verdict.HOLDS
    if high < MARGIN and not (direction > 0 and base_censored > 0.5):
        return Verdict.FAILS
    return Verdict.INCONCLUSIVE


@dataclass(frozen=True)
class LadderResult:
    """One ladder in one cell: per-level means, the effect and its verdict."""

    ladder: str
    cell: str
    levels: list[float]
    mean_dose: list[float]
    mean_cost: list[float]  # share of the budget
    base_censored: float  # share of the untouched base's runs that never settled
    effect: tuple[float, float, float]  # rule 4: the mean base's own effect, two-level CI
    permutation_p: float
    verdict: Verdict
    n_bases: int
    runs_per_level: int
    old_effect: tuple[float, float, float] = (np.nan, np.nan, np.nan)  # the pooled-range one
    old_verdict: Verdict | None = None


def analyse_ladder(
    ladder: str, cell: str, level, dose, cost, base, censored, budget: float, seed=0, resamples=2000
) -> LadderResult:
    """Every statistic of one ladder in one cell (one entry per run in each array; ``censored``
    says the run never settled, its cost being the budget)."""
    level, dose, cost = np.asarray(level, float), np.asarray(dose, float), np.asarray(cost, float)
    at_base = level == BASE_LEVEL[Ladder(ladder)]
    base_censored = float(np.asarray(censored, bool)[at_base].mean())
    direction = DIRECTION[Ladder(ladder)]
    old = effect_ci(dose, cost, base, budget, seed, resamples)
    effect = per_base_effect_ci(dose, cost, base, budget, seed, resamples)
    p = within_base_permutation(dose, cost, base, direction, seed, max(resamples, 999) * 5)
    levels = sorted(set(level.tolist()))
    return LadderResult(
        ladder,
        cell,
        levels,
        [float(dose[level == v].mean()) for v in levels],
        [float(cost[level == v].mean() / budget) for v in levels],
        base_censored,
        effect,
        p,
        ladder_verdict(effect, p, direction, base_censored),
        len(set(np.asarray(base).tolist())),
        int(at_base.sum()) // len(set(np.asarray(base).tolist())),
        old,
        ladder_verdict(old, p, direction, base_censored),
    )


def contrast_ci(cost_a, cost_b, base_a, base_b, budget: float, seed=0, resamples=2000):
    """(mean of per-base differences a - b, low, high) as a share of the budget, BCa over runs
    within each (base, arm) cell."""
    cost_a, cost_b = np.asarray(cost_a, float), np.asarray(cost_b, float)
    base_a, base_b = np.asarray(base_a), np.asarray(base_b)
    bases = sorted(set(base_a.tolist()))
    samples = [cost_a[base_a == b] for b in bases] + [cost_b[base_b == b] for b in bases]
    k = len(bases)

    def statistic(*xs, axis=-1):
        means = np.stack([np.mean(x, axis=axis) for x in xs], axis=-1)
        return (means[..., :k] - means[..., k:]).mean(axis=-1) / budget

    return _bca(float(statistic(*samples)), samples, statistic, seed, resamples)


def ladder_over_cells(verdicts: list[Verdict]) -> Verdict:
    """A ladder over an experiment's cells: the verdict every cell agrees on, else inconclusive."""
    if verdicts and all(v == verdicts[0] for v in verdicts):
        return Verdict(verdicts[0])
    return Verdict.INCONCLUSIVE


def symmetric_verdict(down: Verdict, up: Verdict) -> Verdict:
    """A value ladder read for each sign (docs/statistics.md, rule 5): holds when both signs
    hold, does not hold when either does not, else inconclusive."""
    if down == up == Verdict.HOLDS:
        return Verdict.HOLDS
    if Verdict.FAILS in (down, up):
        return Verdict.FAILS
    return Verdict.INCONCLUSIVE


def causal_verdict(value: Verdict, advantage: Verdict) -> Verdict:
    """docs/dose.md: the value shift's and the advantage perturbation's verdicts, combined."""
    table = {
        (Verdict.HOLDS, Verdict.HOLDS): Verdict.HOLDS,
        (Verdict.FAILS, Verdict.HOLDS): Verdict.ACTION_GAP,
        (Verdict.HOLDS, Verdict.FAILS): Verdict.VALUE_PART,
        (Verdict.FAILS, Verdict.FAILS): Verdict.FAILS,
    }
    return table.get((value, advantage), Verdict.INCONCLUSIVE)
