"""Times to an event, analysed as censored, and the two-level bootstrap of the transfer study.

A run's steps to reach (or to settle at) the threshold is a time to an event; a run that ends
its budget without it is right-censored at the budget: it is known only that its time is
longer. ``Times`` holds one kind's runs; ``kaplan_meier`` gives the survival curve (the share
of runs still without the event after t steps), its median and a CI (``scipy.stats.ecdf`` on
``scipy.stats.CensoredData``); ``logrank_p`` tests two kinds (``scipy.stats.logrank``).
``two_level_bootstrap`` resamples bases, then retraining seeds within each base: the base is
the unit of "a DQN base helps".
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from intersection_adapt.vocab import BaseKind

CI_METHOD = "log-log"  # the survival curve's pointwise CI (bounded in [0, 1])


@dataclass(frozen=True)
class Times:
    """Steps to an event of one kind's runs: ``steps[i]`` the event's step, or the run's
    budget when ``observed[i]`` is False (censored there)."""

    steps: np.ndarray
    observed: np.ndarray

    @classmethod
    def of(cls, events: Sequence[float | None], budgets: Sequence[float]) -> Times:
        """From each run's event step (None: never) and its budget [env steps]."""
        if len(events) != len(budgets):
            raise ValueError("one budget per run")
        observed = np.array([e is not None for e in events])
        steps = np.array([b if e is None else e for e, b in zip(events, budgets, strict=True)])
        return cls(steps.astype(float), observed)

    def censored_data(self) -> stats.CensoredData:
        return stats.CensoredData(
            uncensored=self.steps[self.observed], right=self.steps[~self.observed]
        )


@dataclass(frozen=True)
class KaplanMeier:
    """A survival curve: ``steps`` ``(m,)`` and the share without the event after each,
    ``survival`` with its pointwise CI ``low`` / ``high``; the median time and its CI (None:
    the curve, or its bound, never falls to one half within the data, so the time is longer
    than the longest run)."""

    steps: np.ndarray
    survival: np.ndarray
    low: np.ndarray
    high: np.ndarray
    median: float | None
    median_low: float | None
    median_high: float | None
    runs: int
    events: int


def _first_below_half(steps: np.ndarray, curve: np.ndarray) -> float | None:
    hit = np.flatnonzero(curve <= 0.5)
    return float(steps[hit[0]]) if hit.size else None


def kaplan_meier(times: Times, level: float = 0.95) -> KaplanMeier:
    """The Kaplan-Meier estimate of ``times``; the median is the first step at which the
    survival is at most one half, and its CI the steps at which the pointwise CI's lower and
    upper curves first are (Brookmeyer and Crowley's inversion of the band)."""
    n, events = len(times.steps), int(times.observed.sum())
    if events == 0:  # no event: the curve stays at 1 and every median is beyond the data
        one = np.ones(1)
        last = np.array([times.steps.max()])
        return KaplanMeier(last, one, one, one, None, None, None, n, 0)
    sf = stats.ecdf(times.censored_data()).sf
    with warnings.catch_warnings():  # undefined where the curve is 0 or 1: bounded below
        warnings.simplefilter("ignore", RuntimeWarning)
        ci = sf.confidence_interval(confidence_level=level, method=CI_METHOD)
    steps, survival = sf.quantiles, sf.probabilities
    low = np.nan_to_num(ci.low.probabilities, nan=0.0)
    high = np.nan_to_num(ci.high.probabilities, nan=1.0)
    return KaplanMeier(
        steps=steps,
        survival=survival,
        low=low,
        high=high,
        median=_first_below_half(steps, survival),
        median_low=_first_below_half(steps, low),
        median_high=_first_below_half(steps, high),
        runs=n,
        events=events,
    )


def logrank_p(a: Times, b: Times) -> float:
    """Two-sided log-rank p-value of ``a`` against ``b`` (1.0 when neither has an event, or
    when every event of both falls at one step: no variance, no evidence)."""
    if not a.observed.any() and not b.observed.any():
        return 1.0
    with warnings.catch_warnings():  # the statistic is 0 / 0 without variance
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(stats.logrank(x=a.censored_data(), y=b.censored_data()).pvalue)
    return 1.0 if np.isnan(p) else p


def two_level_means(groups: Sequence[np.ndarray], rng: np.random.Generator, resamples: int):
    """``(resamples, *shape)`` bootstrap means of the pooled runs: the groups (bases) drawn
    with replacement, then the runs (retraining seeds) within each drawn group with
    replacement; a group drawn twice counts twice. ``groups[g]`` holds group g's values
    ``(n_g, *shape)``: one number per run (``shape`` empty), or one vector (a curve, ``(T,)``);
    the draws do not depend on ``shape``."""
    groups = [np.asarray(g, dtype=float) for g in groups]
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("every group needs at least one run")
    shape = groups[0].shape[1:]
    if any(g.shape[1:] != shape for g in groups):
        raise ValueError("every run needs values of one shape")
    sizes = np.array([len(g) for g in groups])
    padded = np.zeros((len(groups), sizes.max(), *shape))
    for i, g in enumerate(groups):
        padded[i, : len(g)] = g
    drawn = rng.integers(0, len(groups), (resamples, len(groups)))  # (R, G) groups
    n = sizes[drawn]  # (R, G) runs in each drawn group
    within = (rng.random((resamples, len(groups), sizes.max())) * n[..., None]).astype(int)
    values = padded[drawn[..., None], within]  # (R, G, n_max, *shape), the first n of each used
    used = (np.arange(sizes.max()) < n[..., None]).reshape(*within.shape, *(1,) * len(shape))
    total = n.sum(axis=1).reshape(resamples, *(1,) * len(shape))
    return (values * used).sum(axis=(1, 2)) / total


def two_level_bootstrap(
    groups: Sequence[np.ndarray],
    rng: np.random.Generator,
    resamples: int = 2000,
    level: float = 0.95,
) -> tuple[float, float, float]:
    """(pooled mean, low, high): the mean over every run with a percentile CI from
    ``two_level_means``."""
    boots = two_level_means(groups, rng, resamples)
    a = (1 - level) / 2
    pooled = float(np.concatenate([np.asarray(g, dtype=float) for g in groups]).mean())
    return pooled, float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a))


def total_time_text(
    base_steps: float, base: Times, scratch: Times, event: str, names: tuple[str, str] | None = None
) -> str:
    """Total time (docs/statistics.md, rule 7): the base's own training steps plus its
    adaptations' Kaplan-Meier median steps to ``event``, against scratch's median; which is
    sooner, or why it cannot tell."""
    names = names or ("DQN base", str(BaseKind.SCRATCH))
    km_b, km_s = kaplan_meier(base), kaplan_meier(scratch)
    head = f"total time to {event} (the base's {base_steps:,.0f} training steps counted): "
    if km_b.median is None:
        return head + f"{names[0]} beyond its data: cannot tell"
    total = base_steps + km_b.median
    text = head + f"{names[0]} {total:,.0f}, {names[1]} "
    if km_s.median is not None:
        if km_s.median == total:
            return text + f"{km_s.median:,.0f}: neither sooner"
        sooner = names[1] if km_s.median < total else names[0]
        return text + f"{km_s.median:,.0f}: {sooner} sooner"
    budget = float(scratch.steps.max())
    if budget >= total:
        return text + f"beyond {budget:,.0f}: {names[0]} sooner"
    return text + f"beyond its {budget:,.0f} steps, which end before that: cannot tell"
