"""Headless video: the frames of a recorded episode show the scene, not a blank screen."""

import imageio.v2 as imageio
import numpy as np

from intersection_adapt.config import load_scenario
from intersection_adapt.run.recorder import record
from intersection_adapt.world.scene import ADO_COLOURS, EGO_COLOUR


def _has_colour(frames: np.ndarray, colour, tol: int = 30) -> bool:
    return bool((np.abs(frames.astype(int) - np.array(colour)).max(axis=-1) < tol).any())


def test_recorded_video_is_not_blank(tmp_path) -> None:
    scenario = load_scenario("gap80")
    results = record(scenario, "expert", 80.0, episodes=1, seed=0, out=tmp_path)
    (result,) = results
    assert result["outcome"] == "safe"
    frames = np.stack([f for f in imageio.get_reader(result["video"])])
    # every simulation frame: policy steps x (simulation_hz / policy_hz), plus the first
    per_step = scenario.scene.simulation_hz // scenario.scene.policy_hz
    assert len(frames) == result["steps"] * per_step + 1 == result["frames"]
    assert frames.shape[1:] == (
        scenario.render.screen_height_px,
        scenario.render.screen_width_px,
        3,
    )
    assert frames.std() > 10.0
    assert _has_colour(frames, EGO_COLOUR)
    assert sum(_has_colour(frames, c) for c in ADO_COLOURS) >= 2
    # the ego moves across the frames: its red pixels shift to the right
    red = np.abs(frames.astype(int) - np.array(EGO_COLOUR)).max(axis=-1) < 30
    xs = [np.flatnonzero(f.any(axis=0)).mean() for f in red if f.any()]
    assert xs[-1] > xs[0] + 10
    assert not list(tmp_path.glob(".*.tmp.mp4"))


def test_draw_hud_paints_a_dark_panel_with_white_text_and_leaves_the_rest() -> None:
    from intersection_adapt.run.recorder import HUD_BACKGROUND, HUD_TEXT, draw_hud

    frame = np.full((120, 400, 3), 100, dtype=np.uint8)
    out = draw_hud(frame, ["rule: gap >= 80 px", "step 3   action: go"])
    assert out.shape == frame.shape and out.dtype == np.uint8
    panel = out[:30, :100].reshape(-1, 3)
    assert (panel == HUD_BACKGROUND).all(axis=1).mean() > 0.5  # mostly the dark panel
    assert (np.abs(panel.astype(int) - HUD_TEXT).max(axis=1) < 60).any()  # some text
    np.testing.assert_array_equal(out[80:, :], frame[80:, :])  # below the panel: untouched
    np.testing.assert_array_equal(frame, 100)  # the input frame is not modified


def test_videos_carry_the_hud_unless_turned_off(tmp_path) -> None:
    scenario = load_scenario("gap80")
    (on,) = record(scenario, "expert", 80.0, episodes=1, seed=0, out=tmp_path / "on")
    (off,) = record(scenario, "expert", 80.0, episodes=1, seed=0, out=tmp_path / "off", hud=False)
    assert on["outcome"] == off["outcome"] and on["frames"] == off["frames"]
    first_on = next(iter(imageio.get_reader(on["video"])))
    first_off = next(iter(imageio.get_reader(off["video"])))
    corner_on, corner_off = first_on[2:20, 2:120].astype(int), first_off[2:20, 2:120].astype(int)
    assert corner_on.mean() < 60 < corner_off.mean()  # a dark panel over the grey road
    assert np.abs(first_on[200:, :].astype(int) - first_off[200:, :]).mean() < 3  # same scene


def test_the_still_is_the_frame_where_the_ego_enters_the_lane(tmp_path) -> None:
    scenario = load_scenario("gap80")
    still = tmp_path / "frame.png"
    (result,) = record(scenario, "expert", 80.0, episodes=1, seed=0, out=tmp_path, still=still)
    picture = imageio.imread(still)
    frames = [f for f in imageio.get_reader(result["video"])]
    assert picture.shape == frames[0].shape and _has_colour(picture, EGO_COLOUR)
    # not the first frame (the ego waits at the line) and not the last (it has crossed)
    assert np.abs(picture.astype(int) - frames[0].astype(int)).max() > 0
    assert np.abs(picture.astype(int) - frames[-1].astype(int)).max() > 0
