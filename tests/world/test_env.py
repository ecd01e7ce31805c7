"""The crossing env on hand-built scenes, its spaces, determinism and the fast path's fidelity."""

import dataclasses

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from intersection_adapt.config import load_scenario
from intersection_adapt.world.env import GO, IN_CROSSING, STOP, CrossingEnv, make_env
from tests.conftest import drive, scene

PX_PER_M = load_scenario("gap80").scene.px_per_m


def _gap_scene(rule: str, gap_px: float):
    """Front car just past the ego's path, the next one ``gap_px`` behind it."""
    front = 3.8
    return scene(rule, [front, front - gap_px / PX_PER_M])


@pytest.mark.parametrize(
    ("rule", "gap_px", "reward", "success"),
    [
        ("gap80", 70, -9500.0, False),
        ("gap80", 100, 3000.0, True),
        ("gap80", 130, 3000.0, True),
        ("gap120", 70, -9500.0, False),
        ("gap120", 100, -9500.0, False),
        ("gap120", 130, 3000.0, True),
    ],
)
def test_crossing_a_constructed_gap(rule, gap_px, reward, success) -> None:
    env = _gap_scene(rule, gap_px)
    last, info, steps = drive(env, GO)
    assert info["crossed"] and not info["crashed"]
    assert info["gap_px"] == pytest.approx(gap_px, abs=1.0)
    assert (last, info["is_success"]) == (reward, success)
    assert info["outcome"] == ("safe" if success else "unsafe")
    assert steps < 10


def test_each_step_before_the_end_pays_progress_or_waiting() -> None:
    env = _gap_scene("gap80", 130)
    steps = [env.step(STOP) for _ in range(3)] + [env.step(GO)]
    assert [info["reward_unscaled"] for *_, info in steps] == [-6.0, -6.0, -6.0, -1.0]
    scale = env.rewards.scale
    assert [reward for _, reward, *_ in steps] == pytest.approx([-6 * scale] * 3 + [-scale])


def test_collision_ends_the_episode() -> None:
    env = scene("gap80", [20.0, -1.0], speed_mps=5.0)  # a car is in the ego's path
    last, info, _ = drive(env, GO)
    assert info["crashed"] and last == -9500.0 and not info["is_success"]
    assert info["outcome"] == "collision"


def test_frozen_is_terminal_with_its_penalty(gap80) -> None:
    env = make_env(gap80)
    env.reset(seed=3)
    last, info, steps = drive(env, STOP)
    assert info["frozen"] and last == -20000.0
    assert steps == gap80.scene.max_duration_s * gap80.scene.policy_hz


def test_ado_cars_do_not_react_to_the_ego() -> None:
    """The ego stands in the ado lane; the car behind drives into it rather than braking."""
    env = scene("gap80", [30.0, -12.0], speed_mps=6.0)
    env.step(GO)
    env.step(STOP)  # now stopped inside the crossing
    rear = env.unwrapped.road.ado[-1]
    _, info, _ = drive(env, STOP)
    assert info["crashed"]
    assert rear.speed > 5.0 or rear.crashed


def test_observation_layout(gap80) -> None:
    env = make_env(gap80)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (16,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    k = gap80.scene.observed_ado
    ys = obs[:k][obs[:k] < 1.0]
    assert np.all(np.diff(ys) >= 0)  # ascending, padding last
    assert obs[k] == pytest.approx(env.unwrapped.geometry.ego_start_x_m / 60.0)
    assert obs[k + 2] == pytest.approx(1.0)  # whole crossing ahead
    assert obs[k + IN_CROSSING] == 0.0
    assert set(obs[k + 4 :]) <= {0.0, 1.0}


def test_check_env_passes(gap80) -> None:
    check_env(CrossingEnv(gap80), skip_render_check=True)


def _trajectory(scenario, seed: int, actions: list[int]) -> np.ndarray:
    env = make_env(scenario)
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for a in actions:
        obs, _, terminated, _, _ = env.step(a)
        cars = env.unwrapped.road.vehicles
        rows.append(np.concatenate([obs, *[c.position for c in cars], [c.speed for c in cars]]))
        if terminated:
            break
    return np.concatenate(rows)


ACTIONS = [STOP] * 12 + [GO] * 2 + [STOP] * 2 + [GO] * 10


def test_same_seed_same_trajectory(gap80) -> None:
    a, b = _trajectory(gap80, 5, ACTIONS), _trajectory(gap80, 5, ACTIONS)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:16], _trajectory(gap80, 6, ACTIONS)[:16])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_fast_path_matches_plain_highway_env(gap80, seed) -> None:
    plain = dataclasses.replace(gap80, scene=dataclasses.replace(gap80.scene, fast=False))
    rng = np.random.default_rng(seed)
    actions = [STOP] * int(rng.integers(0, 20)) + list(rng.integers(0, 2, size=40))
    fast_t, plain_t = _trajectory(gap80, seed, actions), _trajectory(plain, seed, actions)
    assert fast_t.shape == plain_t.shape
    np.testing.assert_allclose(fast_t, plain_t, rtol=0, atol=1e-9)


def test_paper_flags_say_what_gap_is_there_now_and_predict_nothing() -> None:
    """Worked example of docs/crossing.md: cars 13 m past and 9 m before the ego's path, the
    upstream one at full speed. Now the gap is 22 m = 110 px, so the paper's 80-px input is 1
    and its 120-px input 0; but going now would not fit (the coming car arrives while the ego
    crosses), so both oracle inputs are 0."""
    from intersection_adapt.config import load_scenario
    from intersection_adapt.world.env import FIRST_FLAG

    base = load_scenario("gap80")
    k = base.scene.observed_ado
    flags = {}
    for mode in ("oracle", "paper"):
        env = scene(base.with_flags(mode), [13.0, -9.0, -40.0], speed_mps=9.0)
        obs = env.unwrapped.features()
        flags[mode] = tuple(obs[k + FIRST_FLAG : k + FIRST_FLAG + 2])
        assert env.unwrapped.gap_now_px() == pytest.approx(110.0)
    assert flags["paper"] == (1.0, 0.0)
    assert flags["oracle"] == (0.0, 0.0)


def test_none_mode_has_no_threshold_inputs() -> None:
    from intersection_adapt.config import load_scenario

    scenario = load_scenario("gap80").with_flags("none")
    env = make_env(scenario)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (scenario.scene.observed_ado + 4,) == env.observation_space.shape
    full, _ = make_env("gap80").reset(seed=0)
    np.testing.assert_array_equal(obs, full[: obs.shape[0]])  # the same inputs, less the flags
