"""The transfer study at power (``study --design power``), from its run folders.

Per cell (direction x observation mode, the headline regime) it gives the Kaplan-Meier times
to reach and to settle at the threshold per kind, the log-rank tests, the two-level bootstrap
tables (bases resampled, then retraining seeds within each base; a scratch run is a group of
its own) and the verdicts of issue 22's claims by the rules written in ``docs/family.md``
before the runs (``PowerRules``), and the regime ablation's tables (what demonstrations buy,
in steps and in safety, without a verdict). Claim 1 (BC learns the original task far
faster) reads the bases study's records instead (``load_bases``). A run's cell and its base
come from its record, never from its folder's name: the base is its checkpoint's SHA-256.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import stats

from intersection_adapt.analysis import clustered
from intersection_adapt.analysis.claims import ReportConfig, ci_text, relapse_rate, relapses
from intersection_adapt.analysis.dose_response import verdict as ci_verdict
from intersection_adapt.analysis.family import HEADLINE_REGIME
from intersection_adapt.analysis.survival import (
    KaplanMeier,
    Times,
    kaplan_meier,
    logrank_p,
    total_time_text,
    two_level_bootstrap,
    two_level_means,
)
from intersection_adapt.errors import UsageError
from intersection_adapt.records.curves import (
    Z_95,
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
from intersection_adapt.vocab import BaseKind, Verdict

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
class Judged:
    """One claim in one cell: what was measured, and the verdict by its rule."""

    claim: str
    where: str
    measured: str
    verdict: Verdict
    old: Verdict | None = None  # the verdict by the rule this one replaced (docs/statistics.md)
    # rule 2's base-level test: (side a's groups of runs, side b's, the statistic, the
    # contrast's bootstrap CI); None: no test (too few runs, or claim 1)
    test: tuple | None = field(default=None, repr=False, compare=False)

    def verdict_text(self) -> str:
        """The verdict, bold, with the old one beside it where there is one."""
        old = "" if self.old is None else f" (old: {self.old})"
        return f"**{self.verdict}**{old}"


SETTLES = "Adapting from DQN settles above 90% sooner than from BC"
STABLE = "BC is less stable than DQN (relapses after first reaching 90%)"
BEATS = "A DQN base beats scratch (normalised AUC; our control)"
FAST = "BC learns the original task far faster than Q-learning (episodes to 90%)"


def where(cell: tuple) -> str:
    flags, source, target = cell
    return f"{flags}, {source:g} -> {target:g} px"


def km_text(km: KaplanMeier, scale: float = 1000.0, unit: str = "k") -> str:
    """``median [low, high] (events/runs)``; a bound beyond the data reads "beyond"."""

    def t(x: float | None) -> str:
        return "beyond" if x is None else f"{x / scale:,.0f}{unit}"

    return f"{t(km.median)} [{t(km.median_low)}, {t(km.median_high)}] ({km.events}/{km.runs})"


def settles_sooner(
    runs: list[PowerRun],
    cell: tuple,
    cfg: ReportConfig,
    rules: PowerRules,
    event: str = "steps_to_hold",
) -> Judged | None:
    """Claim 2, by ``event`` (steps to hold, docs/statistics.md rule 1; the old reading:
    steps to settle). Holds: log-rank p < alpha with DQN sooner and the event's share CI
    (dqn - bc) above 0; does not hold: both say BC sooner; else inconclusive. With the
    default event, the old reading's verdict and numbers come beside it."""
    dqn, bc = cell_runs(runs, cell, BaseKind.DQN), cell_runs(runs, cell, BaseKind.BC)
    if not dqn or not bc:
        return None
    shared, words, share_words = EVENTS[event]
    td, tb = times(dqn, event), times(bc, event)
    p, way = logrank_p(td, tb), sooner(td, tb)
    share = contrast_ci(groups(dqn, shared), groups(bc, shared), cfg)
    if p < rules.alpha and way > 0 and share[1] > 0:
        verdict = Verdict.HOLDS
    elif p < rules.alpha and way < 0 and share[2] < 0:
        verdict = Verdict.FAILS
    else:
        verdict = Verdict.INCONCLUSIVE
    text = (
        f"median {words}: dqn {km_text(kaplan_meier(td))}, bc "
        f"{km_text(kaplan_meier(tb))}; log-rank p = {p:.3g}; {share_words} dqn - bc "
        f"{ci_text(share)}"
    )
    if event != "steps_to_hold":
        return Judged(SETTLES, where(cell), text, verdict)
    old = settles_sooner(runs, cell, cfg, rules, "steps_to_settle")
    text += f"; old, from the end of the budget: {old.measured}"
    test = (by_base(dqn), by_base(bc), _logrank_statistic, share)
    return Judged(SETTLES, where(cell), text, verdict, old.verdict, test)


