"""One simulation frame of every scene, compiled: ``BatchedCrossing._frame`` before the traffic.

For each scene, in highway-env's order (``world/batched.py``'s docstring): the ego's speed at a
policy step's first frame; every ado car's IDM acceleration from the frame's start; the
kinematic step with pending impacts; then the ego against each ado car near it (the
separating-axis test with displacements), impacts applied in highway-env's list order. The
arithmetic is the numpy frame's, operation for operation, with no fast-math: the same sums in
the same order, ``hypot`` and ``sqrt``, and the IDM exponent's ``pow`` left to numpy (numba's
``pow`` differs from numpy's in the last bit for about 5% of inputs here). A hash of every
output of 64 scenes of two scenarios over 1,500 random steps matches the numpy frame's
(92bf13f); ``tests/world/test_batched.py`` holds the scene to highway-env within 1e-9 and
``tests/world/test_frame.py`` the pieces. Arrays are updated in place.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

#: the entries of the constants array every kernel reads (``BatchedCrossing._frame_constants``):
#: IDM's acceleration bound, ``not_zero``'s eps, the lane's start [m], jam distance
#: [m], time headway [s], ``2 sqrt(a b)``, target speed [m/s] and comfort acceleration, the
#: ado heading's cosine and sine, the frame [s], the conflict zone's half-length [m], a car's
#: diagonal, half-length and half-width [m]
(
    C_ACC_MAX,
    C_EPS,
    C_LANE_START,
    C_JAM,
    C_TIME_WANTED,
    C_ROOT_AB2,
    C_TARGET,
    C_COMFORT,
    C_COS,
    C_SIN,
    C_DT,
    C_CONFLICT_Y,
    C_DIAGONAL,
    C_HALF_L,
    C_HALF_W,
) = range(15)


@nb.njit(cache=True)
def _not_zero(x: float, eps: float) -> float:
    """highway-env's ``utils.not_zero``."""
    if abs(x) > eps:
        return x
    return eps if x >= 0 else -eps


@nb.njit(cache=True)
def _idm_row(i, y, v, leader, powered, consts, out) -> None:
    """Scene ``i``'s IDM accelerations ``(c,)`` into ``out``, with ``powered`` numpy's
    ``(max(v, 0) / target) ** delta`` (numpy's ``pow`` is not numba's: it is computed there)."""
    acc_max, eps, lane_start = consts[C_ACC_MAX], consts[C_EPS], consts[C_LANE_START]
    dist_wanted, time_wanted, root_ab2 = consts[C_JAM], consts[C_TIME_WANTED], consts[C_ROOT_AB2]
    comfort = consts[C_COMFORT]
    cos_a, sin_a = consts[C_COS], consts[C_SIN]
    for j in range(y.shape[1]):
        vj = v[i, j]
        free = comfort * (1 - powered[i, j])
        lead = leader[i, j]
        front = lead >= 0
        lead = lead if front else 0
        d = (y[i, lead] - lane_start) - (y[i, j] - lane_start)
        vf = v[i, lead]
        dv = (vj * cos_a - vf * cos_a) * cos_a + (vj * sin_a - vf * sin_a) * sin_a
        d_star = dist_wanted + vj * time_wanted + vj * dv / root_ab2
        r = d_star / _not_zero(d, eps)
        a = free - comfort * (r * r) if front else free
        out[j] = -acc_max if a < -acc_max else (acc_max if a > acc_max else a)


@nb.njit(cache=True)
def idm(y, v, leader, powered, consts) -> np.ndarray:
    """Every car's IDM acceleration from the frame's start ``(n, c)`` (``IDMVehicle.act``)."""
    out = np.empty(y.shape)
    for i in range(y.shape[0]):
        _idm_row(i, y, v, leader, powered, consts, out[i])
    return out


