"""The claim-by-claim report: load saved results, measure every claim, render REPORT.md.

Reads only saved results (the grid study's ``per_seed.csv``, the crossing study's run folders),
evaluates every claim record of ``analysis/claims.py``, computes the crossing's tables, draws the
figures next to the report and writes ``REPORT.md``; the headline table also goes into the
README between ``<!-- claims:start -->`` and ``<!-- claims:end -->``. Results whose run records
name different commits, a dirty tree or no commit are refused unless ``allow_mixed``; the
report's header names the commit(s) either way.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from intersection_adapt import provenance
from intersection_adapt.analysis import family
from intersection_adapt.analysis.claims import (
    ADAPT_BASES,
    Claim,
    CrossingResults,
    DoseResults,
    Measurement,
    ReportConfig,
    base_episodes_to_reach,
    ci_text,
    evaluate_claims,
    load_crossing,
    load_grid,
    q_error_pairs,
)
from intersection_adapt.analysis.dose import combined_verdict
from intersection_adapt.analysis.stats import bootstrap_ci, iqm
from intersection_adapt.atomic import write_atomic
from intersection_adapt.errors import UsageError, writable_dir
from intersection_adapt.harness.figures import pyplot, save_figure
from intersection_adapt.vocab import BaseKind, Verdict

README_START, README_END = "<!-- claims:start -->", "<!-- claims:end -->"
Q_COLUMNS = ("mse_expert_action", "mse_both", "mse_both_expert_states", "mse_both_random_states")


@dataclass(frozen=True)
class ReportRequest:
    """Where the results are and where the report goes."""

    grid: Path = field(default_factory=lambda: Path("results/grid"))
    intersection: Path = field(default_factory=lambda: Path("results/intersection"))
    out: Path = field(default_factory=lambda: Path("results/REPORT.md"))
    readme: Path | None = None
    allow_mixed: bool = False
    config: ReportConfig = field(default_factory=ReportConfig)
    family: Path = field(default_factory=lambda: Path("results/family"))
    calibration: Path = field(default_factory=lambda: Path("results/calibration"))
    grid_dose: Path = field(default_factory=lambda: Path("results/grid-dose"))
    crossing_dose: Path = field(default_factory=lambda: Path("results/crossing-dose"))


def provenance_line(grid: Path, intersection: Path, allow_mixed: bool, *more: Path) -> str:
    """The report's provenance sentence; refuses mixed results unless ``allow_mixed``.

    Reads the commit of every run record: the grid's ``run.json``, each ``summary.json`` under
    the crossing study and under the folders ``more`` (the family's study), and their
    ``calibration.json``.

    Raises:
        UsageError: several commits, a dirty tree or an unknown commit, without ``allow_mixed``.
    """
    records = [grid / "run.json", *sorted(intersection.rglob("summary.json"))]
    for folder in more:
        records += [*sorted(folder.rglob("summary.json")), folder / "calibration.json"]
        records.append(folder / "run.json")  # the grid's dose-response study
    labels = [provenance.of_file(r) for r in records if r.is_file()]
    if not labels:
        raise UsageError(f"no run records under {grid} or {intersection}: run the studies first")
    problem = provenance.mixture(labels)
    if problem is None:
        return f"Every result comes from commit `{labels[0]}` ({len(labels)} run records).\n"
    if not allow_mixed:
        raise UsageError(
            f"refusing to combine {problem} (rerun from one clean commit, or pass --allow-mixed)"
        )
    return (
        f"**Mixed provenance** (generated with `--allow-mixed`): {problem}. The numbers "
        "below were not all produced by one clean commit.\n"
    )


def claims_table(measured: list[tuple[Claim, Measurement]]) -> str:
    """The headline table: one row per claim."""
    rows = ["| claim | the paper's evidence | our measurement | verdict |", "|---|---|---|---|"]
    rows += [
        f"| {c.words} | {c.evidence} | {m.text} | **{Verdict(m.verdict).phrase}** |"
        for c, m in measured
    ]
    return "\n".join(rows) + "\n"


def crossing_tables(c: CrossingResults, cfg: ReportConfig) -> str:
    """The crossing's adaptation, base and Q-error tables (IQM and bootstrap CIs over seeds)."""
    rng = np.random.default_rng(cfg.rng_seed)

    def cell(values, stat, digits: int) -> str:
        return ci_text(
            bootstrap_ci(np.asarray(values, dtype=float), stat, rng, cfg.resamples), digits
        )

    seeds = c.adapt_seeds()
    lines = [
        f"Seeds: {', '.join(map(str, seeds))}. Budget {c.budget():,} env steps; a run that never "
        "settles counts as the whole budget. IQM and 95% stratified-bootstrap CIs.\n",
        "| base | steps to first 90% | steps to settle >= 90% | episodes to settle | "
        "final accuracy (500 ep.) | normalised AUC | relapses below 90% |",
        "|---|---|---|---|---|---|---|",
    ]
    for b in ADAPT_BASES:
        runs = [c.runs[f"adapt-{b}"][s] for s in seeds]
        episodes = [r["curve"]["episodes_to_settle"] for r in runs]
        episodes = [r["episodes"] if e is None else e for e, r in zip(episodes, runs, strict=True)]
        cells = [
            cell(c.adapt(b, "steps_to_reach"), iqm, 0),
            cell(c.adapt(b, "steps_to_settle"), iqm, 0),
            cell(episodes, iqm, 0),
            cell([r["final_evaluation"]["accuracy"] for r in runs], iqm, 3),
            cell([r["curve"]["normalised_auc"] for r in runs], iqm, 3),
            cell(c.relapses(b, cfg.target_accuracy), np.mean, 1),
        ]
        lines.append(f"| {b} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| base (gap 80) | episodes to first 90% | final accuracy (500 ep.) |",
        "|---|---|---|",
    ]
    for b in BaseKind.trained():
        runs = list(c.runs.get(f"train-{b}", {}).values())
        accuracy = [r["final_evaluation"]["accuracy"] for r in runs]
        lines.append(
            f"| {b} | {cell(base_episodes_to_reach(c, b), iqm, 0)} | {cell(accuracy, iqm, 3)} |"
        )
    lines += [
        "",
        "| base | Q MSE, expert's action | Q MSE, both actions | both, expert states | "
        "both, random states |",
        "|---|---|---|---|---|",
    ]
    for b in BaseKind.trained():
        runs = [c.runs.get(f"qerror-{b}", {}).get(s) for s in seeds]
        runs = [r for r in runs if r is not None]
        lines.append(
            f"| {b} | " + " | ".join(cell([r[k] for r in runs], iqm, 3) for k in Q_COLUMNS) + " |"
        )
    return "\n".join(lines) + "\n"


def crossing_figures(c: CrossingResults, figdir: Path) -> list[str]:
    """Draw the three crossing figures into ``figdir``; their file names."""
    seeds = c.adapt_seeds()
    original = []
    for b, title in ((BaseKind.BC, "supervised"), (BaseKind.DQN, "Q-learning")):
        runs = [r["points"] for r in c.runs.get(f"train-{b}", {}).values()]
        original.append((f"original task (gap 80): {title}", [(b, runs, "episodes")]))
    _curves_figure(original, figdir / "fig_original_task.png", "env steps")
    adapting = [
        (b, [c.runs[f"adapt-{b}"][s]["points"] for s in seeds], "steps") for b in ADAPT_BASES
    ]
    _curves_figure([("adapting to gap 120", adapting)], figdir / "fig_adaptation.png", "env steps")
    xs, ys, kinds = q_error_pairs(c)
    _scatter(xs, ys, kinds, figdir / "fig_qerror_vs_adaptation.png")
    return ["fig_original_task.png", "fig_adaptation.png", "fig_qerror_vs_adaptation.png"]


def replace_between(text: str, start: str, end: str, body: str) -> str:
    """``text`` with the part between the markers ``start`` and ``end`` replaced by ``body``.

    Raises:
        UsageError: a marker is missing or out of order.
    """
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise UsageError(f"the README has no '{start}' ... '{end}' block for the claims table")
    return text[: i + len(start)] + "\n" + body + text[j:]


def build_report(request: ReportRequest) -> list[tuple[Claim, Measurement]]:
    """Measure every claim from the saved results and write the report (and the README block)."""
    origin = provenance_line(
        request.grid,
        request.intersection,
        request.allow_mixed,
        request.family,
        request.calibration,
        request.grid_dose,
        request.crossing_dose,
    )
    if request.out.is_dir():
        raise UsageError(f"--out {request.out} is a folder; name the report file")
    readme = None
    if request.readme is not None:
        if not request.readme.is_file():
            raise UsageError(f"--readme {request.readme} does not exist")
        readme = request.readme.read_text()
    figdir = writable_dir(request.out.parent / "report_figures", "report folder")
    grid, crossing = load_grid(request.grid), load_crossing(request.intersection)
    cfg = request.config
    doses = DoseResults.load(request.grid_dose, request.crossing_dose)
    measured = evaluate_claims(grid, crossing, cfg, doses)
    figures = crossing_figures(crossing, figdir)
    rel = figdir.relative_to(request.out.parent)
    command = crossing.study.get("command", "?")
    if isinstance(command, list):  # records written before commands were kept as typed
        command = " ".join(["python", *command[1:]])
    text = [
        "# Report: does the paper's every claim hold?\n",
        "Generated by `python -m intersection_adapt.report` from saved results only "
        f"(`{request.grid}`, `{request.intersection}`, `{request.family}`, "
        f"`{request.calibration}`, `{request.grid_dose}`, `{request.crossing_dose}`); no number "
        "here is typed by hand. Verdict "
        "rules: a probability of improvement whose 95% CI lies above 0.5 *holds*, below 0.5 "
        "*does not hold*, and across 0.5 is *partly* (these seeds do not resolve it); each "
        "claim's rule is the docstring of its function in `intersection_adapt/analysis/claims.py`"
        "; grid claims read the grid's per-seed results.\n",
        f"Crossing study: `{command}`, wall {crossing.study.get('wall_s', float('nan')) / 60:.0f} "
        "min.\n",
        origin,
        claims_table(measured),
        "## The crossing, in numbers\n",
        crossing_tables(crossing, cfg),
        *(f"![{name}]({rel}/{name})\n" for name in figures),
        "The grid's tables and figures are in `results/grid/` (see docs/grid.md).\n",
        *dose_section(request, doses, figdir, rel),
        *family_section(request, figdir, rel),
    ]
    write_atomic(request.out, "\n".join(text))
    if readme is not None:
        write_atomic(
            request.readme,
            replace_between(readme, README_START, README_END, claims_table(measured)),
        )
    return measured


def dose_section(request: ReportRequest, d: DoseResults, figdir: Path, rel: Path) -> list[str]:
    """The central claim's test: the grid's and the crossing's dose-response tables (each
    study's ``dose.md``), the crossing's ground truth and both figures (nothing for a study
    that has not been analysed)."""
    if d.grid is None and d.crossing is None:
        return []
    out = [
        "## Dose or kind: does a base with more accurate Q-values adapt faster?\n",
        "Verdict rule (docs/dose.md, fixed in advance): within each experiment every cell must "
        "have its within-kind Spearman's 95% BCa CI above 0 (Q errors and costs ranked within "
        "each kind of base); the claim holds only if it holds in both experiments. The pooled "
        "rho is shown and never decides.\n",
    ]
    for name, folder, study in (
        ("Grid", request.grid_dose, d.grid),
        ("Crossing", request.crossing_dose, d.crossing),
    ):
        if study is None:
            out.append(f"### {name}: not analysed\n")
            continue
        out += [f"### {name} (`{folder}`)\n", (folder / "dose.md").read_text()]
        truth = folder / "ground-truth" / "summary.json"
        if truth.is_file():
            out.append(ground_truth_text(json.loads(truth.read_text())))
        for png in sorted(folder.glob("dose_*.png")):
            target = figdir / f"{folder.name}_{png.name}"
            shutil.copyfile(png, target)
            out.append(f"![{png.stem}]({rel}/{target.name})\n")
    verdicts = [s["verdict"] if s else Verdict.INCONCLUSIVE for s in (d.grid, d.crossing)]
    out.append(f"**Central claim, both experiments: {combined_verdict(verdicts)}.**\n")
    return out


def ground_truth_text(g: dict) -> str:
    """One paragraph on the crossing's Monte-Carlo ground truth, from its record."""
    sources = ", ".join(f"{k} {v}" for k, v in g["states_per_source"].items())
    rules = "; ".join(
        f"{gap} px: spread {r['spread']:.2f}, max SE {r['max_se']:.3f} "
        f"({100 * r['max_se_share_of_spread']:.1f}% of the spread), "
        f"{r['pairs_below_share']}/{r['pairs']} pairs below {100 * g['se_share_bar']:g}%, "
        f"roll-outs per pair {r['rollouts_min']}-{r['rollouts_max']}"
        for gap, r in g["per_rule"].items()
    )
    replay = max(v["max_abs_replay_difference"] for v in g["determinism_given_generator"].values())
    return (
        f"Ground truth: Monte-Carlo Q of the expert on {g['states']} states ({sources}), under "
        f"rules {', '.join(f'{x:g}' for x in g['rules_px'])} px; {rules}. Replaying a state "
        f"with its own generator differs by at most {replay:g} (deterministic); the roll-outs "
        "re-seed the traffic.\n"
    )


def family_section(request: ReportRequest, figdir: Path, rel: Path) -> list[str]:
    """The task family: its calibration, the transfer claims per mode and target, the transfer
    metrics and the regime ablation (nothing if the family study has not been run)."""
    f = family.load_family(request.family)
    if not f.runs:
        return []
    cfg = request.config
    out = ["## The task family: transfer where the task needs learning\n"]
    calibration = request.calibration / "calibration.md"
    if calibration.is_file():
        out += [
            "### Calibration (`python -m intersection_adapt.calibrate`)\n",
            calibration.read_text(),
        ]
    commands = "; ".join(
        f"`{st.get('command', '?')}` ({st.get('wall_s', float('nan')) / 60:.0f} min)"
        for st in f.studies
    )
    out += [
        "### Does starting from a base help? (docs/family.md)\n",
        f"{len(f.runs)} runs, made by {commands or 'an unrecorded study'}. Verdict rule, fixed "
        "before the runs: the probability that one base's AUC beats the other's over seeds, with "
        "its 95% bootstrap CI; above 0.5 *holds*, below *does not hold*, across *inconclusive "
        "at these seeds*.\n",
        "| claim | where | our measurement | verdict |\n|---|---|---|---|",
        *(
            f"| {c} | {w} | {m} | **{Verdict(v).phrase}** |"
            for c, w, m, v in family.claims_rows(f, cfg)
        ),
        "",
        "### Transfer metrics (mean [95% bootstrap CI] over seeds)\n",
        family.metrics_table(f, cfg),
    ]
    ablation = family.ablation_table(f, cfg)
    if ablation:
        out += ["### Regime ablation\n", ablation]
    family.curves_figure(f, figdir / "family_curves.png")
    out.append(f"![family curves]({rel}/family_curves.png)\n")
    return out


def _curves_figure(panels, path: Path, xlabel: str) -> None:
    plt = pyplot()

    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    for ax, (title, series) in zip(axes[0], panels, strict=True):
        for label, runs, xkey in series:
            aligned = [r for r in runs if len(r) == len(runs[0])]
            # x: the mean over seeds (episode counts at an evaluation differ a little by seed)
            xs = np.array([[getattr(p, xkey) for p in r] for r in aligned], dtype=float).mean(0)
            acc = np.array([[p.accuracy for p in r] for r in aligned])
            mean = acc.mean(axis=0)
            se = acc.std(axis=0, ddof=1) / np.sqrt(len(acc)) if len(acc) > 1 else 0 * mean
            (line,) = ax.plot(xs, mean, lw=1.5, label=f"{label} (n={len(acc)})")
            lo, hi = np.clip(mean - 1.96 * se, 0, 1), np.clip(mean + 1.96 * se, 0, 1)
            ax.fill_between(xs, lo, hi, alpha=0.2, color=line.get_color(), lw=0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(xlabel if xkey == "steps" else "training episodes")
        ax.set_ylabel("accuracy (safe crossings)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path)


def _scatter(xs, ys, labels, path: Path) -> None:
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(5, 4))
    for lab in sorted(set(labels)):
        m = np.array(labels) == lab
        ax.scatter(np.array(xs)[m], np.array(ys)[m], label=lab)
    ax.set_xscale("log")
    ax.set_xlabel("base Q error: MSE vs Monte-Carlo expert Q (both actions)")
    ax.set_ylabel("env steps to settle at >= 90% (gap 120)")
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, path)
