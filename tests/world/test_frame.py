"""The compiled frame (world/frame.py): the separating-axis test is highway-env's, impacts go
in highway-env's list order, ado cars move in every scene and the ego only where active."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env import utils

from intersection_adapt.config import load_scenario
from intersection_adapt.world import frame
from intersection_adapt.world.batched import BatchedCrossing


def rectangle(x: float, y: float, heading: float, length=5.0, width=2.0) -> np.ndarray:
    """A car's 5 corners (the first repeated), as ``_corners`` gives them."""
    out = np.empty((5, 2))
    half_l, half_w = length / 2, width / 2
    frame._corners(x, y, np.cos(heading), np.sin(heading), half_l, half_w, out)
    return out


def test_the_separating_axis_test_is_highway_envs_on_random_pairs() -> None:
    """Pairs from overlapping to 6 m apart, at any headings and displacements: the same two
    answers, and where a collision will happen, the same translation."""
    rng = np.random.default_rng(0)
    seen = {(True, True): 0, (False, True): 0, (False, False): 0}
    out = np.empty(2)
    for _ in range(3000):
        a = rectangle(*rng.uniform(-3, 3, 2), rng.uniform(0, np.pi))
        b = rectangle(*rng.uniform(-3, 3, 2), rng.uniform(0, np.pi))
        da, db = rng.normal(0, 1, 2), rng.normal(0, 1, 2)
        hit, will = frame.sat(a, b, *(da - db), out)
        ref_hit, ref_will, ref_t = utils.are_polygons_intersecting(a, b, da, db)
        assert (hit, will) == (ref_hit, ref_will)
        if will:
            np.testing.assert_allclose(out, ref_t, rtol=0, atol=1e-12)
        seen[(hit, will)] = seen.get((hit, will), 0) + 1
    assert min(seen.values()) > 100  # every case met often


def one_scene(active: bool = True) -> tuple[BatchedCrossing, dict]:
    """A scene with its ego in the lane and two cars on it (slot 0 spawned after slot 1)."""
    sim = BatchedCrossing(load_scenario("gap80"), 1)
    sim.reset_scene(0, seed=0)
    sim.alive[0] = False
    sim._place(0, [0.6, -0.6])
    sim.order[0, :2] = [7, 3]
    sim.ego_x[0], sim.ego_v[0] = 0.0, 2.0
    before = {name: getattr(sim, name).copy() for name in BatchedCrossing.PER_SCENE}
    sim._frame(True, np.full(1, 5.0), np.array([active]))  # a first frame: the speed is set
    return sim, before


def test_impacts_are_applied_in_list_order_so_the_ego_keeps_the_last_cars() -> None:
    """Both cars overlap the ego after the move; slot 0 has the larger order, so highway-env
    meets it last and the ego keeps its translation (not slot 1's, which differs)."""
    sim, _ = one_scene()
    assert sim.ego_crashed[0] and sim.crashed[0, :2].all()
    length, width, dt = sim.g.car_length_m, sim.g.car_width_m, sim.dt
    ego = rectangle(sim.ego_x[0], sim.ego_y[0], 0.0, length, width)
    shifts = []
    for slot in (0, 1):
        car = rectangle(sim.x[0, slot], sim.y[0, slot], np.pi / 2, length, width)
        v, out = sim.v[0, slot], np.empty(2)
        rel = (sim.ego_v[0] * dt - v * sim.cos_ado * dt, 0.0 - v * sim.sin_ado * dt)
        assert frame.sat(ego, car, *rel, out) == (True, True)
        np.testing.assert_array_equal(sim.impact[0, slot], -out / 2)
        shifts.append(out)
    assert not np.array_equal(shifts[0], shifts[1])
    np.testing.assert_array_equal(sim.ego_impact[0], shifts[0] / 2)


def test_ado_cars_move_in_a_scene_the_step_leaves_but_its_ego_does_not() -> None:
    """Not even the speed the action would set at the policy step's first frame."""
    sim, before = one_scene(active=False)
    assert (sim.y[0, :2] != before["y"][0, :2]).all()
    for name in ("ego_x", "ego_y", "ego_v"):
        np.testing.assert_array_equal(getattr(sim, name), before[name], err_msg=name)


def test_the_constants_are_the_scenes_under_their_names() -> None:
    sim = BatchedCrossing(load_scenario("gap80"), 1)
    scene, c = sim.scenario.scene, sim.consts
    assert c.shape == (15,) and c[frame.C_TARGET] == scene.ado_speed_mps
    assert (c[frame.C_DT], c[frame.C_DIAGONAL]) == (sim.dt, sim.diagonal)
    assert (c[frame.C_JAM], c[frame.C_TIME_WANTED]) == (
        scene.idm_distance_wanted_m,
        scene.idm_time_wanted_s,
    )
    assert (c[frame.C_HALF_L], c[frame.C_HALF_W]) == (sim.g.car_length_m / 2, sim.g.car_width_m / 2)
    assert (c[frame.C_COS], c[frame.C_SIN]) == (sim.cos_ado, sim.sin_ado)
    assert c[frame.C_ROOT_AB2] == pytest.approx(2 * np.sqrt(15.0))
