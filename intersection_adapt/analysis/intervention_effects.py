"""Interventions on the Q error: dose-response slopes, their CIs and the pre-stated verdicts.

The rules are docs/dose.md's "Interventions on the Q error" (written before the runs). A
*ladder* is one intervention at several levels on each base, its first level the untouched
base. For the runs of one ladder in one cell (retraining regime or direction):

- ``fixed_effect_slope``: the least-squares slope of cost on dose with one intercept per base,
  computed from the (base, level) cells' mean costs (every cell has the same seeds);
- the *effect* is that slope times the ladder's dose range, as a share of the budget;
- ``effect_ci``: its 95% BCa CI, resampling runs within each (base, level) cell
  (``scipy.stats.bootstrap``, one sample per cell);
- ``within_base_permutation``: the levels shuffled among each base's runs, one-sided;
- ``ladder_verdict``: holds / does not hold / inconclusive with the margin ``MARGIN``.

``summarise`` also draws each cell's dose-response (``figure``: one panel per ladder, each
base's mean cost per level against its measured dose, and the level means).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from intersection_adapt.records.plotting import pyplot, save_figure
from intersection_adapt.records.summaries import read_record
from intersection_adapt.vocab import Ladder, Verdict

#: The smallest cost change over a whole ladder that counts, as a share of the budget.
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
        res = stats.bootstrap(
            tuple(samples),
            statistic,
            paired=False,
            vectorized=True,
            n_resamples=resamples,
            method="BCa",
            rng=np.random.default_rng(seed),
        )
    return value, float(res.confidence_interval.low), float(res.confidence_interval.high)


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


def causal_verdict(value: Verdict, advantage: Verdict) -> Verdict:
    """docs/dose.md: the value shift's and the advantage perturbation's verdicts, combined."""
    table = {
        (Verdict.HOLDS, Verdict.HOLDS): Verdict.HOLDS,
        (Verdict.FAILS, Verdict.HOLDS): Verdict.ACTION_GAP,
        (Verdict.HOLDS, Verdict.FAILS): Verdict.VALUE_PART,
        (Verdict.FAILS, Verdict.FAILS): Verdict.FAILS,
    }
    return table.get((value, advantage), Verdict.INCONCLUSIVE)


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


#: The untouched base's level on each ladder (no shift, no perturbation, no shrinking).
BASE_LEVEL = {Ladder.VALUE: 0.0, Ladder.ADVANTAGE: 0.0, Ladder.SHRINK: 1.0}


@dataclass(frozen=True)
class Run:
    """One retraining of one variant, as the judges read it.

    Attributes:
        cell: its cell (a retraining regime, or a direction ``SOURCE-TARGET``).
        base: the base its variant came from.
        ladder, level: its variant (``Ladder``; the untouched base at level 0).
        value_rms, advantage_rms: the variant's RMS value and advantage errors on the truth.
        cost: its adaptation cost (budget units).
        censored: it never settled.
    """

    cell: str
    base: str
    ladder: str
    level: float
    value_rms: float
    advantage_rms: float
    cost: float
    censored: bool

    def level_on(self, ladder: Ladder) -> float:
        """Its level on ``ladder``'s scale: the untouched base sits at ``BASE_LEVEL``."""
        return BASE_LEVEL[ladder] if self.ladder == Ladder.BASE else self.level

    def dose(self, ladder: Ladder) -> float:
        """The error part ``ladder`` moves: RMS value, RMS advantage, or ``1 - lam``."""
        if ladder is Ladder.VALUE:
            return self.value_rms
        if ladder is Ladder.ADVANTAGE:
            return self.advantage_rms
        return 1.0 - self.level if self.ladder == Ladder.SHRINK else 0.0


@dataclass(frozen=True)
class InterventionResults:
    """An experiment's ladders per cell, its head-reset contrasts and its causal verdict."""

    ladders: list[LadderResult]
    head_reset: dict[str, tuple[float, float, float]]
    verdict: Verdict


