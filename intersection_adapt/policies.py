"""The policies the command-line tools can run: ``expert``, ``random`` or a checkpoint."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from intersection_adapt.expert import GapExpert

#: A policy maps (observation, env) to an action.
Policy = Callable[[np.ndarray, gym.Env], int]


def make_policy(spec: str, env: gym.Env, expert_gap_px: float, seed: int = 0) -> Policy:
    """``"expert"`` (the rule-based expert for ``expert_gap_px``), ``"random"`` (uniform, from a
    seeded generator) or the path of an SB3 DQN checkpoint (greedy)."""
    if spec == "expert":
        expert = GapExpert(expert_gap_px)
        return lambda obs, e: expert.act(e)
    if spec == "random":
        rng = np.random.default_rng(seed)
        return lambda obs, e: int(rng.integers(e.action_space.n))
    from intersection_adapt.checkpoints import load_dqn

    model = load_dqn(Path(spec), env)
    return lambda obs, e: int(model.predict(obs, deterministic=True)[0])


def add_policy_arguments(p: argparse.ArgumentParser, episodes: int) -> None:
    """The flags that choose a policy, its rule and its evaluation episodes."""
    from intersection_adapt.cli import block_episodes, positive_float, seed_int

    p.add_argument("--policy", required=True, help="expert, random, or an SB3 checkpoint .zip")
    p.add_argument("--gap", type=positive_float, required=True, help="the rule judged by [px]")
    p.add_argument(
        "--expert-gap",
        type=positive_float,
        default=None,
        help="the expert's own threshold [px] (default: --gap)",
    )
    p.add_argument("--episodes", type=block_episodes, default=episodes)
    p.add_argument("--seed", type=seed_int, default=0, help="evaluation block (default 0)")
    p.add_argument("--scenario", default="gap80", help="scenario name or path (default gap80)")
