"""The rule-based expert: it knows the gap threshold and the true state of the crossing."""

from __future__ import annotations

import gymnasium as gym

from intersection_adapt.env import GO, STOP, CrossingEnv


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
