"""The report as Markdown: it renders the loaded inputs, the measured records and the figure
names; it computes nothing."""

from __future__ import annotations

import os
from pathlib import Path

from intersection_adapt import provenance
from intersection_adapt.analysis import family, power, power_tables
from intersection_adapt.analysis.claim_inputs import ADAPT_BASES, Measurement, ci_text
from intersection_adapt.analysis.claims import Claim, crossing_total_time
from intersection_adapt.analysis.dose_response import combined_verdict
from intersection_adapt.analysis.report.inputs import (
    GRID_COMMIT,
    ONE_COMMIT,
    ReportInputs,
    ReportRequest,
)
from intersection_adapt.analysis.report.measure import (
    ADAPT_COLUMNS,
    Q_COLUMNS,
    CrossingNumbers,
    Measured,
)
from intersection_adapt.errors import UsageError
from intersection_adapt.vocab import BaseKind, Verdict

README_START, README_END = "<!-- claims:start -->", "<!-- claims:end -->"
#: Digits of each adaptation column (steps and episodes as whole numbers).
ADAPT_DIGITS = dict(zip(ADAPT_COLUMNS, (0, 0, 0, 3, 3, 1), strict=True))


def claims_table(measured: list[tuple[Claim, Measurement]], brief: bool = False) -> str:
    """The headline table: one row per claim (``brief``: the README's, an old reading named
    by its verdict only; REPORT.md gives it in full)."""
    rows = ["| claim | the paper's evidence | our measurement | verdict |", "|---|---|---|---|"]
    rows += [
        f"| {c.words} | {c.evidence} | {(m.brief if brief else None) or m.text} | **{m.phrase}** |"
        for c, m in measured
    ]
    return "\n".join(rows) + "\n"


def crossing_tables(n: CrossingNumbers, inputs: ReportInputs) -> str:
    """The crossing's adaptation, base and Q-error tables."""
    lab = inputs.labels
    t, ep = lab.target_text, lab.final_episodes
    lines = [
        f"Seeds: {', '.join(map(str, n.seeds))}. Budget {n.budget:,} env steps; a run that never "
        "settles counts as the whole budget. IQM and 95% stratified-bootstrap CIs.\n",
        f"| base | steps to first {t} | steps to settle >= {t} | episodes to settle | "
        f"final accuracy ({ep} ep.) | normalised AUC | relapses below {t} |",
        "|---|---|---|---|---|---|---|",
    ]
    for b in ADAPT_BASES:
        cells = [ci_text(n.adapt[b][col], ADAPT_DIGITS[col]) for col in ADAPT_COLUMNS]
        lines.append(f"| {b} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"| base (gap {lab.source_gap_px:g}) | episodes to first {t} | final accuracy ({ep} ep.) |",
        "|---|---|---|",
    ]
    for b in BaseKind.trained():
        cells = [ci_text(n.bases[b]["episodes_to_reach"], 0)]
        cells.append(ci_text(n.bases[b]["final_accuracy"], 3))
        lines.append(f"| {b} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| base | Q MSE, expert's action | Q MSE, both actions | both, expert states | "
        "both, random states |",
        "|---|---|---|---|---|",
    ]
    for b in BaseKind.trained():
        lines.append(
            f"| {b} | " + " | ".join(ci_text(n.q_errors[b][k], 3) for k in Q_COLUMNS) + " |"
        )
    return "\n".join(lines) + "\n"


def dose_section(request: ReportRequest, inputs: ReportInputs, figures: dict, rel: Path):
    """The central claim's test: the grid's and the crossing's dose-response tables (each
    study's ``dose.md``), the crossing's ground truth and both figures (nothing for a study
    that has not been analysed)."""
    d = inputs.doses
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
        out += [f"### {name} (`{folder}`)\n", inputs.dose_md[folder.name]]
        for direction, truth in inputs.ground_truths.get(folder.name, ()):
            label = f"{direction} px. " if direction else ""
            out.append(label + ground_truth_text(truth))
        out += [f"![{alt}]({rel}/{png})\n" for alt, png in figures[folder.name]]
    verdicts = [s["verdict"] if s else Verdict.INCONCLUSIVE for s in (d.grid, d.crossing)]
    if d.grid_interventions is None or d.crossing_interventions is None:
        out.append(f"**Central claim, both experiments: {combined_verdict(verdicts)}.**\n")
    else:
        out.append(
            "**The within-kind test over both experiments (corroboration; the interventions "
            f"decide the central claim): {combined_verdict(verdicts)}.**\n"
        )
    return out + interventions_section(request, inputs, figures, rel)


