"""The batched scene's geometry, array by array: extrapolated ado positions, the gap at the ego's
path, the expert's go prediction over many scenes, and the separating-axis overlap test of the
collision check."""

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


def _interval_distance(min_a, max_a, min_b, max_b) -> np.ndarray:
    """``utils.interval_distance``: negative where the intervals overlap."""
    return np.where(min_a < min_b, min_b - max_a, min_a - max_b)


def _sat(a: np.ndarray, b: np.ndarray, disp_a: np.ndarray, disp_b: np.ndarray):
    """``utils.are_polygons_intersecting`` for ``m`` pairs of ``(m, 5, 2)`` polygons.

    Returns (intersecting, will intersect, translation ``(m, 2)``). All 8 edge normals (those of
    ``a``, then of ``b``) are tested at once: highway-env's loop stops early only once both
    answers are False, when its translation is discarded, so the results are the same; the
    translation is along the first normal with the smallest ``|distance|``, as its strict ``<``.
    """
    p1 = np.concatenate([a[:, :4], b[:, :4]], axis=1)
    p2 = np.concatenate([a[:, 1:], b[:, 1:]], axis=1)
    normal = np.stack([-p2[..., 1] + p1[..., 1], p2[..., 0] - p1[..., 0]], axis=2)  # (m, 8, 2)
    normal = normal / np.sqrt((normal * normal).sum(axis=2, keepdims=True))
    proj_a = a[:, None, :, 0] * normal[..., 0:1] + a[:, None, :, 1] * normal[..., 1:2]
    proj_b = b[:, None, :, 0] * normal[..., 0:1] + b[:, None, :, 1] * normal[..., 1:2]
    min_a, max_a = proj_a.min(axis=2), proj_a.max(axis=2)
    min_b, max_b = proj_b.min(axis=2), proj_b.max(axis=2)
    intersecting = ~(_interval_distance(min_a, max_a, min_b, max_b) > 0).any(axis=1)
    rel = disp_a - disp_b
    vp = normal[..., 0] * rel[:, None, 0] + normal[..., 1] * rel[:, None, 1]
    min_a = np.where(vp < 0, min_a + vp, min_a)
    max_a = np.where(vp < 0, max_a, max_a + vp)
    distance = _interval_distance(min_a, max_a, min_b, max_b)
    will = ~(distance > 0).any(axis=1)
    best = np.argmin(np.abs(distance), axis=1)
    rows = np.arange(a.shape[0])
    axis = normal[rows, best]
    center = a[:, :-1].mean(axis=1) - b[:, :-1].mean(axis=1)
    sign = np.where((center * axis).sum(axis=1) > 0, 1.0, -1.0)[:, None]
    return intersecting, will, np.abs(distance[rows, best])[:, None] * (sign * axis)
