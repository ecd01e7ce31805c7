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

    The rule also counts the acceptable gaps the ego lets pass (``RuleConfig``): a maximal run
    of steps, while the ego waits at the line, in which ``gap_open(gap_px)`` holds, rejected
    when it ends with the ego still waiting. With ``patience_gaps = k > 0`` the k-th rejection
    ends the episode ``frozen``.

    ``info`` gains ``is_success``, ``outcome``, ``reward_unscaled`` (the paper's units),
    ``rejected_gaps`` (so far) and ``wait_s`` (time waited at the line so far [s]: the policy
    steps that started and ended with the ego waiting); the returned reward is multiplied by
    ``rewards.scale``.
    """

    def __init__(
        self,
        env: gym.Env,
        gap_px: float,
        rewards: RewardConfig | None = None,
        patience_gaps: int = 0,
    ):
        if not gap_px > 0:
            raise ValueError(f"gap_px must be positive, not {gap_px!r}")
        if not (isinstance(patience_gaps, int) and patience_gaps >= 0):
            raise ValueError(f"patience_gaps must be an integer >= 0, not {patience_gaps!r}")
        RecordConstructorArgs.__init__(
            self, gap_px=gap_px, rewards=rewards, patience_gaps=patience_gaps
        )
        gym.Wrapper.__init__(self, env)
        self.gap_px = float(gap_px)
        self.rewards = rewards or RewardConfig()
        self.patience_gaps = int(patience_gaps)
        self.rejected_gaps, self._waited_steps, self._window = 0, 0, False

    def _waiting(self) -> bool:
        return bool(self.env.unwrapped.waiting)

    def _window_open(self) -> bool:
        """The ego waits at the line and the rule's expert would go now."""
        return self._waiting() and bool(self.env.unwrapped.gap_open(self.gap_px))

    def _counts(self, info: dict[str, Any]) -> None:
        info["rejected_gaps"] = self.rejected_gaps
        info["wait_s"] = self._waited_steps / self.env.unwrapped.scenario.scene.policy_hz

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.rejected_gaps, self._waited_steps = 0, 0
        self._window = self._window_open()
        info["is_success"] = False
        self._counts(info)
        return obs, info

    def step(self, action):
        was_waiting = self._waiting()
        obs, _, terminated, truncated, info = self.env.step(action)
        waiting = self._waiting()
        window = self._window_open()
        self._waited_steps += int(was_waiting and waiting)
        self.rejected_gaps += int(self._window and waiting and not window)
        self._window = window
        impatient = 0 < self.patience_gaps <= self.rejected_gaps
        if impatient and not (info["crossed"] or info["crashed"]):
            info["frozen"], terminated = True, True
        outcome = judge(info, self.gap_px, self.rewards)
        info["is_success"] = outcome.success
        info["outcome"] = outcome.kind
        info["reward_unscaled"] = outcome.reward
        self._counts(info)
        return obs, outcome.reward * self.rewards.scale, terminated, truncated, info
