"""Tests with bases as the unit, and Holm's correction over a family of claims
(docs/statistics.md, rule 2).

A side of a comparison is a list of groups (a base's runs; a scratch run is a group of its
own). ``permutation_p`` shuffles whole groups between the two sides; ``smallest_p`` is the
least p-value a design can give, known before any run; ``holm`` is the step-down correction.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

Groups = Sequence[Sequence[object]]  # per group, its runs (anything the statistic reads)
Statistic = Callable[[list, list], float]  # (runs of side a, runs of side b) -> a number


@dataclass(frozen=True)
class Permutation:
    """How a permutation test runs: all splits up to ``max_exact``, else ``draws`` random
    ones from generator seed ``seed``."""

    max_exact: int = 20_000
    draws: int = 20_000
    seed: int = 2024


def splits(n_a: int, n_b: int) -> int:
    """How many ways the ``n_a + n_b`` groups split into sides of ``n_a`` and ``n_b``."""
    return math.comb(n_a + n_b, n_a)


def smallest_p(n_a: int, n_b: int, design: Permutation = Permutation()) -> float:
    """The least two-sided p-value the design can give, before any run: 2 over the splits
    when the sides are equal (a split and its mirror are equally extreme), else 1 over them;
    with random splits, no less than 1 / (1 + draws)."""
    total = splits(n_a, n_b)
    least = (2 if n_a == n_b else 1) / total
    return least if total <= design.max_exact else max(least, 1 / (1 + design.draws))


def permutation_p(
    a: Groups, b: Groups, statistic: Statistic, design: Permutation = Permutation()
) -> float:
    """Two-sided p of ``statistic`` with whole groups shuffled between the sides: the share
    of splits whose statistic is at least the observed one in absolute value (exact over
    every split, or ``(1 + hits) / (1 + draws)`` over random ones)."""
    pool = [list(g) for g in (*a, *b)]
    n_a, total = len(a), splits(len(a), len(b))

    def value(side: Sequence[int]) -> float:
        chosen = set(side)
        runs_a = [r for i in side for r in pool[i]]
        runs_b = [r for i, g in enumerate(pool) if i not in chosen for r in g]
        return abs(statistic(runs_a, runs_b))

    observed = value(range(n_a)) - 1e-12  # ties count as at least as extreme
    if total <= design.max_exact:
        hits = sum(value(s) >= observed for s in itertools.combinations(range(len(pool)), n_a))
        return hits / total
    rng = np.random.default_rng(design.seed)
    hits = sum(
        value(rng.choice(len(pool), n_a, replace=False)) >= observed for _ in range(design.draws)
    )
    return (1 + hits) / (1 + design.draws)


def holm(p_values: Sequence[float], alpha: float) -> list[bool]:
    """Holm's step-down: with the p-values sorted, reject the i-th smallest (i from 0) while
    every one up to it is at most ``alpha / (m - i)``; in the input's order."""
    m = len(p_values)
    order = np.argsort(p_values, kind="stable")
    rejected = [False] * m
    for i, j in enumerate(order):
        if p_values[j] > alpha / (m - i):
            break
        rejected[j] = True
    return rejected


def holm_threshold(p_values: Sequence[float], alpha: float, index: int) -> float:
    """The threshold Holm holds the ``index``-th p-value to: ``alpha / (m - rank)``."""
    rank = int(np.flatnonzero(np.argsort(p_values, kind="stable") == index)[0])
    return alpha / (len(p_values) - rank)


def detectable(se: float, threshold: float, power: float = 0.8) -> float:
    """The minimum detectable effect of a two-sided test at ``threshold`` with ``power``:
    ``(z(1 - threshold / 2) + z(power)) * se`` (normal approximation)."""
    return float((stats.norm.ppf(1 - threshold / 2) + stats.norm.ppf(power)) * se)