def _logrank_statistic(a: list[PowerRun], b: list[PowerRun]) -> float:
    """The log-rank statistic of steps to hold, side a against side b (0: no events)."""
    ta, tb = times(a, "steps_to_hold"), times(b, "steps_to_hold")
    if not ta.observed.any() and not tb.observed.any():
        return 0.0
    with np.errstate(all="ignore"):
        value = float(stats.logrank(x=ta.censored_data(), y=tb.censored_data()).statistic)
    return 0.0 if np.isnan(value) else value


def by_base(runs: list[PowerRun]) -> list[list[PowerRun]]:
    """The runs as rule 2's units: one group per base, a scratch run a group of its own."""
    out: dict[object, list[PowerRun]] = {}
    for i, r in enumerate(runs):
        out.setdefault(r.base if r.base is not None else (BaseKind.SCRATCH, i), []).append(r)
    return list(out.values())


def less_stable(
    runs: list[PowerRun], cell: tuple, cfg: ReportConfig, rules: PowerRules
) -> Judged | None:
    """Claim 3, by relapses per evaluation of exposure after first reaching the threshold
    (docs/statistics.md, rule 3), bc - dqn: CI above 0 holds, below 0 does not hold;
    otherwise, or fewer than ``min_reached`` runs of a kind with exposure, inconclusive. The
    old reading (relapses per run that reached) beside it, with its verdict."""
    both = {k: cell_runs(runs, cell, k) for k in (BaseKind.BC, BaseKind.DQN)}
    if not all(both.values()):
        return None
    threshold = cfg.target_accuracy
    old_text, old = _relapses_per_run(both, cfg, rules)

    def rate(r: PowerRun) -> float:
        return float(relapse_rate(list(r.points), threshold))

    exposed = {
        k: [r for r in v if relapse_rate(list(r.points), threshold) is not None]
        for k, v in both.items()
    }
    counts = {k: len(v) for k, v in exposed.items()}
    if min(counts.values()) < rules.min_reached:
        text = f"runs exposed after reaching 90%: bc {counts[BaseKind.BC]}, dqn "
        text += f"{counts[BaseKind.DQN]} (too few); old: {old_text}"
        return Judged(STABLE, where(cell), text, Verdict.INCONCLUSIVE, old)
    ci = contrast_ci(groups(exposed[BaseKind.BC], rate), groups(exposed[BaseKind.DQN], rate), cfg)
    bc, dqn = ([rate(r) for r in exposed[k]] for k in (BaseKind.BC, BaseKind.DQN))
    text = (
        f"relapses per evaluation after first reaching 90%: bc {np.mean(bc):.3f} ({len(bc)} "
        f"runs), dqn {np.mean(dqn):.3f} ({len(dqn)}); bc - dqn {ci_text(ci, 3)}; "
        f"old: {old_text}"
    )

    def difference(a: list[PowerRun], b: list[PowerRun]) -> float:
        return float(np.mean([rate(r) for r in a]) - np.mean([rate(r) for r in b]))

    test = (by_base(exposed[BaseKind.BC]), by_base(exposed[BaseKind.DQN]), difference, ci)
    return Judged(STABLE, where(cell), text, ci_verdict(ci), old, test)


