"""The task family's transfer study, from its saved run folders: claims, tables and figures.

Reads ``results/family/FLAGS/gapG/REGIME/seedS/BASE/summary.json`` (``studies/``,
``--design transfer``) and each run's ``curve.csv``. Per observation mode and target rule the
report states, with a bootstrap CI over seeds, whether starting from a base adapts faster than
a fresh network and whether the DQN base adapts faster than the BC one; "faster" is a larger
``transfer.auc`` (the normalised area under the target-rule accuracy curve, the one metric
defined for every run, settled or not). The paper's own crossing claims are read per mode
and target too: the BC base first reaches 90% sooner, the DQN base settles at 90% sooner
(``steps_to_reach``, and ``steps_to_hold``: the Wilson bound held for 3 evaluations, a
stopping time, docs/statistics.md rule 1, with the old ``steps_to_settle`` beside it; a run
that never got there ranks behind every run that did). Verdict rule (stated before any
number, as for every claim): the probability of improvement P(X better than Y) over seeds,
with its 95% percentile-bootstrap CI; above 0.5 *holds*, below 0.5 *does not hold*, across
0.5 *inconclusive at these seeds*.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from intersection_adapt import provenance
from intersection_adapt.analysis.claim_inputs import ReportConfig, ci_text, verdict_from_p
from intersection_adapt.analysis.stats import bootstrap_ci, prob_improvement_ci
from intersection_adapt.records.curves import CurvePoint, from_csv, robust_hold
from intersection_adapt.records.plotting import pyplot, save_figure
from intersection_adapt.records.summaries import RunKey, read_record
from intersection_adapt.vocab import BaseKind

HEADLINE_REGIME = "policy+expert"


@dataclass(frozen=True)
class FamilyRun:
    """One adaptation run of the transfer study."""

    flags: str
    gap: float
    regime: str
    seed: int
    base: str
    transfer: dict
    points: tuple[CurvePoint, ...]
    provenance: str


@dataclass(frozen=True)
class FamilyResults:
    """The runs, and the records of the study invocations that made them (``study*.json``)."""

    runs: tuple[FamilyRun, ...]
    studies: tuple[dict, ...] = ()

    def cell(self, flags: str, gap: float, regime: str, base: str) -> list[FamilyRun]:
        return sorted(
            (
                r
                for r in self.runs
                if (r.flags, r.gap, r.regime, r.base) == (flags, gap, regime, base)
            ),
            key=lambda r: r.seed,
        )

    def values(self, flags: str, gap: float, regime: str, base: str, key: str) -> np.ndarray:
        """``transfer[key]`` per seed (NaN where null)."""
        cell = self.cell(flags, gap, regime, base)
        return np.array([np.nan if r.transfer[key] is None else r.transfer[key] for r in cell])

    def cells(self, regime: str = HEADLINE_REGIME) -> list[tuple[str, float]]:
        """The (mode, target) pairs run under ``regime``, in the study's order."""
        return sorted({(r.flags, r.gap) for r in self.runs if r.regime == regime})

    def bases(self, regime: str = HEADLINE_REGIME) -> list[str]:
        order = list(BaseKind)
        return sorted({r.base for r in self.runs if r.regime == regime}, key=order.index)


def load_family(root: Path, hold_evaluations: int = ReportConfig.hold_evaluations) -> FamilyResults:
    """Every finished run under ``root`` (a folder without ``summary.json`` is skipped), each
    run's ``steps_to_hold`` (docs/statistics.md, rule 1: the Wilson lower bound at its
    ``settle_lower_bound`` for ``hold_evaluations`` evaluations running) computed from its
    curve with its own evaluation's episodes."""
    runs = []
    for summary in sorted(root.glob("*/gap*/*/seed*/*/summary.json")):
        folder = summary.parent
        data = read_record(summary)
        key = RunKey.of(data)  # the cell comes from the record, not from the folder's name
        points = tuple(from_csv((folder / "curve.csv").read_text()))
        ev = data["settings"]["evaluation"]
        bound, episodes = float(ev["settle_lower_bound"]), int(ev["curve_episodes"])
        held = robust_hold(list(points), episodes, bound, hold_evaluations)
        runs.append(
            FamilyRun(
                key.flags,
                key.gap_px,
                key.regime,
                key.seed,
                key.base,
                {**data["transfer"], "steps_to_hold": held},
                points,
                provenance.of_file(summary),
            )
        )
    studies = [json.loads(p.read_text()) for p in sorted(root.glob("study*.json"))]
    unique = {json.dumps(s, sort_keys=True): s for s in studies}  # a copy kept beside the last
    return FamilyResults(tuple(runs), tuple(unique.values()))


