"""The rule-based expert: it knows the gap threshold and the true state of the crossing."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from intersection_adapt.config import Scenario
from intersection_adapt.env import FIRST_FLAG, GO, IN_CROSSING, STOP, CrossingEnv


class GapExpert:
    """Go when the gap arriving at the crossing point is at least ``gap_px`` and the crossing
    fits in it (``CrossingEnv.gap_open``); otherwise stop. Once the ego has started to cross it
    keeps going.

    Its decision equals the observation's flag for the same threshold, so a policy that reads
    the observation can match it exactly (a test checks this).
    """

    def __init__(self, gap_px: float):
        if not gap_px > 0:
            raise ValueError(f"gap_px must be positive, not {gap_px!r}")
        self.gap_px = float(gap_px)

    def act(self, env: gym.Env) -> int:
        """The expert's action in ``env``'s current state (``env`` may be wrapped)."""
        crossing: CrossingEnv = env.unwrapped  # type: ignore[assignment]
        started = crossing.vehicle.position[0] > crossing.geometry.ego_start_x_m + 1e-6
        if started or crossing.in_crossing:
            return GO
        return GO if crossing.gap_open(self.gap_px) else STOP


def expert_from_obs(obs: np.ndarray, scenario: Scenario, gap_px: float) -> np.ndarray:
    """The expert's actions read off observations, shape ``(n,)`` for ``obs`` of ``(n, d)``.

    The observation's flag for ``gap_px`` and its in-crossing flag carry exactly the expert's
    decision (``GapExpert.act``), so learners can query the expert without the env's state.

    Raises:
        ValueError: ``gap_px`` is not one of the scenario's ``flag_gaps_px``.
    """
    if float(gap_px) not in scenario.flag_gaps_px:
        raise ValueError(f"the observation has no flag for {gap_px} px: {scenario.flag_gaps_px}")
    k = scenario.scene.observed_ado
    flag = k + FIRST_FLAG + scenario.flag_gaps_px.index(float(gap_px))
    obs = np.atleast_2d(obs)
    return ((obs[:, k + IN_CROSSING] > 0.5) | (obs[:, flag] > 0.5)).astype(np.int64) * GO
