"""Gap measurement and the go-now prediction, on constructed positions."""

import numpy as np
import pytest

from intersection_adapt.config import SceneConfig
from intersection_adapt.world.gaps import Geometry, extrapolate, gap_at_crossing, predict_go


def geo() -> Geometry:
    """The default scene's geometry, built inside each test (a value built at import would
    escape mutation testing: mutmut imports the tests before it switches a mutant on)."""
    return Geometry.from_scene(SceneConfig())


@pytest.mark.parametrize(
    ("ys", "gap"),
    [
        ([10.0, 2.0, -12.0, -30.0], 14.0),  # nearest past (2) minus nearest before (-12)
        ([-12.0, 2.0], 14.0),  # order does not matter
        ([0.0, -20.0], 20.0),  # a car at y = 0 counts as past
        ([5.0, 4.0], float("inf")),  # nothing upstream
        ([], float("inf")),
    ],
)
def test_gap_at_crossing(ys, gap) -> None:
    assert gap_at_crossing(np.array(ys)) == gap


def test_geometry_from_scene() -> None:
    assert geo().half_lane_m == 2.0
    assert geo().ego_start_x_m == pytest.approx(-2.0 - 1.0 - 2.5)
    assert geo().crossed_x_m == pytest.approx(4.5)
    assert geo().conflict_x_m == geo().conflict_y_m == pytest.approx(3.5)


def test_extrapolate_never_reverses() -> None:
    y = extrapolate(np.array([0.0, 0.0]), np.array([2.0, 2.0]), np.array([0.0, -1.0]), 4.0)
    np.testing.assert_allclose(y, [8.0, 2.0])  # the braking car stops after 2 s, at 2 m


def test_predict_go_open_and_blocked() -> None:
    x0, v = geo().ego_start_x_m, 11.0
    zero = np.zeros(2)
    # front car just cleared, rear car far upstream: fits, gap 30 m
    open_ = predict_go(x0, np.array([4.0, -26.0]), np.full(2, 5.0), zero, v, geo(), margin_m=0.0)
    assert open_.fits and open_.gap_m == pytest.approx(30.0, abs=0.5)
    # rear car arrives while the ego crosses
    late = predict_go(x0, np.array([4.0, -8.0]), np.full(2, 9.0), zero, v, geo(), margin_m=0.0)
    assert not late.fits
    # a car sitting in the ego's path
    blocked = predict_go(x0, np.array([0.0]), np.zeros(1), np.zeros(1), v, geo(), margin_m=0.0)
    assert not blocked.fits
    # the margin makes a tight gap unusable
    tight = predict_go(x0, np.array([3.6, -13.0]), np.full(2, 5.0), zero, v, geo(), margin_m=0.0)
    assert tight.fits
    assert not predict_go(x0, np.array([3.6, -13.0]), np.full(2, 5.0), zero, v, geo(), 1.0).fits


def _between_frames_scene(frame_s: float):
    """An ego whose entry time falls half a frame before a frame, and a car that crosses the
    ego's path between the exact entry time and the next frame."""
    go = 11.0
    t_exact = 3.5 * frame_s  # between frames 3 and 4
    ego_x = geo().entry_x_m - go * t_exact
    v = 9.0
    # car A reaches y = 0 at 3.75 frames: not past at t_exact, past at the 4th frame
    a_y = -v * 3.75 * frame_s
    ys, vs = np.array([20.0, a_y, -30.0]), np.full(3, v)
    return ego_x, ys, vs, go, t_exact, a_y


def test_predict_go_rounds_the_entry_time_up_to_the_next_frame() -> None:
    frame = 1 / 15
    ego_x, ys, vs, go, t_exact, a_y = _between_frames_scene(frame)
    rounded = predict_go(ego_x, ys, vs, np.zeros(3), go, geo(), 1.0, frame_s=frame)
    exact = predict_go(ego_x, ys, vs, np.zeros(3), go, geo(), 1.0)
    t_frame = 4 * frame
    # at the 4th frame car A is past the path: the gap is A to the car behind it
    assert rounded.gap_m == pytest.approx((a_y + 9.0 * t_frame) - (-30.0 + 9.0 * t_frame))
    # without rounding the ego would be predicted into the gap ahead of car A
    assert exact.gap_m == pytest.approx((20.0 + 9.0 * t_exact) - (a_y + 9.0 * t_exact))
    assert rounded.gap_m != pytest.approx(exact.gap_m)


def test_an_entry_time_on_a_frame_is_not_pushed_to_the_next() -> None:
    frame = 1 / 15
    go = 11.0
    ego_x = geo().entry_x_m - go * 3 * frame  # exactly 3 frames (to rounding error)
    # car A reaches y = 0 at 3.5 frames: before it at the 3rd frame
    a_y = -9.0 * 3.5 * frame
    ys, vs = np.array([20.0, a_y, -30.0]), np.full(3, 9.0)
    p = predict_go(ego_x, ys, vs, np.zeros(3), go, geo(), 1.0, frame_s=frame)
    t = 3 * frame
    assert p.gap_m == pytest.approx((20.0 + 9.0 * t) - (a_y + 9.0 * t))


def test_geometry_by_hand() -> None:
    g = geo()  # lane 4 m, stop line 1 m, highway-env's cars 5 m x 2 m
    assert (g.car_length_m, g.car_width_m) == (5.0, 2.0)
    assert g.ego_start_x_m == -2.0 - 1.0 - 2.5
    assert g.entry_x_m == -2.0 - 2.5 and g.crossed_x_m == 2.0 + 2.5
    wide = Geometry.from_scene(SceneConfig(lane_width_m=6.0, stop_line_gap_m=2.0))
    assert (wide.half_lane_m, wide.ego_start_x_m, wide.entry_x_m) == (3.0, -7.5, -5.5)


def test_extrapolate_stops_a_braking_car_at_v_over_a() -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a car not braking divides by nothing
        y = extrapolate(
            np.array([1.0, 1.0, 1.0]), np.array([6.0, 6.0, 6.0]), np.array([-2.0, 0.0, 0.5]), 10.0
        )
    # braking: stops after 3 s, 6 * 3 - 9 = 9 m on; cruising 60 m; accelerating 60 + 25 m
    np.testing.assert_allclose(y, [10.0, 61.0, 86.0])


def test_a_car_exactly_at_the_margin_counts_as_clear() -> None:
    g = geo()
    margin = 0.5
    reach = g.conflict_y_m + margin
    ego = g.ego_start_x_m
    # one car already past by exactly the margin (standing), one far upstream (standing)
    left = predict_go(ego, np.array([reach, -500.0]), np.zeros(2), np.zeros(2), 11.0, g, margin)
    assert left.fits
    # one car exactly the margin short of the path when the ego has cleared it
    after = predict_go(ego, np.array([-reach, 500.0]), np.zeros(2), np.zeros(2), 11.0, g, margin)
    assert after.fits
    inside = predict_go(ego, np.array([reach - 1e-6]), np.zeros(1), np.zeros(1), 11.0, g, margin)
    assert not inside.fits
