"""The power study's runs, read from their folders, and what is measured on them: the rules'
sizes (``PowerRules``), one record per run (``PowerRun``), its cells and groups by base, the
events' times, the per-run measures of the tables, the mean curves, the compute, and the bases
study's records (claim 1)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from intersection_adapt.analysis import clustered
from intersection_adapt.analysis.claim_inputs import ReportConfig
from intersection_adapt.analysis.family import HEADLINE_REGIME
from intersection_adapt.analysis.survival import (
    Times,
    kaplan_meier,
    two_level_bootstrap,
    two_level_means,
)
from intersection_adapt.errors import UsageError
from intersection_adapt.records.curves import (
    CurvePoint,
    from_csv,
    hold_window,
    robust_hold,
)
from intersection_adapt.records.summaries import (
    BaseRecord,
    RunKey,
    file_sha256,
    read_record,
    relative_path,
)
from intersection_adapt.vocab import BaseKind

KINDS = (BaseKind.DQN, BaseKind.BC, BaseKind.SCRATCH)


#: the safety cost while learning: training outcome -> its row's words
OUTCOMES = {"collision": "collisions", "unsafe": "unsafe crossings", "frozen": "freezes"}


@dataclass(frozen=True)
class PowerRules:
    """The numbers of the pre-stated verdict rules (docs/family.md, issue 22)."""

    alpha: float = 0.05  # a log-rank p below this is a difference
    far: float = 10.0  # "far faster": BC's median below DQN's divided by this
    min_reached: int = 5  # claim 3 needs this many runs per kind that reached the threshold
    # steps to hold (docs/statistics.md, rule 1): the lower bound held for the evaluations
    # covering this many env steps, ending at the event
    hold_steps: int = 100_000
    # rule 2: the permutation test's design and the power the detectable effect is for
    permutation: clustered.Permutation = field(default_factory=clustered.Permutation)
    power: float = 0.8


@dataclass(frozen=True)
class PowerRun:
    """One retraining of the power study (or of its pilot).

    Attributes:
        flags, source_px, target_px, regime, kind, seed: its cell, from its record.
        base: its base's checkpoint SHA-256 (None: scratch, each run its own group).
        budget: its adaptation's env steps.
        transfer: ``summary.json["transfer"]``; points: its curve.
        wall_s: its training's wall time [s] (an ensemble member: its unit's).
        unit: what identifies the unit it trained in (its cell, kind and the members' seeds;
            empty: trained alone).
    """

    flags: str
    source_px: float
    target_px: float
    regime: str
    kind: BaseKind
    seed: int
    base: str | None
    budget: int
    transfer: dict
    points: tuple[CurvePoint, ...]
    wall_s: float = float("nan")
    unit: tuple = ()

    def event(self, key: str) -> int | None:
        """``transfer[key]`` (``steps_to_reach``, ``steps_to_settle`` or, computed from the
        curve by ``load_power``, ``steps_to_hold``; None: never)."""
        return self.transfer[key]


def load_power(root: Path, hold_steps: int = PowerRules.hold_steps) -> list[PowerRun]:
    """Every finished adaptation under ``root`` (any depth), in path order; each run's
    ``steps_to_hold`` (docs/statistics.md, rule 1) computed from its curve, with its own
    evaluation's episodes and lower bound.

    Raises:
        UsageError: a ``summary.json`` that is not an adaptation record.
    """
    runs = []
    for summary in sorted(Path(root).rglob("summary.json")):
        data = read_record(summary)
        try:
            key = RunKey.of(data)
            transfer = data["transfer"]
        except (KeyError, ValueError) as err:
            raise UsageError(
                f"{relative_path(summary)}: not an adaptation record ({err})"
            ) from None
        points = tuple(from_csv((summary.parent / "curve.csv").read_text()))
        ev = data["settings"]["evaluation"]
        window = hold_window(list(points), hold_steps)
        held = robust_hold(
            list(points), int(ev["curve_episodes"]), float(ev["settle_lower_bound"]), window
        )
        transfer = {**transfer, "steps_to_hold": held}
        runs.append(
            PowerRun(
                flags=key.flags,
                source_px=float(transfer["source_gap_px"]),
                target_px=key.gap_px,
                regime=key.regime,
                kind=key.base,
                seed=key.seed,
                base=None if key.base == BaseKind.SCRATCH else data["base_sha256"],
                budget=int(transfer["adapt_env_steps"]),
                transfer=transfer,
                points=points,
                wall_s=float(data.get("wall_s", float("nan"))),
                unit=_unit(key, float(transfer["source_gap_px"]), data.get("ensemble")),
            )
        )
    return runs


def _unit(key: RunKey, source_px: float, ensemble: dict | None) -> tuple:
    """A member's unit: its cell, regime, kind and its members' seeds (() if alone)."""
    if not ensemble:
        return ()
    return (key.flags, source_px, key.gap_px, key.regime, key.base, tuple(ensemble["seeds"]))


def compute_cost(runs: list[PowerRun]) -> tuple[int, float]:
    """The study's compute: (units, core-seconds), each unit's wall counted once (its members
    trained together in one process on one core), a run trained alone as a unit of its own.
    A run without a wall time (NaN) adds nothing; ``cost_text`` says how many there are."""
    walls: dict[tuple, float] = {}
    for i, r in enumerate(runs):
        unit = r.unit or ("alone", i)
        wall = 0.0 if np.isnan(r.wall_s) else r.wall_s
        walls[unit] = max(walls.get(unit, 0.0), wall)
    return len(walls), float(sum(walls.values()))


def cost_text(runs: list[PowerRun]) -> str:
    """One sentence: the runs, their units and the core-hours they took."""
    units, core_s = compute_cost(runs)
    size = max((len(r.unit[-1]) for r in runs if r.unit), default=1)  # the members' seeds
    untimed = sum(np.isnan(r.wall_s) for r in runs)
    missing = f" ({untimed} runs have no wall time and count 0)" if untimed else ""
    return (
        f"Compute: {len(runs)} runs in {units} units (an ensemble of up to {size} runs trained "
        f"in one process on one core), {core_s / 3600:.1f} core-hours{missing}: the sum of the "
        "units' wall times, read from the runs' records."
    )


def cells(runs: list[PowerRun], regime: str = HEADLINE_REGIME) -> list[tuple[str, float, float]]:
    """The (mode, source, target) cells run under ``regime``: modes, then sources, sorted."""
    return sorted({(r.flags, r.source_px, r.target_px) for r in runs if r.regime == regime})


def cell_runs(runs: list[PowerRun], cell: tuple, kind: str, regime: str = HEADLINE_REGIME):
    """The runs of one kind in ``cell`` under ``regime``, by base then seed."""
    got = [r for r in runs if (r.flags, r.source_px, r.target_px) == cell]
    got = [r for r in got if r.kind == kind and r.regime == regime]
    return sorted(got, key=lambda r: (r.base or "", r.seed))


def groups(runs: list[PowerRun], value: Callable[[PowerRun], object]) -> list[np.ndarray]:
    """``value`` of each run (a number, or a vector), one array per base, ``(n_base, *shape)``
    (a scratch run: a group of its own)."""
    by: dict[object, list] = {}
    for i, r in enumerate(runs):
        by.setdefault(r.base if r.base is not None else (BaseKind.SCRATCH, i), []).append(value(r))
    return [np.asarray(v, dtype=float) for v in by.values()]


def mean_ci(groups_: list[np.ndarray], cfg: ReportConfig) -> tuple[float, float, float]:
    """(pooled mean, low, high): the two-level bootstrap's 95% percentile CI."""
    return two_level_bootstrap(groups_, np.random.default_rng(cfg.rng_seed), cfg.resamples)