def interventions_section(
    request: ReportRequest, inputs: ReportInputs, figures: dict, rel: Path
) -> list[str]:
    """Each experiment's interventions on the Q error (``interventions.md``) and its
    dose-response figures, with their own commit; they decide the central claim once both have
    run (docs/dose.md), and until then the observational rule does."""
    got = {
        "grid": (request.grid_interventions, inputs.interventions),
        "crossing": (request.crossing_interventions, inputs.crossing_interventions),
    }
    both = all(v is not None for _, v in got.values())
    out = []
    for name, (folder, found) in got.items():
        if found is None:
            continue
        markdown, commit = found
        other = next(n for n in got if n != name)
        decides = (
            "Both experiments' interventions have run, so they decide the central claim (the "
            "claims table's row), as docs/dose.md states."
            if both
            else f"The {other}'s interventions have not run, so the central claim above stays "
            "decided by the observational rule, as docs/dose.md states."
        )
        origin = section_origin(inputs.origin, commit, name)
        out += [
            f"### Interventions on the Q error: {name} (`{folder}`)\n",
            f"{origin} The rules and predictions were fixed before the runs (docs/dose.md, "
            f'"Interventions on the Q error"). {decides}\n',
            markdown,
            *(f"![{alt}]({rel}/{png})\n" for alt, png in figures.get(folder.name, [])),
        ]
    return out


def section_origin(header: str, commit: str, experiment: str) -> str:
    """Where a section's run records come from, against the report's header: its commit, the
    experiment's commit the header names (``GRID_COMMIT``), or a commit of its own."""
    if header.startswith(ONE_COMMIT.format(commit)):
        return f"From commit `{commit}`, the commit above."
    if experiment == "grid" and GRID_COMMIT.format(commit) in header:
        return f"From commit `{commit}`, the grid's commit above."
    return (
        f"From commit `{commit}` (its own run records, not the commit above: the round's last "
        "issue regenerates every result from one commit)."
    )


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


def family_section(inputs: ReportInputs, measured: Measured, cfg, figures: dict, rel: Path):
    """The task family: its calibration, the transfer claims per mode and target, the transfer
    metrics and the regime ablation (nothing if the family study has not been run)."""
    f = inputs.family
    if not f.runs:
        return []
    out = [
        "## The task family, v1: transfer where the task needs learning\n",
        "**Version 1 of the family (`scenarios/family-v1.toml`), blind to over-caution**: its "
        "rules never fail an ego for waiting, so a policy that waits for a very wide gap passes "
        'every rule at once (docs/family.md, "Patience"). The family is now judged with '
        "patience (`scenarios/family.toml`); its transfer study reruns on it. These runs were "
        "made when this scenario was named `family`.\n",
    ]
    if inputs.calibration_md is not None:
        out += [
            "### Calibration (`python -m intersection_adapt.calibrate`)\n",
            inputs.calibration_md,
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
            for c, w, m, v in measured.family_claims
        ),
        "",
        "### Transfer metrics (mean [95% bootstrap CI] over seeds)\n",
        family.metrics_table(f, cfg),
    ]
    ablation = family.ablation_table(f, cfg)
    if ablation:
        out += ["### Regime ablation\n", ablation]
    out.append(f"![family curves]({rel}/{figures['family']})\n")
    return out


def sources(request: ReportRequest, inputs: ReportInputs) -> list[Path]:
    """Every folder the report read, in the order of its sections: those that exist (the
    power study's three only once it has run)."""
    read = [request.grid, request.intersection, request.family, request.calibration]
    read += [request.grid_dose, request.crossing_dose]
    read += [request.grid_interventions, request.crossing_interventions]
    if inputs.power_runs:
        read += [request.power, request.power_bases, request.power_calibration]
    return [folder for folder in read if folder.is_dir()]


def render(
    request: ReportRequest, inputs: ReportInputs, measured: Measured, figures: dict, rel: Path
) -> str:
    """The whole of REPORT.md."""
    command = inputs.crossing.study.get("command", "?")
    if isinstance(command, list):  # records written before commands were kept as typed
        command = " ".join(["python", *command[1:]])
    wall = inputs.crossing.study.get("wall_s", float("nan")) / 60
    text = [
        "# Report: does the paper's every claim hold?\n",
        "Generated by `python -m intersection_adapt.report` from saved results only "
        f"({', '.join(f'`{folder}`' for folder in sources(request, inputs))}); no number "
        "here is typed by hand. Verdict "
        "rules: a probability of improvement whose 95% CI lies above 0.5 *holds*, below 0.5 "
        "*does not hold*, and across 0.5 is *partly* (these seeds do not resolve it); each "
        "claim's rule is the docstring of its function in `intersection_adapt/analysis/claims.py`"
        "; grid claims read the grid's per-seed results.\n",
        f"Crossing study: `{command}`, wall {wall:.0f} min.\n",
        inputs.origin,
        claims_table(measured.claims),
        "## The crossing, in numbers\n",
        crossing_tables(measured.crossing, inputs),
        crossing_total_time(inputs.crossing, request.config),
        *(f"![{name}]({rel}/{name})\n" for name in figures["crossing"]),
        "The grid's tables and figures are in `results/grid/` (see docs/grid.md).\n",
        *dose_section(request, inputs, figures["dose"], rel),
        *family_section(inputs, measured, request.config, figures, rel),
        *power_section(request, inputs, figures.get("power", {}), rel),
    ]
    return "\n".join(text)


