"""The ``gaps`` observation mode says the gap sizes of a hand-built scene, no rule's
threshold; the rule does not change it."""

from __future__ import annotations

import numpy as np
import pytest

from intersection_adapt.config import load_scenario
from intersection_adapt.world import observation
from tests.conftest import scene


@pytest.fixture(scope="module")
def gaps():
    return load_scenario("gap80").with_flags("gaps")


def test_the_gaps_mode_has_its_inputs_in_place_of_the_flags(gaps) -> None:
    k = gaps.scene.observed_ado
    assert observation.size(gaps) == k + observation.EGO_FEATURES + (k - 1) + 1 + 2
    paper = gaps.with_flags("paper")
    assert observation.size(paper) == k + observation.EGO_FEATURES + len(paper.flag_gaps_px)


def test_the_gaps_inputs_are_the_scenes_gap_sizes(gaps) -> None:
    ys = [-20.0, -5.0, 10.0, 30.0]
    env = scene(gaps, ys)
    obs = env.unwrapped.features()
    k, r = gaps.scene.observed_ado, gaps.scene.observation_range_m
    first = observation.flag_column(gaps, 0)
    pos = np.full(k, 1.0, np.float32)
    pos[:4] = np.float32(np.array(ys) / r)
    np.testing.assert_allclose(obs[first : first + k - 1], (pos[1:] - pos[:-1]) / 2, atol=1e-7)
    span = 2 * r * gaps.scene.px_per_m
    path = env.unwrapped.gap_now_px() / span
    assert obs[first + k - 1] == pytest.approx(path, abs=1e-6)
    assert env.unwrapped.gap_now_px() == pytest.approx(15.0 * gaps.scene.px_per_m)
    assert obs[first + k] == pytest.approx(10.0 / r, abs=1e-6)  # the car past the path
    assert obs[first + k + 1] == pytest.approx(-5.0 / r, abs=1e-6)  # the next to arrive
    other_rule = scene(gaps.with_gap(120.0), ys).unwrapped.features()
    np.testing.assert_array_equal(obs, other_rule)  # no threshold in it
