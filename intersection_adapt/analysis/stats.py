"""Statistics of the multi-seed study (the rliable method, in plain numpy).

Arrays are ``(num_runs,)`` per condition: one score per seed. The means and bootstraps run in
float64 whatever the precision of the input (a float32 score gives the float64 answer).
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def bca_ci(samples, statistic, seed: int, resamples: int, vectorized: bool) -> tuple[float, float]:
    """(low, high): the 95% BCa bootstrap interval of ``statistic`` over independent
    ``samples`` (each resampled on its own: ``scipy.stats.bootstrap``, unpaired), drawn from
    ``numpy.random.default_rng(seed)``."""
    res = stats.bootstrap(
        tuple(samples),
        statistic,
        paired=False,
        vectorized=vectorized,
        n_resamples=resamples,
        method="BCa",
        rng=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the scores (25% trimmed each side)."""
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    lo, hi = int(np.floor(0.25 * n)), n - int(np.floor(0.25 * n))
    return float(x[lo:hi].mean())


def bootstrap_ci(
    x: np.ndarray, stat, rng: np.random.Generator, resamples: int, level: float = 0.95
) -> tuple[float, float, float]:
    """(statistic, low, high): percentile bootstrap over runs (stratified: one task per call)."""
    x = np.asarray(x, dtype=float)
    idx = rng.integers(len(x), size=(resamples, len(x)))
    boots = np.array([stat(x[i]) for i in idx])
    a = (1 - level) / 2
    return float(stat(x)), float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))


def prob_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + 0.5 P(X = Y) over all pairs of runs (X better when larger)."""
    x, y = np.asarray(x)[:, None], np.asarray(y)[None, :]
    return float(((x > y) + 0.5 * (x == y)).mean())


def prob_improvement_ci(
    x: np.ndarray, y: np.ndarray, rng: np.random.Generator, resamples: int
) -> tuple[float, float, float]:
    """``prob_improvement`` with a bootstrap CI resampling each condition's runs."""
    x, y = np.asarray(x), np.asarray(y)
    boots = [
        prob_improvement(x[rng.integers(len(x), size=len(x))], y[rng.integers(len(y), size=len(y))])
        for _ in range(resamples)
    ]
    return (
        prob_improvement(x, y),
        float(np.quantile(boots, 0.025)),
        float(np.quantile(boots, 0.975)),
    )


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks from 1, ties sharing their average rank."""
    x = np.asarray(x)
    order = np.argsort(x)
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        r[tie] = r[tie].mean()
    return r


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (NaN if either side is constant)."""
    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return np.nan
    return float(np.corrcoef(rx, ry)[0, 1])


def spearman_ci(
    x: np.ndarray, y: np.ndarray, rng: np.random.Generator, resamples: int
) -> tuple[float, float, float]:
    """Spearman's rho with a bootstrap CI over (x, y) pairs."""
    x, y = np.asarray(x), np.asarray(y)
    boots = []
    for _ in range(resamples):
        i = rng.integers(len(x), size=len(x))
        boots.append(spearman(x[i], y[i]))
    boots = np.array(boots)
    boots = boots[~np.isnan(boots)]
    if boots.size == 0:
        return spearman(x, y), np.nan, np.nan
    return spearman(x, y), float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))
