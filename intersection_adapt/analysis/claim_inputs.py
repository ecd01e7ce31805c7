"""What the report's claims read: its configuration (``ReportConfig``), a claim's measurement,
the grid's, the crossing's and the dose studies' results as loaded from their folders, and the
small helpers every claim's text and verdict share."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from intersection_adapt.analysis.stats import (
    bootstrap_ci,
    prob_improvement_ci,
)
from intersection_adapt.errors import UsageError
from intersection_adapt.records.curves import CurvePoint, from_csv, streak_end
from intersection_adapt.records.summaries import read_record
from intersection_adapt.vocab import BaseKind, Verdict

HOLDS, PARTLY, FAILS = Verdict.HOLDS, Verdict.PARTLY, Verdict.FAILS
INCONCLUSIVE = Verdict.INCONCLUSIVE


ADAPT_BASES = tuple(BaseKind)


@dataclass(frozen=True)
class ReportConfig:
    """Every number that decides a verdict or a statistic of the report."""

    rng_seed: int = 2024  # each claim's bootstrap draws start from this seed
    resamples: int = 2000  # bootstrap resamples
    p_threshold: float = 0.5  # a probability of improvement whose CI lies above this holds
    among_highest: int = 3  # "among the highest Q errors": a rank at most this (1 = highest)
    settle_share: float = 0.5  # a grid regime "reaches 100%" unless fewer than this share settle
    target_accuracy: float = 0.9  # the crossing's "settled"/"relapse" threshold
    # steps to hold in the reproduction and family v1 (docs/statistics.md, rule 1): the bar
    # met at this many consecutive evaluations, ending at the event
    hold_evaluations: int = 3


@dataclass(frozen=True)
class Measurement:
    """What a claim's function measured (``text``) and its verdict by the stated rule;
    ``reason``: why an inconclusive verdict is one where more seeds cannot decide (the claims
    table then says so instead of "at these seeds"; docs/statistics.md, rule 6); ``brief``:
    the README's shorter text, where ``text`` carries an old reading in full (None: ``text``)."""

    text: str
    verdict: Verdict
    reason: str | None = None
    brief: str | None = None

    @property
    def phrase(self) -> str:
        """The claims table's wording of the verdict."""
        if self.reason and self.verdict == Verdict.INCONCLUSIVE:
            return f"inconclusive ({self.reason})"
        return Verdict(self.verdict).phrase


@dataclass(frozen=True)
class GridSeed:
    """One row of the grid's ``per_seed.csv``: one network of one table cell.

    Attributes:
        table: 1 (original task) or 2 (retrained on the swapped task).
        base: the base retrained (table 2: ``supervised`` or ``policy+expert``), else "".
        regime: the training regime.
        seed: the study seed.
        final_acc: accuracy after the last episode.
        epi: episodes after which accuracy stays at 100% (None: it never settled there).
        mse_star, mse_q: MSE over optimal (state, action) pairs and over all of them.
    """

    table: int
    base: str
    regime: str
    seed: int
    final_acc: float
    epi: int | None
    mse_star: float
    mse_q: float


@dataclass(frozen=True)
class GridResults:
    rows: tuple[GridSeed, ...]

    def cell(self, table: int, regime: str, base: str = "") -> list[GridSeed]:
        return [r for r in self.rows if r.table == table and r.regime == regime and r.base == base]

    def regimes(self, table: int) -> list[str]:
        return list(dict.fromkeys(r.regime for r in self.rows if r.table == table))

    def mean(self, table: int, regime: str, key: str, base: str = "") -> float:
        return float(np.mean([getattr(r, key) for r in self.cell(table, regime, base)]))

    def epi_mean(self, table: int, regime: str, base: str = "") -> float:
        """Mean EPI over the seeds that settled at 100% (NaN if none did)."""
        settled = [r.epi for r in self.cell(table, regime, base) if r.epi is not None]
        return float(np.mean(settled)) if settled else float("nan")

    def settled(self, table: int, regime: str, base: str = "") -> tuple[int, int]:
        cell = self.cell(table, regime, base)
        return sum(r.epi is not None for r in cell), len(cell)


def load_grid(folder: Path) -> GridResults:
    """The grid's per-seed results (``per_seed.csv`` written by ``python -m grid``)."""
    path = Path(folder) / "per_seed.csv"
    if not path.is_file():
        raise UsageError(f"missing result file {path}: run python -m grid first")
    rows = []
    with path.open() as f:
        for r in csv.DictReader(f):
            rows.append(
                GridSeed(
                    table=int(r["table"]),
                    base=r["base"],
                    regime=r["regime"],
                    seed=int(r["seed"]),
                    final_acc=float(r["final_acc"]),
                    epi=int(r["epi"]) if r["epi"].isdigit() else None,
                    mse_star=float(r["mse_star"]),
                    mse_q=float(r["mse_q"]),
                )
            )
    return GridResults(tuple(rows))


