"""The power study's tables: per cell and kind the two-level bootstrap table, the regime
ablation's (what demonstrations buy, without a verdict), the bases' and the whole section
(``to_markdown``, with the claims' verdicts of ``power.judge``)."""

from __future__ import annotations

import itertools

import numpy as np

from intersection_adapt.analysis.claim_inputs import ReportConfig, ci_text
from intersection_adapt.analysis.family import HEADLINE_REGIME
from intersection_adapt.analysis.power import judge, km_text, where
from intersection_adapt.analysis.power_runs import (
    ABLATION_METRICS,
    EVENTS,
    KINDS,
    METRICS,
    BaseTimes,
    PowerRules,
    PowerRun,
    _learnt_words,
    cell_runs,
    cells,
    contrast_ci,
    cost_text,
    groups,
    learnt_counts,
    learnt_text,
    mean_ci,
    times,
)
from intersection_adapt.analysis.survival import (
    kaplan_meier,
    logrank_p,
)
from intersection_adapt.vocab import BaseKind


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
