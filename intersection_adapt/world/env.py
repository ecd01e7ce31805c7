"""The unprotected-crossing environment, its factory and its gymnasium registration.

``make_env`` is the only place highway-env environments are built; ``gymnasium.make(ENV_ID,
scenario=...)`` goes through it. Training uses its batched twin (``world/batched.py``), which a
test holds equal to this env; videos always come from this one.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ActionType
from highway_env.envs.common.observation import ObservationType

from intersection_adapt.config import Scenario, load_scenario
from intersection_adapt.world import observation
from intersection_adapt.world.gaps import Geometry, GoPrediction, gap_at_crossing, predict_go
from intersection_adapt.world.observation import (
    EGO_X,
    EGO_Y,
    FIRST_FLAG,
    IN_CROSSING,
    TO_FAR_SIDE,
)
from intersection_adapt.world.rules import GapRule
from intersection_adapt.world.scene import CrossingRoad, EgoVehicle

ENV_ID = "intersection_adapt/Crossing-v0"
STOP, GO = 0, 1
__all__ = ["EGO_X", "EGO_Y", "FIRST_FLAG", "GO", "IN_CROSSING", "STOP", "TO_FAR_SIDE"]


class StopGoAction(ActionType):
    """``Discrete(2)``: 0 = stop (speed 0), 1 = go at the scene's fixed speed."""

    def space(self) -> spaces.Discrete:
        return spaces.Discrete(2)

    @property
    def vehicle_class(self):
        return EgoVehicle

    def act(self, action: int) -> None:
        go = int(action) == GO
        self.controlled_vehicle.speed = self.env.scenario.scene.ego_go_speed_mps if go else 0.0

    def get_available_actions(self) -> list[int]:
        return [STOP, GO]


