"""The report's figures, drawn from the loaded results into the report's figure folder."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from intersection_adapt.analysis import family, power, power_runs
from intersection_adapt.analysis.claim_inputs import ADAPT_BASES, CrossingResults
from intersection_adapt.analysis.claims import q_error_pairs
from intersection_adapt.analysis.report.inputs import Labels, ReportInputs, ReportRequest
from intersection_adapt.records.plotting import pyplot, save_figure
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
    names["power"] = power_figures(list(inputs.power_runs), request.config, figdir)
    return names


#: the power figure's Kaplan-Meier panels: (the transfer record's key, the event's words)
EVENTS = (("steps_to_reach", "reached 90%"), ("steps_to_settle", "settled at 90%"))


def power_figures(runs: list[power_runs.PowerRun], cfg, figdir: Path) -> dict[tuple, str]:
    """One figure per headline cell of the power study: the accuracy curves (mean with the
    two-level bootstrap's 95% band, per kind), then per event the Kaplan-Meier share of runs
    that have had it by t env steps (1 - survival, with the log-log 95% band); each cell's
    file name."""
    plt, out = pyplot(), {}
    for cell in power_runs.cells(runs):
        by = {k: got for k in power_runs.KINDS if (got := power_runs.cell_runs(runs, cell, k))}
        fig, axes = plt.subplots(1, 1 + len(EVENTS), figsize=(15, 4))
        for k, kind_runs in by.items():
            steps, mean, low, high = power_runs.mean_curve(kind_runs, cfg)
            (line,) = axes[0].plot(steps, mean, lw=1.5, label=f"{k} (n={len(kind_runs)})")
            axes[0].fill_between(steps, low, high, alpha=0.2, color=line.get_color(), lw=0)
            for ax, (key, _) in zip(axes[1:], EVENTS, strict=True):
                km = power.kaplan_meier(power_runs.times(kind_runs, key))
                budget = max(r.budget for r in kind_runs)
                xs = np.concatenate([[0.0], km.steps, [budget]])
                share = 1 - np.concatenate([[1.0], km.survival, km.survival[-1:]])
                ax.step(xs, share, where="post", color=line.get_color(), label=f"{k}")
                # no band where the log-log CI is undefined (a survival of 0 or 1)
                edge = np.isin(km.survival, (0.0, 1.0))
                low_, high_ = (np.where(edge, km.survival, b) for b in (km.low, km.high))
                low_, high_ = (np.concatenate([[1.0], b, b[-1:]]) for b in (low_, high_))
                ax.fill_between(
                    xs, 1 - high_, 1 - low_, step="post", alpha=0.15, color=line.get_color(), lw=0
                )
        axes[0].set_title(f"{power.where(cell)}: accuracy (95% two-level band)", fontsize=9)
        axes[0].set_ylabel("accuracy (safe crossings)")
        for ax, (_, words) in zip(axes[1:], EVENTS, strict=True):
            ax.set_title(f"Kaplan-Meier: share of runs that {words}", fontsize=9)
            ax.set_ylabel("share of runs")
        for ax in axes:
            ax.set_xlabel("env steps of retraining")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        flags, source, target = cell
        name = f"power_{flags}_{source:g}-{target:g}.png"
        save_figure(fig, figdir / name)
        out[cell] = name
    return out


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
