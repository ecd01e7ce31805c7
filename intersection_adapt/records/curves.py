"""A run's accuracy curve on disk (``curve.csv``) and what it says: first reach, settle, the
Wilson bounds, the stopping-time events, the summary and the drawn figure.

The evaluations that fill a curve while training are ``run/callbacks.py``'s."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from intersection_adapt.errors import UsageError
from intersection_adapt.records.plotting import pyplot, save_figure
from intersection_adapt.records.summaries import read_record

COLUMNS = (
    "steps",
    "episodes",
    "wall_s",
    "accuracy",
    "collision",
    "unsafe",
    "frozen",
    "mean_return",
)

Z_95 = 1.959963984540054  # the standard normal's 97.5% quantile


@dataclass(frozen=True)
class CurvePoint:
    """One evaluation: env steps and episodes trained so far, wall seconds, and the result."""

    steps: int
    episodes: int
    wall_s: float
    accuracy: float
    collision: float
    unsafe: float
    frozen: float
    mean_return: float

    @classmethod
    def of(cls, steps: int, episodes: int, wall_s: float, r: Any) -> CurvePoint:
        """The point of evaluation result ``r`` (its accuracy, collision, unsafe, frozen and
        mean return; ``run.evaluate.EvalResult``)."""
        return cls(
            steps, episodes, wall_s, r.accuracy, r.collision, r.unsafe, r.frozen, r.mean_return
        )


def to_csv(points: list[CurvePoint]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(asdict(p) for p in points)
    return buf.getvalue()


def from_csv(text: str) -> list[CurvePoint]:
    rows = csv.DictReader(io.StringIO(text))
    return [
        CurvePoint(int(r["steps"]), int(r["episodes"]), *(float(r[c]) for c in COLUMNS[2:]))
        for r in rows
    ]


def first_reach(points: list[CurvePoint], threshold: float) -> CurvePoint | None:
    """The first evaluation at or above ``threshold``."""
    return next((p for p in points if p.accuracy >= threshold), None)


def settle(points: list[CurvePoint], threshold: float) -> CurvePoint | None:
    """The evaluation from which every later one stays at or above ``threshold``."""
    found = None
    for p in reversed(points):
        if p.accuracy < threshold:
            break
        found = p
    return found


def wilson(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``k / n`` (95% by default)."""
    if n <= 0:
        return float("nan"), float("nan")
    p = k / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    # exactly 0 at k = 0 and 1 at k = n (the formula leaves a rounding error of ~1e-18 there)
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def lower_bounds(points: list[CurvePoint], episodes: int) -> np.ndarray:
    """The Wilson lower bound of each curve point's accuracy over ``episodes`` episodes."""
    return np.array([wilson(round(p.accuracy * episodes), episodes)[0] for p in points])


def streak_end(points, ok, window: int) -> int | None:
    """Env steps at the first of ``points`` that ends ``window`` consecutive ones whose
    ``ok`` (one flag per point) holds: a stopping time, known from the curve up to it; None
    if there is no such run of points."""
    streak = 0
    for p, good in zip(points, ok, strict=True):
        streak = streak + 1 if good else 0
        if streak >= window:
            return int(p.steps)
    return None


def robust_hold(points: list[CurvePoint], episodes: int, bound: float, window: int) -> int | None:
    """Env steps at the first evaluation ending ``window`` consecutive ones whose Wilson
    lower bounds are at least ``bound`` (docs/statistics.md, rule 1); None if none does."""
    return streak_end(points, lower_bounds(points, episodes) >= bound, window)


def hold_window(points: list[CurvePoint], hold_steps: int) -> int:
    """The evaluations covering ``hold_steps`` env steps at the curve's evaluation interval
    (its first two points' distance), at least 1."""
    if len(points) < 2:
        return 1
    every = points[1].steps - points[0].steps
    return max(1, round(hold_steps / every)) if every > 0 else 1


def summarise(points: list[CurvePoint], threshold: float) -> dict[str, object]:
    """Steps and episodes to first reach and to settle at ``threshold``, final accuracy, AUC."""
    reach, settled = first_reach(points, threshold), settle(points, threshold)
    steps = np.array([p.steps for p in points], dtype=float)
    acc = np.array([p.accuracy for p in points])
    auc = float(np.trapezoid(acc, steps) / steps[-1]) if len(points) > 1 and steps[-1] > 0 else 0.0
    return {
        "threshold": threshold,
        "steps_to_reach": reach.steps if reach else None,
        "episodes_to_reach": reach.episodes if reach else None,
        "steps_to_settle": settled.steps if settled else None,
        "episodes_to_settle": settled.episodes if settled else None,
        "initial_accuracy": points[0].accuracy,
        "final_accuracy": points[-1].accuracy,
        "best_accuracy": float(acc.max()),
        "normalised_auc": auc,
    }


def plot(points: list[CurvePoint], path, title: str, threshold: float) -> None:
    """Accuracy (and collision / unsafe / frozen rates) against env steps, as PNG."""
    plt = pyplot()

    steps = [p.steps for p in points]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, [p.accuracy for p in points], "o-", lw=1.5, ms=3, label="accuracy (safe)")
    for name, style in (("collision", ":"), ("unsafe", "--"), ("frozen", "-.")):
        ax.plot(steps, [getattr(p, name) for p in points], style, lw=1, label=name)
    ax.axhline(threshold, color="0.5", lw=0.8)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("rate over evaluation episodes")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path)


def plot_run(folder: Path, path: Path | None = None) -> Path:
    """Draw a finished run's curve (its ``curve.csv``, titled from its ``summary.json``) to
    ``path`` (default ``folder/curve.png``): figures are drawn on demand, not stored.

    Raises:
        UsageError: no finished run in ``folder``.
    """
    folder = Path(folder)
    try:
        record = read_record(folder / "summary.json")
        points = from_csv((folder / "curve.csv").read_text())
    except (OSError, ValueError, KeyError):
        raise UsageError(f"{folder} holds no finished run (summary.json and curve.csv)") from None
    what = f"adapt from {record['base']}" if "regime" in record else f"{record['base']} base"
    regime = f" ({record['regime']})" if "regime" in record else ""
    title = f"{what}, gap {float(record['gap_px']):g} px{regime}, seed {record['seed']}"
    path = Path(path) if path is not None else folder / "curve.png"
    plot(points, path, title, float(record["curve"]["threshold"]))
    return path