def _relapses_per_run(both: dict, cfg: ReportConfig, rules: PowerRules) -> tuple[str, Verdict]:
    """The old claim 3: relapses per run that reached the threshold, bc - dqn (its text
    and verdict)."""
    per_kind = {k: [r for r in v if _reached(r)] for k, v in both.items()}
    counts = {k: len(v) for k, v in per_kind.items()}
    if min(counts.values()) < rules.min_reached:
        text = f"runs that reached 90%: bc {counts[BaseKind.BC]}, dqn {counts[BaseKind.DQN]}"
        return text + " (too few)", Verdict.INCONCLUSIVE

    def relapsed(r: PowerRun) -> float:
        return float(relapses(list(r.points), cfg.target_accuracy))

    ci = contrast_ci(
        groups(per_kind[BaseKind.BC], relapsed), groups(per_kind[BaseKind.DQN], relapsed), cfg
    )
    bc, dqn = ([relapsed(r) for r in per_kind[k]] for k in (BaseKind.BC, BaseKind.DQN))
    text = (
        f"relapses per run that reached 90%: bc {np.mean(bc):.2f} ({len(bc)} runs), dqn "
        f"{np.mean(dqn):.2f} ({len(dqn)}); bc - dqn {ci_text(ci)}"
    )
    return text, ci_verdict(ci)


def beats_scratch(runs: list[PowerRun], cell: tuple, cfg: ReportConfig) -> Judged | None:
    """Claim 4. Normalised AUC, dqn - scratch: CI above 0 holds, below 0 does not hold,
    otherwise inconclusive; the log-rank p of steps to settle against scratch beside it."""
    dqn, bc = cell_runs(runs, cell, BaseKind.DQN), cell_runs(runs, cell, BaseKind.BC)
    scratch = cell_runs(runs, cell, BaseKind.SCRATCH)
    if not dqn or not scratch:
        return None
    ci = contrast_ci(groups(dqn, _auc), groups(scratch, _auc), cfg)
    text = f"AUC dqn - scratch {ci_text(ci)}"
    for event in ("steps_to_hold", "steps_to_settle"):  # the old reading second, labelled
        ts = times(scratch, event)
        label = "" if event == "steps_to_hold" else "old, "
        text += (
            f"; {label}log-rank p of {EVENTS[event][1]}: dqn vs scratch "
            f"{logrank_p(times(dqn, event), ts):.3g}"
        )
        if bc:
            text += f", bc vs scratch {logrank_p(times(bc, event), ts):.3g}"

    def difference(a: list[PowerRun], b: list[PowerRun]) -> float:
        return float(np.mean([_auc(r) for r in a]) - np.mean([_auc(r) for r in b]))

    steps = float(np.median([float(r.transfer["base_env_steps"]) for r in dqn]))
    hold = ("steps_to_hold", "hold")
    text += "; " + total_time_text(steps, times(dqn, hold[0]), times(scratch, hold[0]), hold[1])
    test = (by_base(dqn), by_base(scratch), difference, ci)
    verdict = ci_verdict(ci)
    return Judged(BEATS, where(cell), text, verdict, verdict, test)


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


def learns_far_faster(
    bases: list[BaseTimes], flags: str, source: float, rules: PowerRules
) -> Judged | None:
    """Claim 1, per source rule and mode. Holds: BC's Kaplan-Meier median episodes below a
    ``far``-th of DQN's (a DQN median beyond the data counts as infinite) and the log-rank
    p < alpha; does not hold: BC's median not below DQN's, or p < alpha with DQN sooner;
    otherwise (both medians beyond the data) inconclusive."""
    of = {
        k: [b for b in bases if (b.kind, b.flags, b.source_px) == (k, flags, source)]
        for k in (BaseKind.BC, BaseKind.DQN)
    }
    if not of[BaseKind.BC] or not of[BaseKind.DQN]:
        return None
    t = {
        k: Times.of([b.episodes_to_reach for b in v], [b.episodes for b in v])
        for k, v in of.items()
    }
    km = {k: kaplan_meier(v) for k, v in t.items()}
    p = logrank_p(t[BaseKind.BC], t[BaseKind.DQN])
    inf = float("inf")
    m_bc = inf if km[BaseKind.BC].median is None else km[BaseKind.BC].median
    m_dqn = inf if km[BaseKind.DQN].median is None else km[BaseKind.DQN].median
    if m_bc == inf and m_dqn == inf:
        verdict = Verdict.INCONCLUSIVE
    elif m_bc >= m_dqn or (p < rules.alpha and sooner(t[BaseKind.DQN], t[BaseKind.BC]) > 0):
        verdict = Verdict.FAILS
    elif m_bc < m_dqn / rules.far and p < rules.alpha:
        verdict = Verdict.HOLDS
    else:
        verdict = Verdict.INCONCLUSIVE
    text = (
        f"median episodes to 90%: bc {km_text(km[BaseKind.BC], 1, '')}, dqn "
        f"{km_text(km[BaseKind.DQN], 1, '')}; log-rank p = {p:.3g}"
    )
    return Judged(FAST, f"{flags}, {source:g} px (bases)", text, verdict)