def censored_steps(f: FamilyResults, flags, gap, regime, base, key: str) -> np.ndarray:
    """``transfer[key]`` (steps to reach or to settle) per seed, a run that never got there
    counted as one evaluation past its budget (so it ranks behind every run that did)."""
    cell = f.cell(flags, gap, regime, base)
    out = []
    for r in cell:
        value = r.transfer[key]
        budget = r.points[-1].steps
        out.append(budget + (budget - r.points[-2].steps) if value is None else value)
    return np.array(out, dtype=float)


def compare(
    f: FamilyResults,
    flags: str,
    gap: float,
    x: str,
    y: str,
    cfg: ReportConfig,
    regime: str,
    key: str = "auc",
) -> tuple[str, str]:
    """(text, verdict) of "base ``x`` beats base ``y``" on ``key``: a larger ``auc``, or fewer
    ``steps_to_reach`` / ``steps_to_settle`` (never reached: past the budget)."""
    if not f.cell(flags, gap, regime, x) or not f.cell(flags, gap, regime, y):
        return "not run", "not run"
    rng = np.random.default_rng(cfg.rng_seed)
    if key == "auc":
        a, b = f.values(flags, gap, regime, x, key), f.values(flags, gap, regime, y, key)
        p = prob_improvement_ci(a, b, rng, cfg.resamples)
        text = f"AUC {x} {np.mean(a):.2f} vs {y} {np.mean(b):.2f}"
    else:
        a = censored_steps(f, flags, gap, regime, x, key)
        b = censored_steps(f, flags, gap, regime, y, key)
        p = prob_improvement_ci(-a, -b, rng, cfg.resamples)
        got = []
        for name in (x, y):
            done = f.values(flags, gap, regime, name, key)
            done = done[~np.isnan(done)]
            n = len(f.cell(flags, gap, regime, name))
            median = f" (median {np.median(done) / 1000:.0f}k)" if len(done) else ""
            got.append(f"{name} {len(done)}/{n}{median}")
        text = f"{key.replace('_', ' ')}: {', '.join(got)}"
    text += f" over {len(a)} / {len(b)} seeds; P({x} better) = {ci_text(p)}"
    return text, verdict_from_p(p, cfg.p_threshold)


CLAIMS = (
    (
        "Starting from the DQN base adapts faster than from scratch (AUC)",
        BaseKind.DQN,
        BaseKind.SCRATCH,
        "auc",
    ),
    (
        "Starting from the BC base adapts faster than from scratch (AUC)",
        BaseKind.BC,
        BaseKind.SCRATCH,
        "auc",
    ),
    ("The DQN base adapts faster than the BC base (AUC)", BaseKind.DQN, BaseKind.BC, "auc"),
    (
        "The BC base first reaches 90% sooner than the DQN base (the paper: BC learns faster)",
        BaseKind.BC,
        BaseKind.DQN,
        "steps_to_reach",
    ),
    (
        "The DQN base holds at 90% sooner than the BC base (the paper: DQN settles sooner)",
        BaseKind.DQN,
        BaseKind.BC,
        "steps_to_hold",
    ),
)
#: a claim's key -> the old reading shown beside it (docs/statistics.md, rule 1)
OLD_READING = {"steps_to_hold": "steps_to_settle"}


def claims_rows(f: FamilyResults, cfg: ReportConfig) -> list[tuple[str, str, str, str]]:
    """(claim, where, measured, verdict) per claim, mode and target."""
    rows = []
    for title, x, y, key in CLAIMS:
        for flags, gap in f.cells():
            text, verdict = compare(f, flags, gap, x, y, cfg, HEADLINE_REGIME, key)
            if key in OLD_READING and verdict != "not run":
                old, was = compare(f, flags, gap, x, y, cfg, HEADLINE_REGIME, OLD_READING[key])
                text += f"; old, from the budget's end: {old} -> {was}"
            rows.append((title, f"{flags}, 80 -> {gap:g} px", text, verdict))
    return rows


METRICS = (
    ("jumpstart", "jumpstart", 2),
    ("auc", "AUC", 2),
    ("transfer_ratio", "transfer ratio", 2),
    ("final_accuracy", "final accuracy", 3),
    ("forgetting", "forgetting (80 rule)", 2),
)


def _mean_ci(x: np.ndarray, cfg: ReportConfig, digits: int) -> str:
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return "-"
    if len(x) == 1:
        return f"{x[0]:.{digits}f}"
    t = bootstrap_ci(x, np.mean, np.random.default_rng(cfg.rng_seed), cfg.resamples)
    return ci_text(t, digits)


def _steps(x: np.ndarray) -> str:
    done = x[~np.isnan(x)]
    if len(done) == 0:
        return f"0/{len(x)}"
    return f"{len(done)}/{len(x)}, median {np.median(done) / 1000:.0f}k"