@nb.njit(cache=True)
def _corners(x: float, y: float, c: float, s: float, half_l: float, half_w: float, out) -> None:
    """``RoadObject.polygon``'s 5 corners (the first repeated) into ``out`` ``(5, 2)``."""
    px = (-half_l, -half_l, half_l, half_l)
    py = (-half_w, half_w, half_w, -half_w)
    for k in range(4):
        out[k, 0] = (c * px[k] + (-s) * py[k]) + x
        out[k, 1] = (s * px[k] + c * py[k]) + y
    out[4, 0], out[4, 1] = out[0, 0], out[0, 1]


@nb.njit(cache=True)
def _gap(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    """``utils.interval_distance``: negative where the intervals overlap."""
    return min_b - max_a if min_a < min_b else min_a - max_b


@nb.njit(cache=True)
def _project(poly, nx: float, ny: float) -> tuple[float, float]:
    lo, hi = np.inf, -np.inf
    for k in range(5):
        p = poly[k, 0] * nx + poly[k, 1] * ny
        lo, hi = min(lo, p), max(hi, p)
    return lo, hi


@nb.njit(cache=True)
def sat(a, b, rel_x: float, rel_y: float, out) -> tuple[bool, bool]:
    """``kinematics._sat`` of one pair of ``(5, 2)`` polygons with the displacement ``a``'s less
    ``b``'s: (intersecting, will intersect), the translation into ``out`` ``(2,)``."""
    hit, will = True, True
    best_d, best_x, best_y = np.inf, 0.0, 0.0
    for e in range(8):
        poly = a if e < 4 else b
        k = e % 4
        nx = -poly[k + 1, 1] + poly[k, 1]
        ny = poly[k + 1, 0] - poly[k, 0]
        norm = math.sqrt(nx * nx + ny * ny)
        nx, ny = nx / norm, ny / norm
        min_a, max_a = _project(a, nx, ny)
        min_b, max_b = _project(b, nx, ny)
        if _gap(min_a, max_a, min_b, max_b) > 0:
            hit = False
        vp = nx * rel_x + ny * rel_y
        if vp < 0:
            min_a = min_a + vp
        else:
            max_a = max_a + vp
        d = _gap(min_a, max_a, min_b, max_b)
        if d > 0:
            will = False
        if abs(d) < best_d or e == 0:
            best_d, best_x, best_y = abs(d), nx, ny
    ca_x = (((a[0, 0] + a[1, 0]) + a[2, 0]) + a[3, 0]) / 4.0
    ca_y = (((a[0, 1] + a[1, 1]) + a[2, 1]) + a[3, 1]) / 4.0
    cb_x = (((b[0, 0] + b[1, 0]) + b[2, 0]) + b[3, 0]) / 4.0
    cb_y = (((b[0, 1] + b[1, 1]) + b[2, 1]) + b[3, 1]) / 4.0
    sign = 1.0 if (ca_x - cb_x) * best_x + (ca_y - cb_y) * best_y > 0 else -1.0
    out[0], out[1] = best_d * (sign * best_x), best_d * (sign * best_y)
    return hit, will


@nb.njit(cache=True)
def _collide_row(i, x, y, v, alive, crashed, impact, order, ego, consts, scratch) -> None:
    """Scene ``i``'s ego against each ado car near it (``EgoVehicle.handle_collisions``); ``ego``
    ``(ego_x, ego_y, ego_v, ego_crashed, ego_impact)``."""
    ego_x, ego_y, ego_v, ego_crashed, ego_impact = ego
    dt, cos_a, sin_a = consts[C_DT], consts[C_COS], consts[C_SIN]
    conflict_y, diagonal = consts[C_CONFLICT_Y], consts[C_DIAGONAL]
    half_l, half_w = consts[C_HALF_L], consts[C_HALF_W]
    ex, ey, ev = ego_x[i], ego_y[i], ego_v[i]
    reach = conflict_y + 2.0 + ev * dt
    polys, found = scratch
    _corners(ex, ey, 1.0, 0.0, half_l, half_w, polys[0])
    m = 0
    for j in range(x.shape[1]):
        if not (alive[i, j] and abs(y[i, j]) < reach):
            continue
        if math.hypot(x[i, j] - ex, y[i, j] - ey) > diagonal + ev * dt:
            continue
        _corners(x[i, j], y[i, j], cos_a, sin_a, half_l, half_w, polys[1])
        av = v[i, j]
        rel_x, rel_y = ev * dt - av * cos_a * dt, 0.0 - av * sin_a * dt
        hit, will = sat(polys[0], polys[1], rel_x, rel_y, polys[2, 0])
        found[m, 0], found[m, 1], found[m, 2] = order[i, j], j, hit + 2 * will
        found[m, 3], found[m, 4] = polys[2, 0, 0], polys[2, 0, 1]
        m += 1
    for k in np.argsort(found[:m, 0]):  # highway-env's list order: the ego keeps the last
        j, flag, tx, ty = int(found[k, 1]), int(found[k, 2]), found[k, 3], found[k, 4]
        if flag >= 2:
            ego_impact[i, 0], ego_impact[i, 1] = tx / 2, ty / 2
            impact[i, j, 0], impact[i, j, 1] = -tx / 2, -ty / 2
        if flag % 2:
            ego_crashed[i] = True
            crashed[i, j] = True


@nb.njit(cache=True)
def step_frame(
    first, speed_cmd, active, ado, alive, crashed, impact, leader, order, ego, consts, powered
):
    """One frame of every scene in place: ``ado`` ``(y, x, v, acc)`` ``(n, c)`` and ``impact``
    ``(n, c, 2)``; ``ego`` ``(ego_x, ego_y, ego_v, ego_acc, ego_crashed, ego_impact)``;
    ``consts`` indexed by the ``C_*`` names; ``powered`` as ``idm`` takes it. Ado cars move in every
    scene, the ego only where ``active``."""
    y, x, v, acc = ado
    ego_x, ego_y, ego_v, ego_acc, ego_crashed, ego_impact = ego
    dt, cos_a, sin_a = consts[C_DT], consts[C_COS], consts[C_SIN]
    accs = np.empty(y.shape[1])
    scratch = (np.empty((3, 5, 2)), np.empty((y.shape[1], 5)))
    near = (ego_x, ego_y, ego_v, ego_crashed, ego_impact)
    for i in range(y.shape[0]):
        if first and active[i]:
            ego_v[i] = speed_cmd[i]
        _idm_row(i, y, v, leader, powered, consts, accs)
        for j in range(y.shape[1]):
            if alive[i, j] and not crashed[i, j]:
                acc[i, j] = accs[j]
            if crashed[i, j]:
                acc[i, j] = -v[i, j]
        if ego_crashed[i]:
            ego_acc[i] = -ego_v[i]
        ex, ey = ego_x[i] + ego_v[i] * dt, ego_y[i]
        if not np.isnan(ego_impact[i, 0]):
            ex, ey = ex + ego_impact[i, 0], ey + ego_impact[i, 1]
            ego_crashed[i] = ego_crashed[i] or active[i]
            ego_impact[i, 0], ego_impact[i, 1] = np.nan, np.nan
        for j in range(y.shape[1]):
            x[i, j] = x[i, j] + v[i, j] * cos_a * dt
            y[i, j] = y[i, j] + v[i, j] * sin_a * dt
            if not np.isnan(impact[i, j, 0]):
                x[i, j], y[i, j] = x[i, j] + impact[i, j, 0], y[i, j] + impact[i, j, 1]
                crashed[i, j] = True
                impact[i, j, 0], impact[i, j, 1] = np.nan, np.nan
            v[i, j] = v[i, j] + acc[i, j] * dt
        if active[i]:
            ego_x[i], ego_y[i], ego_v[i] = ex, ey, ego_v[i] + ego_acc[i] * dt
        _collide_row(i, x, y, v, alive, crashed, impact, order, near, consts, scratch)