def judge(
    runs: list[PowerRun], bases: list[BaseTimes], cfg: ReportConfig, rules: PowerRules
) -> list[Judged]:
    """Every claim that its data allow: claim 1 per mode and source rule of ``bases``, then
    claims 2-4 per headline cell of ``runs``."""
    out = []
    for flags, source in sorted({(b.flags, b.source_px) for b in bases}):
        out.append(learns_far_faster(bases, flags, source, rules))
    family = []
    for cell in cells(runs):
        family += [
            settles_sooner(runs, cell, cfg, rules),
            less_stable(runs, cell, cfg, rules),
            beats_scratch(runs, cell, cfg),
        ]
    family = [j for j in family if j is not None]
    return [j for j in out if j is not None] + with_bases_as_units(family, rules)


def with_bases_as_units(family: list[Judged], rules: PowerRules) -> list[Judged]:
    """Rule 2 (docs/statistics.md) over one family of claims: each claim's base-level
    permutation p (1 for a claim without a test), Holm's step-down at ``rules.alpha``; a
    "holds" or "does not hold" stands only where Holm rejects, else the claim is
    inconclusive with its reason; every claim's text gains its base-level p, Holm's
    threshold, the smallest p its design can give and its minimum detectable effect."""
    design = rules.permutation
    ps = [
        1.0 if j.test is None else clustered.permutation_p(j.test[0], j.test[1], j.test[2], design)
        for j in family
    ]
    rejected = clustered.holm(ps, rules.alpha)
    first = rules.alpha / max(len(family), 1)
    out = []
    for i, (j, p, reject) in enumerate(zip(family, ps, rejected, strict=True)):
        if j.test is None:
            out.append(j)
            continue
        a, b, _, ci = j.test
        least = clustered.smallest_p(len(a), len(b), design)
        threshold = clustered.holm_threshold(ps, rules.alpha, i)
        se = (ci[2] - ci[1]) / (2 * Z_95)
        effect = clustered.detectable(se, first, rules.power)
        shown = f"{effect:.3g}" if se > 0 else "undefined (no spread)"
        text = (
            f"{j.measured}; bases as the unit ({len(a)} against {len(b)}): p = {p:.3g}, "
            f"Holm's threshold {threshold:.3g}, smallest attainable p {least:.3g}, "
            f"detectable effect {shown}"
        )
        verdict = j.verdict
        if verdict in (Verdict.HOLDS, Verdict.FAILS) and not reject:
            verdict = Verdict.INCONCLUSIVE
        if verdict is Verdict.INCONCLUSIVE and not reject:
            why = "cannot decide at this design" if least > first else "not rejected by Holm"
            text += f" ({why})"
        out.append(replace(j, measured=text, verdict=verdict))
    return out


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