@dataclass(frozen=True)
class CrossingResults:
    """The crossing study's run summaries: ``runs[NAME][seed]`` (NAME like ``adapt-dqn``), each a
    ``summary.json`` dict, with its curve as ``points`` (a list of ``CurvePoint``)."""

    runs: dict[str, dict[int, dict]] = field(default_factory=dict)
    study: dict = field(default_factory=dict)

    def adapt_seeds(self) -> list[int]:
        """Seeds with all three adaptations finished."""
        sets = [set(self.runs.get(f"adapt-{b}", {})) for b in ADAPT_BASES]
        return sorted(set.intersection(*sets))

    def budget(self) -> int:
        seeds = self.adapt_seeds()
        return int(self.runs["adapt-dqn"][seeds[0]]["env_steps"])

    def adapt(self, base: str, key: str) -> np.ndarray:
        """Per adaptation seed: a curve summary's ``key`` (None -> the whole budget)."""
        budget = self.budget()
        return np.array(
            [_or(self.runs[f"adapt-{base}"][s]["curve"][key], budget) for s in self.adapt_seeds()],
            dtype=float,
        )

    def hold_events(self, base: str, cfg: ReportConfig) -> list[int | None]:
        """Per adaptation seed: steps to hold (docs/statistics.md, rule 1), the env steps at
        the first evaluation ending ``cfg.hold_evaluations`` consecutive ones with accuracy at
        least ``cfg.target_accuracy`` (a stopping time); None if none does."""
        out = []
        for s in self.adapt_seeds():
            points = self.runs[f"adapt-{base}"][s]["points"]
            ok = [p.accuracy >= cfg.target_accuracy for p in points]
            out.append(streak_end(points, ok, cfg.hold_evaluations))
        return out

    def held(self, base: str, cfg: ReportConfig) -> np.ndarray:
        """``hold_events`` as numbers, a run that never held counted as the whole budget (as
        ``adapt`` counts one that never settled)."""
        budget = self.budget()
        return np.array([_or(e, budget) for e in self.hold_events(base, cfg)], dtype=float)

    def relapses(self, base: str, threshold: float) -> np.ndarray:
        return np.array(
            [
                relapses(self.runs[f"adapt-{base}"][s]["points"], threshold)
                for s in self.adapt_seeds()
            ],
            dtype=float,
        )


def _or(value, default) -> float:
    """``value``, or ``default`` when it is None (0 is a value, not a missing one)."""
    return float(default if value is None else value)


def relapses(points: list[CurvePoint], threshold: float) -> int:
    """Evaluations below ``threshold`` after the first one at or above it."""
    first = next((i for i, p in enumerate(points) if p.accuracy >= threshold), len(points))
    return sum(1 for p in points[first + 1 :] if p.accuracy < threshold)


def relapse_rate(points: list[CurvePoint], threshold: float) -> float | None:
    """Relapses per evaluation of exposure: ``relapses`` over the evaluations after the
    first one at or above ``threshold`` (None: no exposure, never reached or reached at the
    last evaluation; docs/statistics.md, rule 3)."""
    first = next((i for i, p in enumerate(points) if p.accuracy >= threshold), len(points))
    exposure = len(points) - first - 1
    return None if exposure <= 0 else relapses(points, threshold) / exposure


def load_crossing(root: Path) -> CrossingResults:
    """Every ``seedS/NAME/summary.json`` under ``root``, with its ``curve.csv``."""
    runs: dict[str, dict[int, dict]] = {}
    for seed_dir in sorted(Path(root).glob("seed*")):
        seed = int(seed_dir.name[4:])
        for run in sorted(seed_dir.iterdir()):
            summary = run / "summary.json"
            if summary.is_file():
                data = read_record(summary)
                if (run / "curve.csv").is_file():
                    data["points"] = from_csv((run / "curve.csv").read_text())
                runs.setdefault(run.name, {})[seed] = data
    if not runs:
        raise UsageError(f"no study results in {root}: run python -m intersection_adapt.study")
    study_file = Path(root) / "study.json"
    study = json.loads(study_file.read_text()) if study_file.is_file() else {}
    results = CrossingResults(runs, study)
    if not results.adapt_seeds():
        raise UsageError(f"{root} has no seed with all three adaptations finished")
    return results


