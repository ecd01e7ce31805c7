"""Dose or kind? Statistics that tell a within-kind association from a difference between kinds.

The paper's conclusion is that a base whose Q-values are closer to the truth adapts faster. Over
bases of several *kinds* (DQN bases of different budgets, BC bases, ...), a pooled correlation of
Q error and adaptation cost is confounded by kind: two kinds that differ in anything give it.
Here every statistic is taken *within* kinds:

- ``stratified_spearman``: the correlation of Q-error and cost ranks, each ranked and centred
  within its kind, pooled over kinds (Spearman's rho when there is one kind);
- ``stratified_kendall``: each kind's Kendall tau-b, averaged with weights ``n_k (n_k - 1) / 2``
  (the kind's pairs);
- ``within_kind_ci``: a bootstrap CI that resamples bases within each kind (``scipy.stats.
  bootstrap`` with one sample per kind, resampled independently, BCa);
- ``within_kind_permutation``: a permutation test that shuffles Q errors only within each kind
  (``scipy.stats.permutation_test``, ``permutation_type="pairings"``, one sample per kind, for
  kinds of equal size; the same Monte-Carlo test by hand for unequal kinds);
- ``kind_regression``: least squares of cost on Q error with one intercept per kind; the slope's
  bootstrap CI (within kinds).

The verdict rule, fixed before any number (docs/family.md): the claim *holds* in an experiment
when the stratified Spearman's 95% CI lies above 0 (more Q error, more cost); it *does not hold*
when the CI lies below 0; otherwise it is *inconclusive*. Across experiments it holds only if it
holds in every one of them; it does not hold if it fails in any.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from intersection_adapt.analysis.dose_inputs import (
    CROSSING_MEASURES,
    DECOMPOSED_MEASURES,
    _rules,
    crossing_folders,
    load_crossing_dose,
    load_grid_dose,
)
from intersection_adapt.analysis.stats import bca_ci
from intersection_adapt.records.plotting import pyplot, save_figure
from intersection_adapt.vocab import Verdict

HOLDS, FAILS, INCONCLUSIVE = Verdict.HOLDS, Verdict.FAILS, Verdict.INCONCLUSIVE


def _groups(kinds) -> list[np.ndarray]:
    kinds = np.asarray(kinds)
    return [np.flatnonzero(kinds == k) for k in dict.fromkeys(kinds.tolist())]


def _centred_ranks(v: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    out = np.empty(len(v))
    for g in groups:
        r = stats.rankdata(v[g])
        out[g] = r - r.mean()
    return out


def stratified_spearman(q, cost, kinds) -> float:
    """Pooled correlation of within-kind centred ranks; NaN if either side has no spread."""
    q, cost = np.asarray(q), np.asarray(cost)
    groups = _groups(kinds)
    rq, rc = _centred_ranks(q, groups), _centred_ranks(cost, groups)
    denom = np.sqrt((rq**2).sum() * (rc**2).sum())
    return float((rq * rc).sum() / denom) if denom > 0 else np.nan


def stratified_kendall(q, cost, kinds) -> float:
    """Kendall's tau-b per kind, averaged with the kinds' numbers of pairs as weights."""
    q, cost = np.asarray(q), np.asarray(cost)
    taus, weights = [], []
    for g in _groups(kinds):
        if len(g) < 2:
            continue
        tau = stats.kendalltau(q[g], cost[g]).statistic
        if np.isfinite(tau):
            taus.append(tau)
            weights.append(len(g) * (len(g) - 1))  # twice the pairs: only the ratios matter
    return float(np.average(taus, weights=weights)) if taus else np.nan


def kind_slope(q, cost, kinds) -> float:
    """The slope of cost on Q error in a least-squares fit with one intercept per kind."""
    kinds = np.asarray(kinds)
    names = np.array(list(dict.fromkeys(kinds.tolist())))
    design = np.column_stack([q, kinds[:, None] == names[None, :]])  # Q error, one-hot kind
    coef, *_ = np.linalg.lstsq(design, cost)
    return float(coef[0])


def within_kind_ci(statistic, q, cost, kinds, seed: int, resamples: int):
    """(value, low, high): ``statistic(q, cost, kinds)`` and its 95% BCa bootstrap CI, bases
    resampled within each kind (each kind one sample of ``scipy.stats.bootstrap``, which
    resamples the kinds' index arrays). ``q``, ``cost``: arrays ``(bases,)``."""
    kinds = np.asarray(kinds)
    groups = _groups(kinds)
    value = statistic(q, cost, kinds)

    def stat(*idx):
        i = np.concatenate(idx)
        return statistic(q[i], cost[i], kinds[i])

    return (float(value), *bca_ci(groups, stat, seed, resamples, vectorized=False))


def within_kind_permutation(q, cost, kinds, seed: int, resamples: int) -> float:
    """One-sided p-value of the stratified Spearman (H1: positive), Q errors shuffled only within
    kinds: ``scipy.stats.permutation_test`` for kinds of equal size; for unequal kinds the same
    Monte-Carlo test by hand (``stratified_permutation``), since scipy's "pairings" permutes
    equal-length samples only."""
    q, cost = np.asarray(q), np.asarray(cost)
    groups = _groups(kinds)
    if len({len(g) for g in groups}) != 1:
        return stratified_permutation(q, cost, kinds, seed, resamples)
    order = np.concatenate(groups)
    labels = np.asarray(kinds)[order]
    c = cost[order]

    def stat(*qs):
        return stratified_spearman(np.concatenate(qs), c, labels)

    res = stats.permutation_test(
        tuple(q[g] for g in groups),
        stat,
        permutation_type="pairings",
        vectorized=False,
        n_resamples=resamples,
        alternative="greater",
        rng=np.random.default_rng(seed),
    )
    return float(res.pvalue)


def stratified_permutation(q, cost, kinds, seed: int, resamples: int) -> float:
    """``within_kind_permutation`` by hand: Q errors shuffled within each kind ``resamples``
    times; p = (1 + #{statistic >= observed}) / (1 + resamples), scipy's Monte-Carlo formula.
    ``q``, ``cost``: arrays ``(bases,)``."""
    groups, rng = _groups(kinds), np.random.default_rng(seed)
    observed = stratified_spearman(q, cost, kinds)
    hits = 0
    for _ in range(resamples):
        shuffled = q.copy()
        for g in groups:
            shuffled[g] = q[rng.permutation(g)]
        hits += stratified_spearman(shuffled, cost, kinds) >= observed - 1e-12
    return (1 + hits) / (1 + resamples)


@dataclass(frozen=True)
class DoseResult:
    """The within-kind statistics of one experiment's bases."""

    n_per_kind: dict[str, int]
    pooled_spearman: float
    spearman: tuple[float, float, float]  # stratified, with its CI
    kendall: tuple[float, float, float]
    slope: tuple[float, float, float]  # cost per unit Q error, kind intercepts
    permutation_p: float
    per_kind_spearman: dict[str, float]
    verdict: Verdict


def analyse(q, cost, kinds, resamples: int, seed: int = 0) -> DoseResult:
    """Every statistic of the module for one experiment, and its verdict. A BCa interval that
    cannot be computed (a degenerate bootstrap distribution, e.g. a kind whose costs are all
    equal) is NaN, and a NaN interval is *inconclusive*."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", stats.ConstantInputWarning)
        return _analyse(q, cost, kinds, seed, resamples)


def _analyse(q, cost, kinds, seed: int, resamples: int) -> DoseResult:
    q, cost, kinds = np.asarray(q), np.asarray(cost), np.asarray(kinds)
    groups = _groups(kinds)
    names = list(dict.fromkeys(kinds.tolist()))
    spearman = within_kind_ci(stratified_spearman, q, cost, kinds, seed, resamples)
    kendall = within_kind_ci(stratified_kendall, q, cost, kinds, seed, resamples)
    slope = within_kind_ci(kind_slope, q, cost, kinds, seed, resamples)
    p = within_kind_permutation(q, cost, kinds, seed, resamples)
    per_kind = {
        names[i]: float(stats.spearmanr(q[g], cost[g]).statistic) if len(g) > 2 else np.nan
        for i, g in enumerate(groups)
    }
    return DoseResult(
        {names[i]: len(g) for i, g in enumerate(groups)},
        float(stats.spearmanr(q, cost).statistic),
        spearman,
        kendall,
        slope,
        p,
        per_kind,
        verdict(spearman),
    )


def verdict(ci: tuple[float, float, float]) -> Verdict:
    """A statistic with its CI (one experiment's stratified Spearman; the power study's
    contrasts): the CI above 0 holds, below 0 does not hold, otherwise (NaN too)
    inconclusive."""
    _, low, high = ci
    if low > 0:
        return HOLDS
    if high < 0:
        return FAILS
    return INCONCLUSIVE


def combined_verdict(verdicts: list[str]) -> Verdict:
    """Across experiments: holds only if it holds in every one; fails if it fails in any."""
    if verdicts and all(v == HOLDS for v in verdicts):
        return HOLDS
    if any(v == FAILS for v in verdicts):
        return FAILS
    return INCONCLUSIVE


def figure(q, cost, kinds, path, title: str, xlabel: str, ylabel: str) -> None:
    """Adaptation cost against Q error, one colour per kind, each kind's least-squares line."""
    plt = pyplot()

    q, cost, kinds = np.asarray(q), np.asarray(cost), np.asarray(kinds)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for g in _groups(kinds):
        (dots,) = ax.plot(np.log10(q[g]), cost[g], "o", ms=4, label=f"{kinds[g[0]]} (n={len(g)})")
        if len(g) > 2 and np.ptp(q[g]) > 0:
            slope, icpt = np.polyfit(np.log10(q[g]), cost[g], 1)
            xs = np.linspace(np.log10(q[g]).min(), np.log10(q[g]).max(), 2)
            ax.plot(xs, slope * xs + icpt, "-", color=dots.get_color(), lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path)


def experiment_verdict(results: dict[str, dict[str, DoseResult]]) -> Verdict:
    """One experiment's verdict over its cells (retraining regime or direction x Q-error
    measure): holds only if every cell holds, does not hold if any cell does not
    (``combined_verdict``). The split's cells (``DECOMPOSED_MEASURES``) are reported and do
    not decide (docs/dose.md, "The observational test at power")."""
    return combined_verdict([r.verdict for r in deciding_cells(results)])


def deciding_cells(results: dict[str, dict]) -> list:
    """The cells that decide an experiment (every cell but the split's,
    ``DECOMPOSED_MEASURES``), in order: ``results`` is regime or direction -> measure -> cell,
    as ``DoseResult`` or as its record."""
    return [r for by in results.values() for m, r in by.items() if m not in DECOMPOSED_MEASURES]


def grid_study(folder, resamples: int) -> dict[str, dict[str, DoseResult]]:
    """The grid's cells (per retraining regime: MSEq and MSE*), with one figure per regime."""
    results = {}
    for regime, d in load_grid_dose(folder).items():
        results[regime] = {
            m: analyse(d[m], d["cost"], d["kind"], resamples=resamples)
            for m in ("mse_q", "mse_star")
        }
        figure(
            d["mse_q"],
            d["cost"],
            d["kind"],
            Path(folder) / f"dose_{regime}.png",
            f"grid: retrained with {regime} on the swapped task",
            "log10 base MSEq (all Q-states, original task)",
            "episodes to settle at 100% (never: 20,000)",
        )
    return results


def crossing_study(folder, resamples: int) -> dict[str, dict[str, DoseResult]]:
    """The crossing's cells (each measure against 1 - AUC) per direction, with one figure per
    direction. One study: the cells of ``policy+expert``; a folder of studies (one per
    direction): ``policy+expert, S -> T px`` each, and figures ``dose_crossing_S-T.png``."""
    studies = crossing_folders(folder)
    out = {}
    for study in studies:
        if not (study / "q-errors" / "q_errors.csv").is_file():
            raise ValueError("no q-errors/q_errors.csv (run study --design dose)")
    for study in studies:
        d, (src, target) = load_crossing_dose(study), _rules(study)
        measures = [m for m in (*CROSSING_MEASURES, *DECOMPOSED_MEASURES) if m in d]
        cells = {m: analyse(d[m], d["cost"], d["kind"], resamples=resamples) for m in measures}
        one = study == Path(folder)  # the folder is itself the one study
        figure(
            d["mse_q"],
            d["cost"],
            d["kind"],
            Path(folder) / ("dose_crossing.png" if one else f"dose_crossing_{src}-{target}.png"),
            f"crossing: adapted from {src} to {target} px (policy+expert)",
            "log10 base Q MSE (both actions, source rule, Monte-Carlo truth)",
            "adaptation cost: 1 - normalised AUC",
        )
        out["policy+expert" if one else f"policy+expert, {src} -> {target} px"] = cells
    return out


def to_markdown(results: dict[str, dict[str, DoseResult]], source: str) -> str:
    """One row per (retraining regime, Q-error measure)."""
    lines = [
        f"Dose-response of `{source}` (verdict rule: docs/dose.md).",
        "",
        "| retraining | Q error | bases per kind | pooled rho | within-kind rho [95% BCa] "
        "| within-kind tau [95% BCa] | slope per unit Q error [95% BCa] | permutation p "
        "| verdict |",
        "|---|---|---|---:|---|---|---|---:|---|",
    ]
    for regime, by_measure in results.items():
        for measure, r in by_measure.items():
            kinds = ", ".join(f"{k} {n}" for k, n in r.n_per_kind.items())
            cells = [
                f"{r.spearman[0]:.2f} [{r.spearman[1]:.2f}, {r.spearman[2]:.2f}]",
                f"{r.kendall[0]:.2f} [{r.kendall[1]:.2f}, {r.kendall[2]:.2f}]",
                f"{r.slope[0]:.3g} [{r.slope[1]:.3g}, {r.slope[2]:.3g}]",
            ]
            lines.append(
                f"| {regime} | {measure} | {kinds} | {r.pooled_spearman:.2f} | "
                f"{' | '.join(cells)} | {r.permutation_p:.4f} | **{r.verdict}** |"
            )
    split = any(m in DECOMPOSED_MEASURES for by in results.values() for m in by)
    rule = (
        "every Q-error cell must hold; the value, advantage and disagreement cells are "
        "reported and do not decide"
        if split
        else "every cell must hold"
    )
    lines += ["", f"Experiment verdict ({rule}): **{experiment_verdict(results)}**"]
    return "\n".join(lines) + "\n"


def summarise(folder, resamples: int, crossing: bool = False) -> tuple[dict, str]:
    """A dose study folder's record block (``results``, ``verdict``) and its ``dose.md`` text."""
    results = (crossing_study if crossing else grid_study)(folder, resamples)
    data = {r: {m: dataclasses.asdict(x) for m, x in by.items()} for r, by in results.items()}
    block = {"results": data, "verdict": experiment_verdict(results)}
    return block, to_markdown(results, str(folder))