def cell_table(
    runs: list[PowerRun], cell: tuple, cfg: ReportConfig, bases: list[BaseTimes] = ()
) -> str:
    """One cell's Markdown: Kaplan-Meier medians, log-rank p-values and the two-level
    bootstrap table per kind (mean [95% CI]); a metric undefined for every run of a kind
    (scratch's forgetting) reads "–". ``bases``: the kept bases, for the column that flags
    the bases that have not learnt their source rule."""
    by = {k: got for k in KINDS if (got := cell_runs(runs, cell, k))}
    kinds = list(by)
    lines = [
        f"#### {where(cell)}\n",
        "| kind | runs (bases) | bases that learnt their source rule | median steps to reach "
        "90% | median steps to hold | old: median steps to settle |",
        "|---|---:|---:|---|---|---|",
    ]
    for k in kinds:
        n_bases = len({r.base for r in by[k]}) if k != BaseKind.SCRATCH else len(by[k])
        reach = km_text(kaplan_meier(times(by[k], "steps_to_reach")))
        hold = km_text(kaplan_meier(times(by[k], "steps_to_hold")))
        settle = km_text(kaplan_meier(times(by[k], "steps_to_settle")))
        learnt = learnt_text(by[k], bases)
        lines.append(f"| {k} | {len(by[k])} ({n_bases}) | {learnt} | {reach} | {hold} | {settle} |")
    pairs = list(itertools.combinations(kinds, 2))
    if pairs:
        lines += ["", "| log-rank p | steps to hold | old: steps to settle |", "|---|---:|---:|"]
    for a, b in pairs:
        p = [logrank_p(times(by[a], e), times(by[b], e)) for e in EVENTS]
        lines.append(f"| {a} vs {b} | {p[0]:.3g} | {p[1]:.3g} |")
    lines += [
        "",
        "| metric | " + " | ".join(str(k) for k in kinds) + " |",
        "|---|" + "---|" * len(kinds),
    ]
    for label, value, digits in METRICS:
        row = []
        for k in kinds:
            values = groups(by[k], value)
            kept = [g[~np.isnan(g)] for g in values]
            kept = [g for g in kept if len(g)]
            row.append(ci_text(mean_ci(kept, cfg), digits) if kept else "–")
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


#: the regime ablation's columns: (label, value of a run, digits)
ABLATION_METRICS: tuple[tuple[str, Callable[[PowerRun], float], int], ...] = (
    ("normalised AUC", _auc, 3),
    ("final accuracy", lambda r: float(r.transfer["final_accuracy"]), 3),
    *((f"{w} per 1,000 steps", _per_kilostep(o), 2) for o, w in OUTCOMES.items()),
)
#: the regime every ablation regime is contrasted with: no demonstrations at all
NO_DEMONSTRATIONS = "policy"


def ablation_cells(runs: list[PowerRun]) -> list[tuple[tuple, str]]:
    """The (cell, kind) pairs run under a regime other than the headline's, sorted."""
    return sorted(
        {
            ((r.flags, r.source_px, r.target_px), str(r.kind))
            for r in runs
            if r.regime != HEADLINE_REGIME
        }
    )


def ablation_runs(runs: list[PowerRun], cell: tuple, kind: str) -> dict[str, list[PowerRun]]:
    """Per regime, the runs of one ablation cell and kind. The headline regime's runs are cut
    to the first retraining seeds of each base, as many as the ablation regimes have per base,
    so that every regime has the same bases x seeds."""
    regimes = sorted({r.regime for r in runs if (r.flags, r.source_px, r.target_px) == cell})
    out = {g: cell_runs(runs, cell, kind, g) for g in regimes}
    others = [g for g in out if g != HEADLINE_REGIME and out[g]]
    if HEADLINE_REGIME in out and others:
        per_base = max(len(v) for g in others for v in _by_base(out[g]).values())
        out[HEADLINE_REGIME] = [
            r for v in _by_base(out[HEADLINE_REGIME]).values() for r in v[:per_base]
        ]
    return {g: v for g, v in out.items() if v}


def _by_base(runs: list[PowerRun]) -> dict[object, list[PowerRun]]:
    by: dict[object, list[PowerRun]] = {}
    for r in sorted(runs, key=lambda r: (r.base or "", r.seed)):
        by.setdefault(r.base, []).append(r)
    return by


