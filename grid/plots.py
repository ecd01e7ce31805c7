"""Figures of the grid study: Q-values drawn as triangles (the paper's Figure 1) and
accuracy-while-training curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon, Rectangle

from grid.dp import optimal_mask
from grid.world import SIZE, GridWorld, cell_index

_COLOURS = {"green": "#4caf50", "red": "#e53935", "brown": "#8d6e63", "best": "#b3e5fc"}


def _triangles(x: float, y: float) -> list[np.ndarray]:
    """Corners of the up, down, left, right triangles of the unit cell at (x, y), y downward."""
    c = (x + 0.5, y + 0.5)
    tl, tr, bl, br = (x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)
    return [np.array(t) for t in ((tl, tr, c), (bl, br, c), (tl, bl, c), (tr, br, c))]


def draw_q(
    ax: plt.Axes, q: np.ndarray, world: GridWorld, title: str, best_from: np.ndarray
) -> None:
    """Draw one Q-table on ``ax``.

    Args:
        ax: target axes.
        q: Q-values, shape ``(9, 4)``; terminal rows are ignored.
        world: the task (colours of its cells).
        title: axes title.
        best_from: Q-values whose argmax is highlighted (the table itself, or the true Q).
    """
    best = optimal_mask(best_from)
    colour = {cell_index(world.green): "green", cell_index(world.red): "red"}
    for c in range(SIZE * SIZE):
        y, x = divmod(c, SIZE)
        if c in colour:
            ax.add_patch(Rectangle((x, y), 1, 1, color=_COLOURS[colour[c]]))
            continue
        edge = _COLOURS["brown"] if c == world.brown_cell else "0.6"
        for a, tri in enumerate(_triangles(x, y)):
            face = _COLOURS["best"] if best[c, a] else "white"
            ax.add_patch(Polygon(tri, closed=True, facecolor=face, edgecolor="0.6", lw=0.5))
            cx, cy = tri.mean(axis=0)
            ax.text(cx, cy, f"{q[c, a]:.1f}", ha="center", va="center", fontsize=6)
        if c == world.brown_cell:
            ax.add_patch(Rectangle((x, y), 1, 1, fill=False, edgecolor=edge, lw=3))
    ax.set_xlim(0, SIZE)
    ax.set_ylim(SIZE, 0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


def figure_q_tables(
    panels: list[tuple[str, np.ndarray, GridWorld, np.ndarray]], path: Path, cols: int = 4
) -> None:
    """A grid of Q-table panels ``(title, q, world, highlight_from)`` saved as PNG."""
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    for ax, (title, q, world, best_from) in zip(axes.ravel(), panels, strict=False):
        draw_q(ax, q, world, title, best_from)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def figure_curves(
    panels: list[tuple[str, list[tuple[str, np.ndarray]]]], eval_every: int, path: Path
) -> None:
    """Accuracy-vs-episode curves, one panel per title, mean and 1.96 s.e. band over seeds.

    Args:
        panels: ``(title, [(label, curves (seeds, n_evals)), ...])`` per panel.
        eval_every: episodes between evaluations.
        path: PNG path.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.2), squeeze=False)
    for ax, (title, series) in zip(axes[0], panels, strict=True):
        for label, curves in series:
            episodes = np.arange(curves.shape[1]) * eval_every
            mean = curves.mean(axis=0)
            se = curves.std(axis=0, ddof=1) / np.sqrt(len(curves)) if len(curves) > 1 else 0 * mean
            (line,) = ax.plot(episodes, mean, lw=1.0, label=label)
            ax.fill_between(
                episodes,
                mean - 1.96 * se,
                mean + 1.96 * se,
                alpha=0.2,
                lw=0,
                color=line.get_color(),
            )
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("training episodes")
        ax.set_ylabel("task accuracy (greedy policy)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
