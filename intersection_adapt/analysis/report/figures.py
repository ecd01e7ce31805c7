"""The report's figures, drawn from the loaded results into the report's figure folder."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from intersection_adapt.analysis import family
from intersection_adapt.analysis.claims import ADAPT_BASES, CrossingResults, q_error_pairs
from intersection_adapt.analysis.report.inputs import Labels, ReportInputs, ReportRequest
from intersection_adapt.harness.figures import pyplot, save_figure
from intersection_adapt.vocab import BaseKind


def crossing_figures(c: CrossingResults, labels: Labels, figdir: Path) -> list[str]:
    """Draw the three crossing figures into ``figdir``; their file names."""
    seeds = c.adapt_seeds()
    original = []
    for b, title in ((BaseKind.BC, "supervised"), (BaseKind.DQN, "Q-learning")):
        runs = [r["points"] for r in c.runs.get(f"train-{b}", {}).values()]
        where = f"original task (gap {labels.source_gap_px:g}): {title}"
        original.append((where, [(b, runs, "episodes")]))
    curves_figure(original, figdir / "fig_original_task.png", "env steps")
    adapting = [
        (b, [c.runs[f"adapt-{b}"][s]["points"] for s in seeds], "steps") for b in ADAPT_BASES
    ]
    title = f"adapting to gap {labels.target_gap_px:g}"
    curves_figure([(title, adapting)], figdir / "fig_adaptation.png", "env steps")
    xs, ys, kinds = q_error_pairs(c)
    ylabel = f"env steps to settle at >= {labels.target_text} (gap {labels.target_gap_px:g})"
    scatter(xs, ys, kinds, ylabel, figdir / "fig_qerror_vs_adaptation.png")
    return ["fig_original_task.png", "fig_adaptation.png", "fig_qerror_vs_adaptation.png"]


def dose_figures(request: ReportRequest, figdir: Path) -> dict[str, list[tuple[str, str]]]:
    """Copy each dose and intervention study's figures (``dose_*.png``, ``interventions_*.png``)
    next to the report; per study folder, (the figure's own name, the copy's file name)."""
    out: dict[str, list[tuple[str, str]]] = {}
    for folder, pattern in (
        (request.grid_dose, "dose_*.png"),
        (request.crossing_dose, "dose_*.png"),
        (request.grid_interventions, "interventions_*.png"),
        (request.crossing_interventions, "interventions_*.png"),
    ):
        out[folder.name] = []
        for png in sorted(folder.glob(pattern)):
            target = figdir / f"{folder.name}_{png.name}"
            shutil.copyfile(png, target)
            out[folder.name].append((png.stem, target.name))
    return out


def draw(inputs: ReportInputs, request: ReportRequest, figdir: Path) -> dict[str, object]:
    """Every figure of the report; the file names each section links."""
    names: dict[str, object] = {
        "crossing": crossing_figures(inputs.crossing, inputs.labels, figdir),
        "dose": dose_figures(request, figdir),
    }
    if inputs.family.runs:
        family.curves_figure(inputs.family, figdir / "family_curves.png")
        names["family"] = "family_curves.png"
    return names


def curves_figure(panels, path: Path, xlabel: str) -> None:
    """Accuracy curves (mean over seeds with a 95% band) per series, one panel per title."""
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


def scatter(xs, ys, labels, ylabel: str, path: Path) -> None:
    """Base Q error (log scale) against steps to settle, one colour per kind of base."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    for lab in sorted(set(labels)):
        m = np.array(labels) == lab
        ax.scatter(np.array(xs)[m], np.array(ys)[m], label=lab)
    ax.set_xscale("log")
    ax.set_xlabel("base Q error: MSE vs Monte-Carlo expert Q (both actions)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, path)