def contrast_ci(a: list[np.ndarray], b: list[np.ndarray], cfg: ReportConfig):
    """(mean of a - mean of b, low, high), the two kinds resampled independently."""
    rng = np.random.default_rng(cfg.rng_seed)
    boots = two_level_means(a, rng, cfg.resamples) - two_level_means(b, rng, cfg.resamples)
    value = float(np.concatenate(a).mean() - np.concatenate(b).mean())
    return value, float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))


def times(runs: list[PowerRun], key: str) -> Times:
    """Steps to ``key``'s event, each run censored at its budget when it never happened."""
    return Times.of([r.event(key) for r in runs], [r.budget for r in runs])


def sooner(a: Times, b: Times) -> int:
    """+1 when ``a``'s event comes sooner than ``b``'s, -1 when later, 0 when neither tells:
    by the Kaplan-Meier medians when both lie within the data, else by the share of runs with
    the event by the budget."""
    ma, mb = kaplan_meier(a).median, kaplan_meier(b).median
    if ma is not None and mb is not None:
        return int(np.sign(mb - ma))
    return int(np.sign(a.observed.mean() - b.observed.mean()))


def mean_curve(runs: list[PowerRun], cfg: ReportConfig) -> tuple[np.ndarray, ...]:
    """The runs' accuracy curve, mean over runs with the two-level bootstrap's 95% percentile
    band (bases, then seeds within each base): (env steps, mean, low, high), each ``(T,)``
    over the evaluation points every run has (a shorter run cuts the curve)."""
    length = min(len(r.points) for r in runs)
    steps = np.array([p.steps for p in runs[0].points[:length]], dtype=float)
    if any([p.steps for p in r.points[:length]] != list(steps) for r in runs):
        raise ValueError("the runs of a curve are evaluated at different steps")
    curves = groups(runs, lambda r: [p.accuracy for p in r.points[:length]])
    boots = two_level_means(curves, np.random.default_rng(cfg.rng_seed), cfg.resamples)
    mean = np.concatenate(curves).mean(axis=0)
    return steps, mean, np.quantile(boots, 0.025, axis=0), np.quantile(boots, 0.975, axis=0)


def _reached(r: PowerRun) -> float:
    return float(r.event("steps_to_reach") is not None)


def _settled(r: PowerRun) -> float:
    return float(r.event("steps_to_settle") is not None)


def _held(r: PowerRun) -> float:
    return float(r.event("steps_to_hold") is not None)


