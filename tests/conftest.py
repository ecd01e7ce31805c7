"""Shared fixtures: scenarios and hand-built crossing scenes."""

from __future__ import annotations

import gymnasium as gym
import pytest

from intersection_adapt.config import Scenario, load_scenario
from intersection_adapt.world.env import GO, make_env


@pytest.fixture(scope="session")
def gap80() -> Scenario:
    return load_scenario("gap80")


def drive(env: gym.Env, action: int = GO, max_steps: int = 1000) -> tuple[float, dict, int]:
    """Repeat ``action`` until the episode ends; return (last reward in the paper's units,
    last info, steps)."""
    for step in range(1, max_steps + 1):
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info["reward_unscaled"], info, step
    raise AssertionError("episode did not end")


def scene(scenario: Scenario | str, ado_y: list[float], speed_mps: float = 5.0, seed: int = 0):
    """A crossing env reset, with its ado cars replaced by cars at ``ado_y`` [m]."""
    env = make_env(scenario)
    env.reset(seed=seed)
    env.unwrapped.road.place_ado(ado_y, speed_mps)
    return env