def power_section(request: ReportRequest, inputs: ReportInputs, figures: dict, rel: Path):
    """The patient family's transfer study at power (nothing until it has run): each claim's
    verdict by the rules of docs/family.md, then every cell's times and bootstrap tables, its
    figure and its videos."""
    if not inputs.power_runs:
        return []
    extras = {cell: f"\n![{power.where(cell)}]({rel}/{png})\n" for cell, png in figures.items()}
    videos = inputs.power_videos
    for cell, line in power_video_lines(request, videos).items():
        extras[cell] = extras.get(cell, "") + line
    recorded = (
        f"Each cell's videos (one per kind, with the HUD) show the run of median final accuracy "
        f"of its kind on the first episode of the final evaluation, recorded at commit "
        f"`{provenance.of_record(videos)}` from the runs' models (`{request.power}/videos/`"
        ", `python -m intersection_adapt.record --study`).\n"
        if videos
        else "No videos recorded yet (`python -m intersection_adapt.record --study`).\n"
    )
    calibration = (
        [
            f"### Calibration of the patient family (`{request.power_calibration}`)\n",
            inputs.power_calibration_md,
        ]
        if inputs.power_calibration_md
        else []
    )
    return [
        f"## The patient family at power (`{request.power}`)\n",
        "Issue 22's claims, each by its rule in docs/family.md (\"The transfer study at "
        'power"), written before the runs. Claim 2 and the log-rank tests read steps to '
        "hold (the lower bound at or above 0.85 for the evaluations covering 100k steps, "
        "ending there: an event that does not look past the budget; docs/statistics.md, "
        "rule 1), with the old reading, steps to settle (from the end of the budget), beside "
        'it, labelled "old". Claims 2-4 are one family of 18: each is tested with the '
        "bases as the unit (a permutation of whole bases) and Holm's correction decides "
        "whether its verdict stands (rule 2); the old verdict, by the rules as first "
        "written, is beside each. Times to reach, hold and settle at 90% are "
        "Kaplan-Meier medians with 95% CIs (events / runs; a run that never got there is "
        'censored at its budget; "beyond": past the data); the tables\' CIs are two-level '
        "bootstrap CIs (bases, then retraining seeds within each base). Claim 1 reads the "
        f"bases study's records (`{request.power_bases}`). Each cell's figure: accuracy "
        "curves (mean, two-level 95% band) and the Kaplan-Meier share of runs that reached "
        "and that settled at 90% by each step (log-log 95% band).\n",
        *calibration,
        recorded,
        power_tables.to_markdown(
            list(inputs.power_runs), list(inputs.power_bases), request.config, extras=extras
        ),
    ]


def power_video_lines(request: ReportRequest, videos: dict | None) -> dict[tuple, str]:
    """Per cell, the Markdown line linking its videos and naming the kinds without one (none
    without a manifest)."""
    if not videos:
        return {}
    folder = os.path.relpath(request.power / "videos", request.out.parent)
    by: dict[tuple, list[str]] = {}
    for v in videos["videos"]:
        by.setdefault(_video_cell(v), []).append(
            f"[{v['kind']}]({folder}/{v['video']}) ({v['outcome']}; run `{v['run']}`, final "
            f"{v['final_accuracy']:.3f}, {v['rank']} of {v['runs']}{_filmed_from(v)})"
        )
    for v in videos.get("missing", []):
        by.setdefault(_video_cell(v), []).append(
            f"{v['kind']}: no video (run `{v['run']}`: {v['reason']})"
        )
    return {cell: "\nVideos: " + " · ".join(links) + "\n" for cell, links in by.items()}


def _filmed_from(v: dict) -> str:
    """How a video's model was had, when not from its study's own run folder."""
    if v.get("model_from") != "rerun":
        return ""
    same = "bit for bit" if v["rerun_identical"] else "not bit for bit (another ensemble or host)"
    return f"; filmed from its rerun `{v['rerun']}`, final {v['rerun_final_accuracy']:.3f}, {same}"


def _video_cell(v: dict) -> tuple[str, float, float]:
    return v["flags"], float(v["source_px"]), float(v["target_px"])


def replace_between(text: str, start: str, end: str, body: str) -> str:
    """``text`` with the part between the markers ``start`` and ``end`` replaced by ``body``.

    Raises:
        UsageError: a marker is missing or out of order.
    """
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise UsageError(f"the README has no '{start}' ... '{end}' block for the claims table")
    return text[: i + len(start)] + "\n" + body + text[j:]


def readme_with_claims(readme: str, measured: Measured) -> str:
    """The README with its claims table replaced."""
    table = claims_table(measured.claims, brief=True)
    return replace_between(readme, README_START, README_END, table)