#: the event of "settles", its share, and the words of its times and share
EVENTS = {
    "steps_to_hold": (_held, "steps to hold", "share held"),
    "steps_to_settle": (_settled, "steps to settle", "share settled"),
}


def _auc(r: PowerRun) -> float:
    return float(r.transfer["auc"])


@dataclass(frozen=True)
class BaseTimes:
    """A base's training: its cell, and its episodes to reach the threshold on its own rule
    (None: never, censored at ``episodes``).

    Attributes:
        accuracy: its final evaluation on its own rule; learnt: ``accuracy`` >= its record's
            ``target_accuracy`` (a base below it stays in the study, flagged).
        sha256: its checkpoint's SHA-256, the ``base_sha256`` of the runs of record schema 2
            retrained from it (None: no checkpoint beside its record).
        weights_sha256: its weights' SHA-256 from its record, the ``base_sha256`` of the
            runs of schema 3 (None: a record older than schema 3).
    """

    kind: BaseKind
    flags: str
    source_px: float
    seed: int
    episodes_to_reach: int | None
    episodes: int
    accuracy: float = float("nan")
    learnt: bool = False
    sha256: str | None = None
    weights_sha256: str | None = None


def load_bases(root: Path) -> list[BaseTimes]:
    """Every base record ``root/FLAGS/gapG/KIND/seedS/summary.json`` (the bases study as
    ``ship`` keeps it); the cell comes from the record.

    Raises:
        UsageError: a record that does not read.
    """
    out = []
    for path in sorted(Path(root).glob("*/gap*/*/seed*/summary.json")):
        try:
            record = BaseRecord.load(path)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise UsageError(f"{relative_path(path)}: not a base record ({err})") from None
        flags = record.settings["observation"]["flags"]
        accuracy = float(record.final_evaluation["accuracy"])
        model = path.with_name("model.zip")
        out.append(
            BaseTimes(
                BaseKind(record.base),
                flags,
                float(record.gap_px),
                record.seed,
                record.curve.get("episodes_to_reach"),
                record.episodes,
                accuracy,
                accuracy >= record.settings["evaluation"]["target_accuracy"],
                file_sha256(model) if model.is_file() else None,
                record.weights_sha256,
            )
        )
    return out


def learnt_counts(runs: list[PowerRun], bases: list[BaseTimes]) -> tuple[int, int, int]:
    """Of the bases ``runs`` retrain: (learnt their source rule, all, not among ``bases``)."""
    used = {r.base for r in runs if r.base is not None}
    by_sha = {s: b for b in bases for s in (b.sha256, b.weights_sha256) if s is not None}
    learnt = sum(by_sha[s].learnt for s in used if s in by_sha)
    return learnt, len(used), len(used - set(by_sha))


def learnt_text(runs: list[PowerRun], bases: list[BaseTimes]) -> str:
    """``k of n`` bases of ``runs`` learnt their source rule (``m unknown``: a base not among
    ``bases``); "–" for scratch."""
    return _learnt_words(*learnt_counts(runs, bases))


def _learnt_words(learnt: int, used: int, unknown: int) -> str:
    """``learnt_counts`` as ``learnt_text`` words it."""
    if not used:
        return "–"
    return f"{learnt} of {used}" + (f" ({unknown} unknown)" if unknown else "")


def _forgetting(r: PowerRun) -> float:
    f = r.transfer.get("forgetting")
    return np.nan if f is None else float(f)


def _per_kilostep(outcome: str) -> Callable[[PowerRun], float]:
    def rate(r: PowerRun) -> float:
        return 1000.0 * r.transfer["training_outcomes"].get(outcome, 0) / r.budget

    return rate


#: the two-level bootstrap table's rows: (label, value of a run, digits)
METRICS: tuple[tuple[str, Callable[[PowerRun], float], int], ...] = (
    ("jumpstart", lambda r: float(r.transfer["jumpstart"]), 3),
    ("normalised AUC", _auc, 3),
    (
        "transfer ratio",
        lambda r: (
            np.nan if r.transfer["transfer_ratio"] is None else float(r.transfer["transfer_ratio"])
        ),
        2,
    ),
    ("final accuracy", lambda r: float(r.transfer["final_accuracy"]), 3),
    ("share reached 90%", _reached, 2),
    ("share held", _held, 2),
    ("old: share settled", _settled, 2),
    ("source-rule accuracy after", lambda r: float(r.transfer["source_accuracy_after"]), 3),
    ("forgetting (source rule)", _forgetting, 3),
    *((f"{w} per 1,000 training steps", _per_kilostep(o), 2) for o, w in OUTCOMES.items()),
)


#: the regime ablation's columns: (label, value of a run, digits)
ABLATION_METRICS: tuple[tuple[str, Callable[[PowerRun], float], int], ...] = (
    ("normalised AUC", _auc, 3),
    ("final accuracy", lambda r: float(r.transfer["final_accuracy"]), 3),
    *((f"{w} per 1,000 steps", _per_kilostep(o), 2) for o, w in OUTCOMES.items()),
)
