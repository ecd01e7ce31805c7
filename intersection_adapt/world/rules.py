"""The crossing rules as a gymnasium wrapper: one class, the gap threshold a parameter."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
from gymnasium.utils import RecordConstructorArgs

from intersection_adapt.config import RewardConfig


@dataclass(frozen=True)
class Outcome:
    """The reward of one step and what it means.

    Attributes:
        reward: in the paper's units.
        success: the ego crossed through a gap of at least the threshold.
        kind: ``"safe"``, ``"unsafe"``, ``"collision"``, ``"frozen"``, ``"progress"`` or
            ``"waiting"``.
    """

    reward: float
    success: bool
    kind: str


def judge(info: dict[str, Any], gap_px: float, rewards: RewardConfig) -> Outcome:
    """Apply the paper's reward table to one step's events.

    A collision outranks a crossing in the same step; a crossing is safe when the gap it went
    through (``info["gap_px"]``) is at least ``gap_px``.
    """
    if info["crashed"]:
        return Outcome(rewards.collision, False, "collision")
    if info["crossed"]:
        if info["gap_px"] >= gap_px:
            return Outcome(rewards.safe_crossing, True, "safe")
        return Outcome(rewards.unsafe_crossing, False, "unsafe")
    if info["frozen"]:
        return Outcome(rewards.frozen, False, "frozen")
    if info["progress"]:
        return Outcome(rewards.progress_step, False, "progress")
    return Outcome(rewards.no_progress_step, False, "waiting")


class GapRule(gym.Wrapper, RecordConstructorArgs):
    """Rewards the crossing env by a minimum-gap rule; observation and action spaces unchanged.

    ``info`` gains ``is_success``, ``outcome`` and ``reward_unscaled`` (the paper's units); the
    returned reward is multiplied by ``rewards.scale``.
    """

    def __init__(self, env: gym.Env, gap_px: float, rewards: RewardConfig | None = None):
        if not gap_px > 0:
            raise ValueError(f"gap_px must be positive, not {gap_px!r}")
        RecordConstructorArgs.__init__(self, gap_px=gap_px, rewards=rewards)
        gym.Wrapper.__init__(self, env)
        self.gap_px = float(gap_px)
        self.rewards = rewards or RewardConfig()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        info["is_success"] = False
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        outcome = judge(info, self.gap_px, self.rewards)
        info["is_success"] = outcome.success
        info["outcome"] = outcome.kind
        info["reward_unscaled"] = outcome.reward
        return obs, outcome.reward * self.rewards.scale, terminated, truncated, info
