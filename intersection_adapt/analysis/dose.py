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
  (``scipy.stats.permutation_test``, ``permutation_type="pairings"``, one sample per kind; it
  needs kinds of equal size, which the studies are designed to have);
- ``kind_regression``: least squares of cost on Q error with one intercept per kind; the slope's
  bootstrap CI (within kinds).

The verdict rule, fixed before any number (docs/family.md): the claim *holds* in an experiment
when the stratified Spearman's 95% CI lies above 0 (more Q error, more cost); it *does not hold*
when the CI lies below 0; otherwise it is *inconclusive*. Across experiments it holds only if it
holds in every one of them; it does not hold if it fails in any.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive"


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
    q, cost = np.asarray(q, float), np.asarray(cost, float)
    groups = _groups(kinds)
    rq, rc = _centred_ranks(q, groups), _centred_ranks(cost, groups)
    denom = np.sqrt((rq**2).sum() * (rc**2).sum())
    return float((rq * rc).sum() / denom) if denom > 0 else float("nan")


def stratified_kendall(q, cost, kinds) -> float:
    """Kendall's tau-b per kind, averaged with the kinds' numbers of pairs as weights."""
    q, cost = np.asarray(q, float), np.asarray(cost, float)
    taus, weights = [], []
    for g in _groups(kinds):
        if len(g) < 2:
            continue
        tau = stats.kendalltau(q[g], cost[g]).statistic
        if np.isfinite(tau):
            taus.append(tau)
            weights.append(len(g) * (len(g) - 1) / 2)
    return float(np.average(taus, weights=weights)) if taus else float("nan")


def kind_slope(q, cost, kinds) -> float:
    """The slope of cost on Q error in a least-squares fit with one intercept per kind."""
    q, cost = np.asarray(q, float), np.asarray(cost, float)
    groups = _groups(kinds)
    design = np.zeros((len(q), 1 + len(groups)))
    design[:, 0] = q
    for j, g in enumerate(groups):
        design[g, 1 + j] = 1.0
    coef, *_ = np.linalg.lstsq(design, cost, rcond=None)
    return float(coef[0])


def within_kind_ci(statistic, q, cost, kinds, seed: int = 0, resamples: int = 2000):
    """(value, low, high): ``statistic(q, cost, kinds)`` and its 95% BCa bootstrap CI, bases
    resampled within each kind (each kind one sample of ``scipy.stats.bootstrap``)."""
    q, cost, kinds = np.asarray(q, float), np.asarray(cost, float), np.asarray(kinds)
    groups = _groups(kinds)
    value = statistic(q, cost, kinds)

    def stat(*idx):
        i = np.concatenate([np.asarray(a, dtype=np.int64) for a in idx])
        return statistic(q[i], cost[i], kinds[i])

    res = stats.bootstrap(
        tuple(g for g in groups),
        stat,
        paired=False,
        vectorized=False,
        n_resamples=resamples,
        method="BCa",
        rng=np.random.default_rng(seed),
    )
    ci = res.confidence_interval
    return float(value), float(ci.low), float(ci.high)


def within_kind_permutation(q, cost, kinds, seed: int = 0, resamples: int = 9999) -> float:
    """One-sided p-value of the stratified Spearman (H1: positive), Q errors shuffled only within
    kinds.

    Raises:
        ValueError: kinds of different sizes (scipy's "pairings" permutes equal-length samples).
    """
    q, cost = np.asarray(q, float), np.asarray(cost, float)
    groups = _groups(kinds)
    if len({len(g) for g in groups}) != 1:
        raise ValueError("the within-kind permutation test needs the same number of bases per kind")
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


@dataclass(frozen=True)
class DoseResult:
    """The within-kind statistics of one experiment's bases."""

    n_per_kind: dict[str, int]
    pooled_spearman: float
    spearman: tuple[float, float, float]  # stratified, with its CI
    kendall: tuple[float, float, float]
    slope: tuple[float, float, float]  # cost per unit Q error, kind intercepts
    permutation_p: float | None
    per_kind_spearman: dict[str, float]
    verdict: str


def analyse(q, cost, kinds, seed: int = 0, resamples: int = 2000) -> DoseResult:
    """Every statistic of the module for one experiment, and its verdict."""
    q, cost, kinds = np.asarray(q, float), np.asarray(cost, float), np.asarray(kinds)
    groups = _groups(kinds)
    names = list(dict.fromkeys(kinds.tolist()))
    spearman = within_kind_ci(stratified_spearman, q, cost, kinds, seed, resamples)
    kendall = within_kind_ci(stratified_kendall, q, cost, kinds, seed, resamples)
    slope = within_kind_ci(kind_slope, q, cost, kinds, seed, resamples)
    try:
        p = within_kind_permutation(q, cost, kinds, seed, resamples)
    except ValueError:
        p = None
    per_kind = {
        n: float(stats.spearmanr(q[g], cost[g]).statistic) if len(g) > 2 else float("nan")
        for n, g in zip(names, groups, strict=True)
    }
    return DoseResult(
        {n: len(g) for n, g in zip(names, groups, strict=True)},
        float(stats.spearmanr(q, cost).statistic),
        spearman,
        kendall,
        slope,
        p,
        per_kind,
        verdict(spearman),
    )


def verdict(spearman: tuple[float, float, float]) -> str:
    """One experiment: the stratified Spearman's CI above 0 holds, below 0 does not hold."""
    _, low, high = spearman
    if low > 0:
        return HOLDS
    if high < 0:
        return FAILS
    return INCONCLUSIVE


def combined_verdict(verdicts: list[str]) -> str:
    """Across experiments: holds only if it holds in every one; fails if it fails in any."""
    if verdicts and all(v == HOLDS for v in verdicts):
        return HOLDS
    if any(v == FAILS for v in verdicts):
        return FAILS
    return INCONCLUSIVE
