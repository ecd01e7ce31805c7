"""The transfer study at power (``study --design power``): the verdicts of issue 22's claims.

Per cell (direction x observation mode, the headline regime), the claims judged by the rules
written before the runs (``power_runs.PowerRules``; docs/statistics.md): the Kaplan-Meier
times to reach, settle and hold, the log-rank tests, the two-level bootstrap contrasts (bases
resampled, then retraining seeds within each base; a scratch run is a group of its own), and
the family of claims again with the bases as the unit (``with_bases_as_units``). Claim 1 (BC
learns the original task far faster) reads the bases study's records. The runs and their
measures are ``power_runs.py``'s, the tables ``power_tables.py``'s; a run's cell and its base
come from its record, never from its folder's name: the base is its checkpoint's SHA-256.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats

from intersection_adapt.analysis import clustered
from intersection_adapt.analysis.claim_inputs import ReportConfig, ci_text, relapse_rate, relapses
from intersection_adapt.analysis.dose_response import verdict as ci_verdict
from intersection_adapt.analysis.power_runs import (
    EVENTS,
    BaseTimes,
    PowerRules,
    PowerRun,
    _auc,
    _reached,
    cell_runs,
    cells,
    contrast_ci,
    groups,
    sooner,
    times,
)
from intersection_adapt.analysis.survival import (
    KaplanMeier,
    Times,
    kaplan_meier,
    logrank_p,
    total_time_text,
)
from intersection_adapt.records.curves import (
    Z_95,
)
from intersection_adapt.vocab import BaseKind, Verdict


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