def judge(runs: list[Run], budget: float, resamples: int = 2000) -> InterventionResults:
    """Every ladder of every cell (cells in the order of ``runs``), the head-reset contrasts
    and the experiment's causal verdict, by the rules of docs/dose.md."""
    ladders, heads = [], {}
    for cell in dict.fromkeys(r.cell for r in runs):
        mine = [r for r in runs if r.cell == cell]
        for ladder in (Ladder.VALUE, Ladder.ADVANTAGE, Ladder.SHRINK):
            rows = [r for r in mine if r.ladder in (Ladder.BASE, ladder)]
            ladders.append(
                analyse_ladder(
                    ladder,
                    cell,
                    [r.level_on(ladder) for r in rows],
                    [r.dose(ladder) for r in rows],
                    [r.cost for r in rows],
                    [r.base for r in rows],
                    [r.censored for r in rows],
                    budget,
                    resamples=resamples,
                )
            )
        head = [r for r in mine if r.ladder == Ladder.HEAD]
        base = [r for r in mine if r.ladder == Ladder.BASE]
        heads[cell] = contrast_ci(
            [r.cost for r in head],
            [r.cost for r in base],
            [r.base for r in head],
            [r.base for r in base],
            budget,
            resamples=resamples,
        )
    by = {
        lad: ladder_over_cells([r.verdict for r in ladders if r.ladder == lad])
        for lad in (Ladder.VALUE, Ladder.ADVANTAGE)
    }
    return InterventionResults(
        ladders, heads, causal_verdict(by[Ladder.VALUE], by[Ladder.ADVANTAGE])
    )


def grid_runs(folder) -> tuple[list[Run], float]:
    """``python -m grid --interventions``'s runs and its budget (episodes)."""
    folder = Path(folder)
    variants = {v["variant"]: v for v in _read_csv(folder / "variants.csv")}
    budget = float(json.loads((folder / "run.json").read_text())["settings"]["learner"]["episodes"])
    runs = []
    for r in _read_csv(folder / "runs.csv"):
        v = variants[r["variant"]]
        runs.append(
            Run(
                r["regime"],
                v["base"],
                v["ladder"],
                float(v["level"]),
                float(np.sqrt(float(v["original_value"]))),
                float(np.sqrt(float(v["original_advantage"]))),
                float(r["epi_censored"]),
                r["epi"] == "",
            )
        )
    return runs, budget


def grid_interventions(folder, resamples: int = 2000) -> InterventionResults:
    """``python -m grid --interventions``'s folder, judged by the rules of docs/dose.md."""
    runs, budget = grid_runs(folder)
    return judge(runs, budget, resamples)


def crossing_runs(folder) -> tuple[list[Run], float]:
    """``study --design interventions``'s runs, per direction ``SOURCE-TARGET``, and its budget
    (1): each run's cost is ``1 - AUC``, it is censored when it never settled, and its
    variant's doses are its RMS value and advantage errors under the source rule
    (``variants/.../summary.json``, ``studies/ground_truth.q_errors``).

    Raises:
        ValueError: no finished run in ``folder``.
    """
    folder = Path(folder)
    runs, records = [], {}  # records: each variant's, read once for all its runs
    for path in sorted(folder.glob("*/*-*/base*/*/seed*/summary.json"), key=_run_order):
        mode, cell, base, variant, _ = path.relative_to(folder).parts[:5]
        record = folder / "variants" / mode / cell / base / variant / "summary.json"
        if record not in records:
            records[record] = read_record(record)
        v = records[record]
        source = cell.split("-")[0]
        t = read_record(path)["transfer"]
        runs.append(
            Run(
                cell,
                base,
                v["settings"]["ladder"],
                float(v["settings"]["level"]),
                float(np.sqrt(v["q_errors"][f"value_r{source}"])),
                float(np.sqrt(v["q_errors"][f"advantage_r{source}"])),
                1.0 - float(t["auc"]),
                t["steps_to_settle"] is None,
            )
        )
    if not runs:
        raise ValueError(f"{folder}: no finished run of an intervention study")
    return runs, 1.0


def crossing_interventions(folder, resamples: int = 2000) -> InterventionResults:
    """``study --design interventions``'s folder (read by ``crossing_runs``), judged by the
    rules of docs/dose.md.

    Raises:
        ValueError: no finished run in ``folder``.
    """
    runs, budget = crossing_runs(folder)
    return judge(runs, budget, resamples)


def _run_order(path: Path) -> tuple:
    """Directions in the order the plan runs them (80-160 before 160-80), then bases, variants
    and seeds by number."""
    mode, cell, base, variant, seed = path.parts[-6:-1]
    source, target = (float(g) for g in cell.split("-"))
    return (mode, source > target, source, int(base[4:]), variant, int(seed[4:]))


def _num(x: float) -> str:
    return f"{x:.3g}"


