"""The policies the command-line tools can run: ``expert``, ``random`` or a checkpoint."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.vocab import Behaviour
from intersection_adapt.world.expert import GapExpert

#: A policy maps (observation, env) to an action.
Policy = Callable[[np.ndarray, gym.Env], int]


def make_policy(spec: str, env: gym.Env, expert_gap_px: float, seed: int = 0) -> Policy:
    """``"expert"`` (the rule-based expert for ``expert_gap_px``), ``"random"`` (uniform, from a
    seeded generator) or the path of an SB3 DQN checkpoint (greedy)."""
    if spec == Behaviour.EXPERT:
        expert = GapExpert(expert_gap_px)
        return lambda obs, e: expert.act(e)
    if spec == Behaviour.RANDOM:
        rng = np.random.default_rng(seed)
        return lambda obs, e: int(rng.integers(e.action_space.n))

    model = load_dqn(Path(spec), env)
    return lambda obs, e: int(model.predict(obs, deterministic=True)[0])
