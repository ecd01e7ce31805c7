"""The batched scene's geometry, array by array: extrapolated ado positions, the gap at the ego's
path and the expert's go prediction over many scenes (the collision check's separating-axis
test is compiled with the frame: ``world/frame.py``)."""

from __future__ import annotations

import numpy as np

from intersection_adapt.config import Scenario
from intersection_adapt.world.gaps import Geometry

NOT_ZERO_EPS = 1e-2  # utils.not_zero


def _not_zero(x: np.ndarray) -> np.ndarray:
    """highway-env's ``utils.not_zero``, elementwise."""
    return np.where(np.abs(x) > NOT_ZERO_EPS, x, np.where(x >= 0, NOT_ZERO_EPS, -NOT_ZERO_EPS))


def _extrapolate(y: np.ndarray, v: np.ndarray, a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``world.gaps.extrapolate`` over ``(n, c)`` arrays with a per-scene time ``t`` ``(n, 1)``."""
    negative = a < 0
    t_stop = np.where(negative, -v / np.where(negative, a, -1.0), np.inf)
    tt = np.minimum(t, t_stop)
    return y + v * tt + 0.5 * a * tt**2


def _gap_at_crossing(y: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """``world.gaps.gap_at_crossing`` per scene: ``(n,)``, inf where a side has no car."""
    past = np.where(alive & (y >= 0), y, np.inf).min(axis=1)
    before = np.where(alive & (y < 0), y, -np.inf).max(axis=1)
    gap = past - before
    return np.where(np.isfinite(past) & np.isfinite(before), gap, np.inf)


def predict_go_batch(
    ego_x: np.ndarray,
    y: np.ndarray,
    v: np.ndarray,
    acc: np.ndarray,
    alive: np.ndarray,
    scenario: Scenario,
    g: Geometry,
) -> tuple[np.ndarray, np.ndarray]:
    """``world.gaps.predict_go`` for every scene: (gap the ego would enter [m], fits), ``(n,)``.

    Args:
        ego_x: ego centres [m] ``(n,)``.
        y, v, acc: ado positions [m], speeds [m/s] and accelerations [m/s^2] ``(n, c)``.
        alive: which of the ``c`` slots hold a car ``(n, c)`` bool.
    """
    scene = scenario.scene
    go, margin, frame = (
        scene.ego_go_speed_mps,
        scenario.expert.safety_margin_m,
        1 / scene.simulation_hz,
    )
    t_enter = np.maximum(0.0, (g.entry_x_m - ego_x) / go)
    t_enter = np.ceil(t_enter / frame - 1e-9) * frame
    gap = _gap_at_crossing(_extrapolate(y, v, acc, t_enter[:, None]), alive)
    t_in = np.maximum(0.0, (-g.conflict_x_m - margin - ego_x) / go)
    t_out = np.maximum(0.0, (g.conflict_x_m + margin - ego_x) / go)
    reach = g.conflict_y_m + margin
    left = _extrapolate(y, v, acc, t_in[:, None]) >= reach
    after = _extrapolate(y, v, acc, t_out[:, None]) <= -reach
    return gap, np.all(left | after | ~alive, axis=1)
