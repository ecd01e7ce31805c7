"""Headless video: the frames of a recorded episode show the scene, not a blank screen."""

import imageio.v2 as imageio
import numpy as np

from intersection_adapt.config import load_scenario
from intersection_adapt.record import record
from intersection_adapt.scene import ADO_COLOURS, EGO_COLOUR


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