class CrossingObservation(ObservationType):
    """The paper's 16 features (for ``observed_ado = 10``), all in ``[-1, 1]``; see
    ``CrossingEnv``."""

    def space(self) -> spaces.Box:
        n, (low, high) = self.env.obs_size, observation.bounds(self.env.scenario)
        return spaces.Box(low=low, high=high, shape=(n,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        return self.env.features()


class CrossingEnv(AbstractEnv):
    """An ego car crosses a perpendicular one-way lane whose traffic has the right of way.

    The ado lane runs top to bottom on screen (x = 0, cars move towards +y) with a continuing
    stream of highway-env IDM cars at random headways; they follow each other, never yield and
    never brake for the ego. The ego waits on the horizontal lane (y = 0) with its front bumper
    ``stop_line_gap_m`` before the ado lane, and crosses left to right. Rewards come from the
    rule wrapper (``intersection_adapt.rules.GapRule``); this env's own reward is always 0.

    Action Space:
        ``Discrete(2)``: 0 = stop (speed set to 0), 1 = go (speed set to ``ego_go_speed_mps``).

    Observation:
        ``Box(-1, 1, (observed_ado + 6,), float32)``; with 10 ado cars, 16 floats:

        - 0..9: ``y / observation_range_m`` of the ``observed_ado`` ado cars nearest the
          crossing (smallest ``|y|``), in ascending ``y`` (upstream first), clipped to
          ``[-1, 1]``; missing cars are padded with ``1.0`` (a car far past the crossing).
        - 10: ego ``x / observation_range_m``; 11: ego ``y / observation_range_m`` (always 0).
        - 12: distance left until the ego's rear bumper is past the far side, divided by the
          whole crossing distance from the start (1 at the start, 0 when crossed).
        - 13: 1 while the ego's body overlaps the ado lane, else 0.
        - 14, 15: 1 if "a gap of at least 80 px (then 120 px) is at the crossing point": going
          now at the fixed speed, the ego would enter the ado lane in a gap of at least that size
          *and* the crossing fits (no ado body within ``expert.safety_margin_m`` of the ego's
          body while it crosses, with the ado cars extrapolated at their current speed and
          acceleration). The thresholds are ``scene.flag_gaps_px``.

    The gap:
        The centre-to-centre distance along the ado lane between the two consecutive ado cars
        past and before the ego's path at the simulation frame when the ego's front bumper
        enters the ado lane (``info["gap_px"]``, in pixels of ``px_per_m``; None before that;
        ``inf`` if no car is on one side).

    Termination:
        ``crossed`` (rear bumper past the far side of the ado lane), ``crashed`` (collision with
        an ado car), or ``frozen`` (``max_duration_s`` elapsed without either): all terminal,
        ``truncated`` is always False. ``info`` holds these flags on every step, plus
        ``gap_px``, ``progress`` (the ego moved this step) and ``in_crossing``.
    """

    def __init__(self, scenario: Scenario | None = None, render_mode: str | None = None):
        self.scenario = scenario or load_scenario("gap80")
        scene = self.scenario.scene
        self.geometry = Geometry.from_scene(scene)
        self.obs_size = observation.size(self.scenario)
        self._crossing_length_m = self.geometry.crossed_x_m - self.geometry.ego_start_x_m
        self._last_x = self.geometry.ego_start_x_m
        super().__init__(config=self._highway_config(), render_mode=render_mode)

    def _highway_config(self) -> dict[str, Any]:
        scene, render = self.scenario.scene, self.scenario.render
        return {
            "simulation_frequency": scene.simulation_hz,
            "policy_frequency": scene.policy_hz,
            "screen_width": render.screen_width_px,
            "screen_height": render.screen_height_px,
            "scaling": scene.px_per_m,
            "centering_position": [0.5, 0.5],
        }

    def define_spaces(self) -> None:
        self.observation_type = CrossingObservation(self)
        self.action_type = StopGoAction(self)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    def _reset(self) -> None:
        self.road = CrossingRoad(self.scenario.scene, self.geometry, self.np_random)
        self.vehicle = self.road.place_ego()
        self.road.fill_ado_lane()
        self._last_x = self.vehicle.position[0]
        self._progress = False

    def _simulate(self, action=None) -> None:
        self._last_x = float(self.vehicle.position[0])
        super()._simulate(action)
        self._progress = float(self.vehicle.position[0]) > self._last_x + 1e-9

    # --- state --------------------------------------------------------------------------------
    @property
    def crossed(self) -> bool:
        return bool(self.vehicle.position[0] >= self.geometry.crossed_x_m)

    @property
    def crashed(self) -> bool:
        return bool(self.vehicle.crashed)

    @property
    def frozen(self) -> bool:
        limit = self.scenario.scene.max_duration_s - 1e-9
        return bool(self.time >= limit and not self.crossed and not self.crashed)

    @property
    def waiting(self) -> bool:
        """The ego has not moved from the line (where the expert decides from the gap)."""
        return bool(self.vehicle.position[0] <= self.geometry.ego_start_x_m + 1e-6)

    @property
    def in_crossing(self) -> bool:
        x, g = float(self.vehicle.position[0]), self.geometry
        return bool(abs(x) < g.half_lane_m + g.car_length_m / 2)

    @property
    def gap_px(self) -> float | None:
        gap = self.road.entry_gap_m
        return None if gap is None else gap * self.scenario.scene.px_per_m

    def predict_go(self) -> GoPrediction:
        """What happens if the ego goes now (see ``intersection_adapt.gaps.predict_go``)."""
        y, v, a = self.road.ado_state()
        scene = self.scenario.scene
        return predict_go(
            float(self.vehicle.position[0]),
            y,
            v,
            a,
            scene.ego_go_speed_mps,
            self.geometry,
            self.scenario.expert.safety_margin_m,
            1.0 / scene.simulation_hz,
        )

    def gap_open(self, gap_px: float, prediction: GoPrediction | None = None) -> bool:
        """Going now enters a gap of at least ``gap_px`` pixels and the crossing fits."""
        p = prediction or self.predict_go()
        return p.fits and p.gap_m * self.scenario.scene.px_per_m >= gap_px

    def expert_action(self, gap_px: float) -> int:
        """The rule-based expert's action for threshold ``gap_px`` [px], from the true state.

        Go once the ego has started or is in the crossing; otherwise go exactly when
        ``gap_open(gap_px)``. Any threshold works: nothing here reads the observation.
        (``VecEnv.env_method("expert_action", G)`` reaches it through the wrappers.)
        """
        if not self.waiting or self.in_crossing:
            return GO
        return GO if self.gap_open(gap_px) else STOP

    def features(self) -> np.ndarray:
        """The observation (see the class docstring), shape ``(obs_size,)``, float32."""
        scene = self.scenario.scene
        r = scene.observation_range_m
        out = np.ones(self.obs_size, dtype=np.float32)
        y = np.array([c.position[1] for c in self.road.ado])
        if y.size:
            near = np.sort(y[np.argsort(np.abs(y), kind="stable")[: scene.observed_ado]])
            out[: near.size] = np.clip(near / r, -1.0, 1.0)
        k = scene.observed_ado
        x = float(self.vehicle.position[0])
        out[k + EGO_X] = np.clip(x / r, -1.0, 1.0)
        out[k + EGO_Y] = np.clip(self.vehicle.position[1] / r, -1.0, 1.0)
        left = max(0.0, self.geometry.crossed_x_m - x) / self._crossing_length_m
        out[k + TO_FAR_SIDE] = min(1.0, left)
        out[k + IN_CROSSING] = float(self.in_crossing)
        observation.write_flags(out, self.scenario, self._oracle_flag, self.gap_now_px)
        return observation.standardise(out, self.scenario)

    def _oracle_flag(self):
        """``gap -> 1.0 if going now enters a gap of at least gap and fits`` (one prediction)."""
        prediction = self.predict_go()
        return lambda g: float(self.gap_open(g, prediction))

    def gap_now_px(self) -> float:
        """The gap at the ego's path now [px]: centre to centre between the last ado car past
        it (smallest ``y >= 0``) and the next one to arrive (largest ``y < 0``); ``inf`` if a
        side has no car. The ``paper`` observation's feature: no prediction of anyone's motion."""
        y = np.array([c.position[1] for c in self.road.ado])
        return gap_at_crossing(y) * self.scenario.scene.px_per_m

    # --- gymnasium ----------------------------------------------------------------------------
    def _reward(self, action) -> float:
        return 0.0

    def _is_terminated(self) -> bool:
        return self.crossed or self.crashed or self.frozen

    def _is_truncated(self) -> bool:
        return False

    def _info(self, obs, action=None) -> dict[str, Any]:
        return {
            "crossed": self.crossed,
            "crashed": self.crashed,
            "frozen": self.frozen,
            "gap_px": self.gap_px,
            "progress": bool(getattr(self, "_progress", False)),
            "in_crossing": self.in_crossing,
        }

    def render(self):
        frame = super().render()
        if self.viewer is not None and self.viewer.observer_vehicle is None:
            self.viewer.observer_vehicle = _FixedPoint()
            frame = super().render()
        return frame


class _FixedPoint:
    """Keeps the viewer centred on the crossing instead of following the ego."""

    position = np.zeros(2)


def make_env(
    scenario: Scenario | str = "gap80",
    render_mode: str | None = None,
    gap_px: float | None = None,
) -> gym.Env:
    """Build the crossing env wrapped in its gap rule.

    Args:
        scenario: a ``Scenario`` or a scenario name / path.
        render_mode: ``None`` or ``"rgb_array"`` (headless frames).
        gap_px: override the scenario's rule threshold [px].
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if gap_px is not None:
        scenario = scenario.with_gap(gap_px)
    env = CrossingEnv(scenario, render_mode=render_mode)
    rule = scenario.rule
    return GapRule(
        env, gap_px=rule.gap_px, rewards=scenario.rewards, patience_gaps=rule.patience_gaps
    )


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="intersection_adapt.world.env:make_env")
