"""Pure geometry of the crossing: where bodies overlap, the gap the ego passes through, and
whether going now fits a gap. All lengths in metres, times in seconds; ``y`` is the ado lane's
coordinate (cars move towards +y), ``x`` the ego lane's (the ego moves towards +x); the lanes
cross at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from intersection_adapt.config import SceneConfig


@dataclass(frozen=True)
class Geometry:
    """Derived positions of the crossing, from the scene and highway-env's car size.

    Attributes:
        half_lane_m: half the lane width: the ado lane spans ``|x| <= half_lane_m``.
        car_length_m: highway-env's ``Vehicle.LENGTH`` (every car).
        car_width_m: highway-env's ``Vehicle.WIDTH``.
        ego_start_x_m: the ego's centre at the start (front bumper ``stop_line_gap_m`` before
            the ado lane).
        entry_x_m: the ego's centre when its front bumper enters the ado lane.
        crossed_x_m: the ego's centre when its rear bumper leaves the far side (crossed).
        conflict_x_m: the ego's body overlaps the ado cars' path while ``|x| < conflict_x_m``.
        conflict_y_m: an ado car's body overlaps the ego's path while ``|y| < conflict_y_m``.
    """

    half_lane_m: float
    car_length_m: float
    car_width_m: float
    ego_start_x_m: float
    entry_x_m: float
    crossed_x_m: float
    conflict_x_m: float
    conflict_y_m: float

    @classmethod
    def from_scene(cls, scene: SceneConfig) -> Geometry:
        half = scene.lane_width_m / 2
        length, width = Vehicle.LENGTH, Vehicle.WIDTH
        return cls(
            half_lane_m=half,
            car_length_m=length,
            car_width_m=width,
            ego_start_x_m=-half - scene.stop_line_gap_m - length / 2,
            entry_x_m=-half - length / 2,
            crossed_x_m=half + length / 2,
            conflict_x_m=length / 2 + width / 2,
            conflict_y_m=length / 2 + width / 2,
        )


def gap_at_crossing(ado_y: np.ndarray) -> float:
    """Centre-to-centre distance between the ado car nearest past the ego's path (``y >= 0``)
    and the one nearest before it (``y < 0``): the gap the ego is in. ``inf`` if either is missing.

    Args:
        ado_y: ado positions along their lane, shape ``(n,)``.
    """
    ado_y = np.asarray(ado_y, dtype=float)
    past, before = ado_y[ado_y >= 0], ado_y[ado_y < 0]
    if past.size == 0 or before.size == 0:
        return float("inf")
    return float(past.min() - before.max())


def extrapolate(y: np.ndarray, v: np.ndarray, a: np.ndarray, t: float) -> np.ndarray:
    """Positions after ``t`` seconds at constant acceleration, never reversing (shape ``(n,)``)."""
    t_stop = np.where(a < 0, -v / np.where(a < 0, a, -1.0), np.inf)
    tt = np.minimum(t, t_stop)
    return y + v * tt + 0.5 * a * tt**2


@dataclass(frozen=True)
class GoPrediction:
    """What happens if the ego goes now and keeps going.

    Attributes:
        gap_m: the gap it will enter (centre to centre; ``inf`` if unbounded).
        fits: no ado body comes within the margin of the ego's body while it crosses.
    """

    gap_m: float
    fits: bool


def predict_go(
    ego_x: float,
    ado_y: np.ndarray,
    ado_v: np.ndarray,
    ado_a: np.ndarray,
    go_speed_mps: float,
    geometry: Geometry,
    margin_m: float,
    frame_s: float = 0.0,
) -> GoPrediction:
    """Predict a crossing started now, the ado cars extrapolated at constant acceleration.

    Args:
        ego_x: ego centre [m].
        ado_y, ado_v, ado_a: ado positions [m], speeds [m/s], accelerations [m/s^2], ``(n,)``.
        go_speed_mps: the ego's speed while it goes.
        geometry: the crossing.
        margin_m: clearance required between bodies.
        frame_s: simulation time step [s]; the entry gap is logged at the first frame after the
            ego's front bumper enters the ado lane, so the entry time is rounded up to frames.
    """
    ado_y, ado_v, ado_a = (np.asarray(z, dtype=float) for z in (ado_y, ado_v, ado_a))
    t_enter = max(0.0, (geometry.entry_x_m - ego_x) / go_speed_mps)
    if frame_s > 0:
        t_enter = np.ceil(t_enter / frame_s - 1e-9) * frame_s
    gap = gap_at_crossing(extrapolate(ado_y, ado_v, ado_a, t_enter))
    t_in = max(0.0, (-geometry.conflict_x_m - margin_m - ego_x) / go_speed_mps)
    t_out = max(0.0, (geometry.conflict_x_m + margin_m - ego_x) / go_speed_mps)
    reach = geometry.conflict_y_m + margin_m
    left_before = extrapolate(ado_y, ado_v, ado_a, t_in) >= reach
    arrives_after = extrapolate(ado_y, ado_v, ado_a, t_out) <= -reach
    return GoPrediction(gap_m=gap, fits=bool(np.all(left_before | arrives_after)))
