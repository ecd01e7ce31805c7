"""The report's numbers: every claim measured, and the crossing's tables as statistics (IQM or
mean with a 95% bootstrap CI). Nothing here formats text; ``markdown.py`` renders it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intersection_adapt.analysis import family
from intersection_adapt.analysis.claim_inputs import (
    ADAPT_BASES,
    CrossingResults,
    Measurement,
    ReportConfig,
)
from intersection_adapt.analysis.claims import Claim, base_episodes_to_reach, evaluate_claims
from intersection_adapt.analysis.report.inputs import ReportInputs
from intersection_adapt.analysis.stats import bootstrap_ci, iqm
from intersection_adapt.vocab import BaseKind

CI = tuple[float, float, float]
#: The Q-error columns of the base table, in order.
Q_COLUMNS = ("mse_expert_action", "mse_both", "mse_both_expert_states", "mse_both_random_states")
#: The adaptation table's columns, in order.
ADAPT_COLUMNS = (
    "steps_to_reach",
    "steps_to_settle",
    "episodes_to_settle",
    "final_accuracy",
    "normalised_auc",
    "relapses",
)


@dataclass(frozen=True)
class CrossingNumbers:
    """The crossing's tables: per base, per column, a statistic with its 95% CI."""

    seeds: list[int]
    budget: int
    adapt: dict[BaseKind, dict[str, CI]]
    bases: dict[BaseKind, dict[str, CI]]
    q_errors: dict[BaseKind, dict[str, CI]]


@dataclass(frozen=True)
class Measured:
    """Everything the report states, as records."""

    claims: list[tuple[Claim, Measurement]]
    crossing: CrossingNumbers
    family_claims: list[tuple[str, str, str, str]]


def crossing_numbers(c: CrossingResults, cfg: ReportConfig) -> CrossingNumbers:
    """The adaptation, base and Q-error tables (IQM, or the mean of relapses, with stratified
    bootstrap CIs over seeds; one generator, drawn in table order)."""
    rng = np.random.default_rng(cfg.rng_seed)

    def ci(values, stat) -> CI:
        return bootstrap_ci(np.asarray(values, dtype=float), stat, rng, cfg.resamples)

    seeds = c.adapt_seeds()
    adapt: dict[BaseKind, dict[str, CI]] = {}
    for b in ADAPT_BASES:
        runs = [c.runs[f"adapt-{b}"][s] for s in seeds]
        episodes = [r["curve"]["episodes_to_settle"] for r in runs]
        episodes = [r["episodes"] if e is None else e for e, r in zip(episodes, runs, strict=True)]
        values = (
            (c.adapt(b, "steps_to_reach"), iqm),
            (c.adapt(b, "steps_to_settle"), iqm),
            (episodes, iqm),
            ([r["final_evaluation"]["accuracy"] for r in runs], iqm),
            ([r["curve"]["normalised_auc"] for r in runs], iqm),
            (c.relapses(b, cfg.target_accuracy), np.mean),
        )
        adapt[b] = {col: ci(v, stat) for col, (v, stat) in zip(ADAPT_COLUMNS, values, strict=True)}
    bases: dict[BaseKind, dict[str, CI]] = {}
    for b in BaseKind.trained():
        runs = list(c.runs.get(f"train-{b}", {}).values())
        accuracy = [r["final_evaluation"]["accuracy"] for r in runs]
        bases[b] = {
            "episodes_to_reach": ci(base_episodes_to_reach(c, b), iqm),
            "final_accuracy": ci(accuracy, iqm),
        }
    q_errors: dict[BaseKind, dict[str, CI]] = {}
    for b in BaseKind.trained():
        runs = [c.runs.get(f"qerror-{b}", {}).get(s) for s in seeds]
        runs = [r for r in runs if r is not None]
        q_errors[b] = {k: ci([r[k] for r in runs], iqm) for k in Q_COLUMNS}
    return CrossingNumbers(seeds, c.budget(), adapt, bases, q_errors)


def measure(inputs: ReportInputs, cfg: ReportConfig) -> Measured:
    """Every claim, the crossing's tables and the family's claims, from the loaded results."""
    claims = evaluate_claims(inputs.grid, inputs.crossing, cfg, inputs.doses)
    rows = family.claims_rows(inputs.family, cfg) if inputs.family.runs else []
    return Measured(claims, crossing_numbers(inputs.crossing, cfg), rows)
