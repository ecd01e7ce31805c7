"""The rule-based expert: it knows the gap threshold and the true state of the crossing.

The decision itself is ``CrossingEnv.expert_action`` (the simulator's state, any threshold);
``GapExpert`` holds a threshold. ``expert_from_obs`` shows that the ``oracle`` observation flags
carry the same decision for their own thresholds, which is why they leak the task's answer.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from intersection_adapt.config import Scenario
from intersection_adapt.world import observation
from intersection_adapt.world.env import GO, CrossingEnv
from intersection_adapt.world.observation import IN_CROSSING


class GapExpert:
    """Go when the gap arriving at the crossing point is at least ``gap_px`` and the crossing
    fits in it (``CrossingEnv.gap_open``); otherwise stop. Once the ego has started to cross it
    keeps going.

    It reads the simulator's true state (``CrossingEnv.expert_action``), never the observation,
    so it works for any threshold. For a threshold that has an observation flag its decision
    equals that flag (a test checks this).
    """

    def __init__(self, gap_px: float):
        if not gap_px > 0:
            raise ValueError(f"gap_px must be positive, not {gap_px!r}")
        self.gap_px = float(gap_px)

    def act(self, env: gym.Env) -> int:
        """The expert's action in ``env``'s current state (``env`` may be wrapped)."""
        crossing: CrossingEnv = env.unwrapped  # type: ignore[assignment]
        return crossing.expert_action(self.gap_px)


def expert_from_obs(obs: np.ndarray, scenario: Scenario, gap_px: float) -> np.ndarray:
    """The expert's actions read off observations, shape ``(n,)`` for ``obs`` of ``(n, d)``.

    The observation's flag for ``gap_px`` and its in-crossing flag carry exactly the expert's
    decision (``GapExpert.act``), so learners can query the expert without the env's state.

    Raises:
        ValueError: ``gap_px`` is not one of the scenario's ``flag_gaps_px``.
    """
    if float(gap_px) not in scenario.flag_gaps_px:
        raise ValueError(f"the observation has no flag for {gap_px} px: {scenario.flag_gaps_px}")
    flag = observation.flag_column(scenario, scenario.flag_gaps_px.index(float(gap_px)))
    inside = observation.ego_column(scenario, IN_CROSSING)
    obs = np.atleast_2d(obs)
    return ((obs[:, inside] > 0.5) | (obs[:, flag] > 0.5)).astype(np.int64) * GO