def _outcomes(cell: list[FamilyRun], kind: str) -> np.ndarray:
    """Per run of ``cell``: its training episodes that ended in ``kind`` (e.g. collision)."""
    return np.array([r.transfer["training_outcomes"][kind] for r in cell])


def metrics_table(f: FamilyResults, cfg: ReportConfig, regime: str = HEADLINE_REGIME) -> str:
    """One row per (mode, target, base): the transfer metrics, mean [95% CI] over seeds."""
    head = (
        "| mode, target | base | seeds | jumpstart | AUC | transfer ratio | reached 90% "
        "| settled 90% | final accuracy | collisions / unsafe while learning | forgetting |\n"
        "|---|---|---:|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for flags, gap in f.cells(regime):
        for base in BaseKind:
            cell = f.cell(flags, gap, regime, base)
            if not cell:
                continue
            v = {k: f.values(flags, gap, regime, base, k) for k, _, _ in METRICS}
            reach = f.values(flags, gap, regime, base, "steps_to_reach")
            settle = f.values(flags, gap, regime, base, "steps_to_settle")
            hits, unsafe = _outcomes(cell, "collision"), _outcomes(cell, "unsafe")
            cells = [_mean_ci(v[k], cfg, d) for k, _, d in METRICS]
            lines.append(
                f"| {flags}, {gap:g} px | {base} | {len(cell)} | {cells[0]} | {cells[1]} | "
                f"{cells[2]} | {_steps(reach)} | {_steps(settle)} | {cells[3]} | "
                f"{hits.mean():.0f} / {unsafe.mean():.0f} | {cells[4]} |"
            )
    return head + "\n".join(lines) + "\n"


def ablation_table(f: FamilyResults, cfg: ReportConfig) -> str:
    """The regime ablation: every non-headline regime, with the headline's for comparison."""
    regimes = sorted({r.regime for r in f.runs if r.regime != HEADLINE_REGIME})
    if not regimes:
        return ""
    cells = sorted({(r.flags, r.gap) for r in f.runs if r.regime in regimes})
    head = (
        "| mode, target | base | regime | seeds | AUC | settled 90% | final accuracy "
        "| collisions while learning |\n|---|---|---|---:|---|---|---|---:|\n"
    )
    lines = []
    for flags, gap in cells:
        for base in BaseKind.trained():
            for regime in (HEADLINE_REGIME, *regimes):
                cell = f.cell(flags, gap, regime, base)
                if not cell:
                    continue
                auc = f.values(flags, gap, regime, base, "auc")
                final = f.values(flags, gap, regime, base, "final_accuracy")
                settle = f.values(flags, gap, regime, base, "steps_to_settle")
                hits = _outcomes(cell, "collision").mean()
                lines.append(
                    f"| {flags}, {gap:g} px | {base} | {regime} | {len(cell)} | "
                    f"{_mean_ci(auc, cfg, 2)} | {_steps(settle)} | {_mean_ci(final, cfg, 3)} | "
                    f"{hits:.0f} |"
                )
    return head + "\n".join(lines) + "\n"


def curves_figure(f: FamilyResults, path: Path) -> None:
    """Mean target-rule accuracy against env steps, per base, one panel per (mode, target)."""
    plt = pyplot()

    keys = f.cells()
    fig, axes = plt.subplots(1, len(keys), figsize=(4.5 * len(keys), 3.6), squeeze=False)
    for ax, (flags, gap) in zip(axes[0], keys, strict=True):
        for base in f.bases():
            runs = [r.points for r in f.cell(flags, gap, HEADLINE_REGIME, base)]
            runs = [r for r in runs if len(r) == len(runs[0])]
            if not runs:
                continue
            xs = np.array([p.steps for p in runs[0]]) / 1000
            acc = np.array([[p.accuracy for p in r] for r in runs])
            mean = acc.mean(axis=0)
            se = acc.std(axis=0, ddof=1) / np.sqrt(len(acc)) if len(acc) > 1 else 0 * mean
            (line,) = ax.plot(xs, mean, lw=1.5, label=f"{base} (n={len(acc)})")
            ax.fill_between(
                xs,
                np.clip(mean - 1.96 * se, 0, 1),
                np.clip(mean + 1.96 * se, 0, 1),
                alpha=0.2,
                color=line.get_color(),
                lw=0,
            )
        ax.axhline(0.9, color="0.5", lw=0.8)
        ax.set_title(f"{flags} flags, 80 -> {gap:g} px", fontsize=9)
        ax.set_xlabel("env steps of retraining [thousands]")
        ax.set_ylabel("accuracy under the target rule")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, path)