def fmt(x: float | None, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return "–"
    return f"{x:,.{digits}f}"


def ci_text(t: tuple[float, float, float], digits: int = 2) -> str:
    return f"{fmt(t[0], digits)} [{fmt(t[1], digits)}, {fmt(t[2], digits)}]"


def verdict_from_p(p: tuple[float, float, float], threshold: float = 0.5) -> Verdict:
    """Rule: the CI of a probability of improvement above ``threshold`` -> holds; below ->
    does not hold; straddling it -> partly (not resolved by these seeds)."""
    if p[1] > threshold:
        return HOLDS
    if p[2] < threshold:
        return FAILS
    return INCONCLUSIVE


def by_count(hits: int, needed: int) -> Verdict:
    """Rule for a claim of several parts: all of them hold -> holds, none -> does not hold."""
    return HOLDS if hits == needed else FAILS if hits == 0 else PARTLY


@dataclass(frozen=True)
class DoseResults:
    """The dose-response studies' ``dose.json`` (``python -m intersection_adapt.dose``) of
    the grid and of the crossing, and the verdicts of their interventions on the Q error
    (``interventions.json``'s ``results.verdict``); None where not analysed."""

    grid: dict | None = None
    crossing: dict | None = None
    grid_interventions: str | None = None
    crossing_interventions: str | None = None

    @classmethod
    def load(
        cls, grid: Path, crossing: Path, interventions: tuple[Path, Path] | None = None
    ) -> DoseResults:
        """From the two dose folders and, if given, the (grid, crossing) intervention ones."""

        def read(path: Path) -> dict | None:
            return json.loads(path.read_text()) if path.is_file() else None

        verdicts = []
        for folder in interventions or ():
            record = read(folder / "interventions.json")
            verdicts.append(None if record is None else record["results"]["verdict"])
        return cls(read(grid / "dose.json"), read(crossing / "dose.json"), *verdicts)


# --- the crossing ---------------------------------------------------------------------------
def fewer_is_better(
    what: str,
    a: tuple[str, np.ndarray],
    b: tuple[str, np.ndarray],
    stat,
    digits: int,
    better: str,
    cfg: ReportConfig,
) -> Measurement:
    """Condition ``a`` has smaller values than ``b``: the verdict of P(a < b), see
    ``verdict_from_p``."""
    rng = np.random.default_rng(cfg.rng_seed)
    (a_name, a_vals), (b_name, b_vals) = a, b
    a_vals, b_vals = np.asarray(a_vals, float), np.asarray(b_vals, float)
    # a run that never got there (NaN) is later than every run that did, and ties with the
    # others that never did: +inf, for the comparison only
    a_cmp, b_cmp = (np.where(np.isnan(x), np.inf, x) for x in (a_vals, b_vals))
    p = prob_improvement_ci(-a_cmp, -b_cmp, rng, cfg.resamples)
    a_ci, b_ci = (_reached_text(x, stat, digits, rng, cfg) for x in (a_vals, b_vals))
    text = f"{what}: {a_name} {a_ci}, {b_name} {b_ci}; P({better}) = {ci_text(p)}"
    return Measurement(text, verdict_from_p(p, cfg.p_threshold))


def _reached_text(x: np.ndarray, stat, digits: int, rng, cfg: ReportConfig) -> str:
    """The statistic of the runs that got there, with its CI, and how many never did."""
    reached = x[~np.isnan(x)]
    if reached.size == 0:
        return f"never ({x.size}/{x.size})"
    text = ci_text(bootstrap_ci(reached, stat, rng, cfg.resamples), digits)
    return text if reached.size == x.size else f"{text}, never {x.size - reached.size}/{x.size}"


def base_episodes_to_reach(c: CrossingResults, base: str) -> np.ndarray:
    """Episodes the base needed to first reach the threshold (NaN: it never did)."""
    runs = c.runs.get(f"train-{base}", {})
    return np.array([_or(r["curve"]["episodes_to_reach"], np.nan) for r in runs.values()])


def q_error_pairs(
    c: CrossingResults, cost: Callable[[str], np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(base Q error over both actions, its adaptation's cost, kind) for every base with both;
    ``cost``: a kind -> its cost per adaptation seed (default: steps to settle)."""
    cost = cost or (lambda base: c.adapt(base, "steps_to_settle"))
    seeds = c.adapt_seeds()
    xs, ys, kinds = [], [], []
    for base in BaseKind.trained():
        errors = c.runs.get(f"qerror-{base}", {})
        settle = dict(zip(seeds, cost(base), strict=True))
        for s in seeds:
            if s in errors:
                xs.append(errors[s]["mse_both"])
                ys.append(settle[s])
                kinds.append(base)
    return np.array(xs, dtype=float), np.array(ys, dtype=float), kinds
