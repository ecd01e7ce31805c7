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


STATS = "input-stats/family.json"


def _standardised(mode: str):
    import dataclasses

    base = load_scenario("family-v2").with_flags(mode)  # raw inputs (the family standardises)
    return dataclasses.replace(
        base, observation=dataclasses.replace(base.observation, standardise=STATS)
    )


@pytest.mark.parametrize("mode", ["paper", "none", "gaps"])
def test_standardised_inputs_are_the_raw_ones_offset_and_scaled_in_both_simulators(mode) -> None:
    from intersection_adapt.world.batched import BatchedCrossing
    from intersection_adapt.world.env import make_env

    scaled, raw = _standardised(mode), load_scenario("family-v2").with_flags(mode)
    offset, scale = observation.input_stats(scaled)
    assert offset.shape == scale.shape == (observation.size(raw),) and (scale >= 0.05).all()
    env, env_raw = make_env(scaled), make_env(raw)
    sim = BatchedCrossing(scaled, 1)
    obs, _ = env.reset(seed=3)
    first, _ = env_raw.reset(seed=3)
    sim.reset_scene(0, 3)
    for _ in range(30):
        np.testing.assert_array_equal(obs, ((first - offset) / scale).astype(np.float32))
        np.testing.assert_array_equal(sim.observe()[0], obs)  # both simulators, bit for bit
        action = env.unwrapped.expert_action(160.0)
        obs, _, done, _, _ = env.step(action)
        first, *_ = env_raw.step(action)
        sim.step(np.array([action]))
        if done:
            break
    assert env.observation_space.high[0] == np.inf  # no longer in [-1, 1]


def test_a_standardise_file_without_the_mode_is_one_line() -> None:
    import dataclasses

    from intersection_adapt.errors import ScenarioError

    good = _standardised("paper").observation
    # the scenario refuses the pair when it is built (the loader names the file in one line)
    with pytest.raises(ValueError, match="holds no input statistics for mode oracle"):
        dataclasses.replace(good, flags="oracle")
    # and the reader of the file still refuses a mode it lacks, if one reaches it
    with pytest.raises(ScenarioError, match="no input statistics for mode oracle"):
        observation._stats(good.standardise, "oracle", 16)
    with pytest.raises(ValueError, match=r"no file scenarios/missing\.json"):
        dataclasses.replace(good, standardise="missing.json")