def ablation_table(runs: list[PowerRun], cell: tuple, kind: str, cfg: ReportConfig) -> str:
    """One ablation cell and kind: per regime, the median steps to settle (Kaplan-Meier) and
    the two-level bootstrap means of ``ABLATION_METRICS``; then each regime minus ``policy``
    (what its demonstrations buy), with the log-rank p of steps to settle against it."""
    by = ablation_runs(runs, cell, kind)
    labels = [label for label, _, _ in ABLATION_METRICS]
    lines = [
        f"#### Regime ablation: {where(cell)}, {kind}\n",
        "| regime | runs (bases) | median steps to settle | " + " | ".join(labels) + " |",
        "|---|---:|---|" + "---|" * len(labels),
    ]
    for g, got in by.items():
        values = [ci_text(mean_ci(groups(got, f), cfg), d) for _, f, d in ABLATION_METRICS]
        settle = km_text(kaplan_meier(times(got, "steps_to_settle")))
        n_bases = len({r.base for r in got})
        lines.append(f"| {g} | {len(got)} ({n_bases}) | {settle} | " + " | ".join(values) + " |")
    base = by.get(NO_DEMONSTRATIONS)
    for g, got in by.items():
        if base is None or g == NO_DEMONSTRATIONS:
            continue
        diffs = [
            ci_text(contrast_ci(groups(got, f), groups(base, f), cfg), d)
            for _, f, d in ABLATION_METRICS
        ]
        p = logrank_p(times(got, "steps_to_settle"), times(base, "steps_to_settle"))
        lines.append(
            f"| {g} - {NO_DEMONSTRATIONS} | – | log-rank p = {p:.3g} | " + " | ".join(diffs) + " |"
        )
    return "\n".join(lines) + "\n"


def to_markdown(
    runs: list[PowerRun],
    bases: list[BaseTimes],
    cfg: ReportConfig,
    rules: PowerRules | None = None,
    extras: dict[tuple, str] | None = None,
) -> str:
    """The power study's report section: the verdicts, then every headline cell's tables,
    each followed by its ``extras`` (Markdown: the cell's figure and videos), then the regime
    ablation's tables."""
    judged = judge(runs, bases, cfg, rules or PowerRules())
    lines = ["| claim | where | measured | verdict |", "|---|---|---|---|"]
    lines += [f"| {j.claim} | {j.where} | {j.measured} | {j.verdict_text()} |" for j in judged]
    flagged = unlearnt_text(runs, bases)
    tables = [bases_table(bases)] if bases else []
    tables += [cell_table(runs, c, cfg, bases) + (extras or {}).get(c, "") for c in cells(runs)]
    tables += [ablation_table(runs, c, k, cfg) for c, k in ablation_cells(runs)]
    head = cost_text(runs) + "\n\n" + "\n".join(lines) + "\n\n"
    return head + (flagged + "\n\n" if flagged else "") + "\n".join(tables)


def bases_table(bases: list[BaseTimes]) -> str:
    """Every base by kind, mode and source rule: its final accuracy on its own rule per seed
    (``*``: not learnt) and how many learnt it."""
    lines = [
        "#### The bases (final accuracy on the source rule per seed; * not learnt)\n",
        "| kind | mode | source rule | accuracy per seed | learnt |",
        "|---|---|---:|---|---:|",
    ]
    for kind, flags, source in sorted({(b.kind, b.flags, b.source_px) for b in bases}):
        of = sorted(
            (b for b in bases if (b.kind, b.flags, b.source_px) == (kind, flags, source)),
            key=lambda b: b.seed,
        )
        values = " / ".join(f"{b.accuracy:.3f}" + ("" if b.learnt else "*") for b in of)
        learnt = sum(b.learnt for b in of)
        lines.append(f"| {kind} | {flags} | {source:g} px | {values} | {learnt} of {len(of)} |")
    return "\n".join(lines) + "\n"


def unlearnt_text(runs: list[PowerRun], bases: list[BaseTimes]) -> str:
    """One paragraph naming every cell (any regime) and kind whose retrained bases have not
    all learnt their source rule ("" if there is none): their verdicts and tables compare
    bases that had not learnt it."""
    found = []
    for cell in sorted({(r.flags, r.source_px, r.target_px) for r in runs}):
        of = [r for r in runs if (r.flags, r.source_px, r.target_px) == cell]
        parts = []
        for k in (BaseKind.DQN, BaseKind.BC):
            kind = [r for r in of if r.kind == k]
            counts = learnt_counts(kind, bases)
            if counts[0] < counts[1]:
                parts.append(f"{k} {_learnt_words(*counts)}")
        if parts:
            found.append(f"{where(cell)}: " + ", ".join(parts))
    if not found:
        return ""
    return (
        "**Flagged: bases that had not learnt their source rule** (their final evaluation on "
        "it, held-out episodes, below the threshold; `learnt` in `bases.csv`). These cells "
        "retrain such bases, so in every regime their tables and verdicts compare bases that "
        "had not learnt their rule: " + "; ".join(found) + "."
    )