def to_markdown(results: InterventionResults, source: str) -> str:
    """The ladders' table, the head-reset contrasts and the experiment's verdict."""
    lines = [
        f'Interventions on the Q error of `{source}` (rules: docs/dose.md, "Interventions").',
        "",
        "| cell | ladder | levels | mean dose per level | mean cost per level (share of the "
        "budget) | effect per base over its own ladder [95% two-level] | old: effect over the "
        "pooled dose range [95% BCa] | permutation p | verdict |",
        "|---|---|---|---|---|---|---|---:|---|",
    ]
    for r in results.ladders:
        effect = f"{r.effect[0]:+.3f} [{r.effect[1]:+.3f}, {r.effect[2]:+.3f}]"
        old = f"{r.old_effect[0]:+.3f} [{r.old_effect[1]:+.3f}, {r.old_effect[2]:+.3f}]"
        was = "" if r.old_verdict is None else f" (old: {r.old_verdict})"
        lines.append(
            f"| {r.cell} | {r.ladder} | {' / '.join(_num(v) for v in r.levels)} | "
            f"{' / '.join(_num(v) for v in r.mean_dose)} | "
            f"{' / '.join(f'{v:.3f}' for v in r.mean_cost)} | {effect} | {old} | "
            f"{r.permutation_p:.4f} | **{r.verdict}**{was} |"
        )
    lines += ["", "| cell | head reset minus base (share of the budget) [95% BCa] |", "|---|---|"]
    lines += [
        f"| {cell} | {v:+.3f} [{lo:+.3f}, {hi:+.3f}] |"
        for cell, (v, lo, hi) in results.head_reset.items()
    ]
    n = results.ladders[0] if results.ladders else None
    if n is not None:
        lines += [
            "",
            f"{n.n_bases} bases, {n.runs_per_level} retraining seeds per base and level per cell; "
            "the untouched bases' runs that never settled: "
            + ", ".join(
                f"{r.cell} {r.base_censored:.2f}" for r in results.ladders if r.ladder == n.ladder
            )
            + ".",
        ]
    lines += ["", f"**What the interventions say of the central claim: {results.verdict}.**", ""]
    return "\n".join(lines)


def dose_response(
    runs: list[Run], cell: str, ladder: Ladder, budget: float
) -> dict[str, tuple[list[float], list[float]]]:
    """Per base of ``cell``: its variants on ``ladder`` (the untouched base first), as the mean
    dose and the mean cost (share of the budget) of each level's runs, in ladder order."""
    groups: dict[str, dict[float, list[Run]]] = {}  # base -> level -> its runs
    for r in runs:
        if r.cell == cell and r.ladder in (Ladder.BASE, ladder):
            groups.setdefault(r.base, {}).setdefault(r.level_on(ladder), []).append(r)
    out = {}
    for b, by_level in groups.items():
        levels = sorted(by_level, key=lambda v: DIRECTION[ladder] * v)
        doses = [float(np.mean([r.dose(ladder) for r in by_level[v]])) for v in levels]
        costs = [float(np.mean([r.cost for r in by_level[v]])) / budget for v in levels]
        out[b] = (doses, costs)
    return out


#: Each ladder's dose, as the figures' x axes name it.
DOSE_LABEL = {
    Ladder.VALUE: "RMS value error (source task)",
    Ladder.ADVANTAGE: "RMS advantage error (source task)",
    Ladder.SHRINK: "shrink: 1 - lambda",
}


def figure(results: InterventionResults, runs: list[Run], cell: str, budget: float, path) -> None:
    """``cell``'s dose-response, one panel per ladder: each base's mean cost per level against
    its measured dose (thin lines), the level means (black) and the ladder's verdict."""
    plt = pyplot()
    mine = [r for r in results.ladders if r.cell == cell]
    fig, axes = plt.subplots(1, len(mine), figsize=(4.0 * len(mine), 3.6), squeeze=False)
    for ax, res in zip(axes[0], mine, strict=True):
        lad = Ladder(res.ladder)
        for doses, costs in dose_response(runs, cell, lad, budget).values():
            ax.plot(doses, costs, "-o", lw=0.8, ms=2.5, alpha=0.5)
        ax.plot(res.mean_dose, res.mean_cost, "-s", color="black", lw=1.8, ms=4, label="mean")
        ax.set_xlabel(DOSE_LABEL[lad], fontsize=8)
        ax.set_title(f"{cell}, {lad}: {res.verdict}", fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("adaptation cost (share of the budget)", fontsize=8)
    axes[0][0].legend(fontsize=7)
    save_figure(fig, path)


def summarise(folder, resamples: int, crossing: bool = False) -> tuple[dict, str]:
    """An intervention folder's record block (``results``) and its ``interventions.md``: the
    grid's (``python -m grid --interventions``), or the crossing's if ``crossing``; draws
    ``interventions_CELL.png`` per cell into ``folder``."""
    runs, budget = (crossing_runs if crossing else grid_runs)(folder)
    res = judge(runs, budget, resamples)
    for cell in dict.fromkeys(r.cell for r in runs):
        figure(res, runs, cell, budget, Path(folder) / f"interventions_{cell}.png")
    return {"results": dataclasses.asdict(res)}, to_markdown(res, str(folder))
