"""The world's settings: the scene, the gap rule, the rewards, the expert, the renderer, the
observation (its mode and flag gaps) and the simulator, each a frozen table of the scenario."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intersection_adapt.config.fields import (
    Checked,
    _stats_file,
    stats_modes,
)
from intersection_adapt.config.loader import (
    at_least,
    checked,
    finite,
    fraction,
    positive,
)
from intersection_adapt.vocab import Backend, FlagMode


@dataclass(frozen=True)
class SceneConfig(Checked):
    """The crossing: two perpendicular one-way lanes, the ego's and the ado traffic's.

    World coordinates are metres with highway-env's screen convention (y grows downwards). The ado
    lane runs along x = 0 towards +y; the ego lane along y = 0 towards +x.
    """

    px_per_m: float = checked(5.0, positive)  # render scale [px/m]; the gap rules are in these
    lane_width_m: float = checked(4.0, positive)
    ado_lane_length_m: float = checked(100.0, positive)  # centred on the crossing
    ego_lane_length_m: float = checked(60.0, positive)  # centred on the crossing
    stop_line_gap_m: float = checked(1.0, at_least(0.0))  # ego bumper to the ado lane's edge
    ego_go_speed_mps: float = checked(11.0, positive)  # the "go" action's fixed speed
    ado_speed_mps: float = checked(9.0, positive)  # ado target (and initial) speed
    headway_min_m: float = checked(10.0, positive)  # ado headways, centre to centre, uniform
    headway_max_m: float = checked(30.0, positive)
    # Free cars (Cowan's M3 headway model): this share of headways is instead
    # long_headway_min_m + an exponential excess of mean long_headway_mean_m, capped at
    # long_headway_max_m. At share 0 (every shipped scenario but the family) it is never drawn.
    long_headway_share: float = checked(0.0, fraction)
    long_headway_min_m: float = checked(16.0, positive)
    long_headway_mean_m: float = checked(14.0, positive)  # mean of the exponential excess
    long_headway_max_m: float = checked(50.0, positive)
    idm_distance_wanted_m: float = checked(6.0, positive)  # ado IDM jam distance
    idm_time_wanted_s: float = checked(0.5, positive)  # ado IDM time headway
    max_duration_s: float = checked(60.0, positive)  # frozen after this long without crossing
    simulation_hz: int = checked(15, positive)
    policy_hz: int = checked(5, positive)
    observed_ado: int = checked(10, positive)  # ado cars in the observation
    observation_range_m: float = checked(60.0, positive)  # positions are divided by this
    fast: bool = True  # targeted overrides of highway-env's generic code paths (same dynamics)

    def check(self) -> None:
        for low, high in (
            ("headway_min_m", "headway_max_m"),
            ("long_headway_min_m", "long_headway_max_m"),
        ):
            if getattr(self, low) > getattr(self, high):
                raise ValueError(
                    f"'{low}' ({getattr(self, low):g}) must not exceed "
                    f"'{high}' ({getattr(self, high):g})"
                )
        if self.simulation_hz % self.policy_hz:
            raise ValueError(
                f"'simulation_hz' ({self.simulation_hz}) must be a multiple of "
                f"'policy_hz' ({self.policy_hz})"
            )

    @property
    def largest_headway_m(self) -> float:
        """The widest headway the ado stream spawns [m]."""
        if self.long_headway_share > 0:
            return max(self.headway_max_m, self.long_headway_max_m)
        return self.headway_max_m

    @property
    def largest_gap_px(self) -> float:
        """The widest gap the ado stream spawns [px]: ``largest_headway_m`` in pixels."""
        return self.largest_headway_m * self.px_per_m

    def draw_headway(self, rng: np.random.Generator) -> float:
        """One headway [m]: a bunched car's, uniform in ``[headway_min_m, headway_max_m]``; or,
        with probability ``long_headway_share``, a free car's, ``long_headway_min_m`` plus an
        exponential of mean ``long_headway_mean_m``, capped at ``long_headway_max_m``
        (platoons with occasional long gaps). At share 0 it draws exactly one number per
        headway, as the shipped scenarios always have."""
        if self.long_headway_share > 0 and rng.uniform() < self.long_headway_share:
            excess = rng.exponential(self.long_headway_mean_m)
            return float(min(self.long_headway_max_m, self.long_headway_min_m + excess))
        return float(rng.uniform(self.headway_min_m, self.headway_max_m))


@dataclass(frozen=True)
class RuleConfig(Checked):
    """The crossing rule: the smallest gap the ego may pass through, and how many acceptable
    gaps it may let pass.

    An acceptable gap is a maximal run of policy steps, while the ego waits at the line, in
    which the rule's true-state expert would go (``gap_open(gap_px)``); it is rejected when the
    run ends with the ego still waiting. With ``patience_gaps = k > 0`` the ego's k-th
    rejection ends the episode ``frozen`` (the paper's frozen penalty); 0 turns it off.
    """

    gap_px: float = checked(80.0, positive)
    patience_gaps: int = checked(0, at_least(0))


@dataclass(frozen=True)
class RewardConfig(Checked):
    """The paper's reward table (its Experiment 2 figure), in the paper's units."""

    safe_crossing: float = checked(3000.0, finite)
    unsafe_crossing: float = checked(-9500.0, finite)
    collision: float = checked(-9500.0, finite)
    frozen: float = checked(-20000.0, finite)
    progress_step: float = checked(-1.0, finite)
    no_progress_step: float = checked(-6.0, finite)
    scale: float = checked(1.0, positive)  # multiplies every reward given to a learner


@dataclass(frozen=True)
class ExpertConfig(Checked):
    """The rule-based demonstrator."""

    safety_margin_m: float = checked(1.0, at_least(0.0))  # clearance to every ado car's body


@dataclass(frozen=True)
class RenderConfig(Checked):
    screen_width_px: int = checked(600, positive)
    screen_height_px: int = checked(400, positive)


@dataclass(frozen=True)
class ObservationConfig(Checked):
    """What the observation's threshold inputs say (one per ``flag_gaps_px`` threshold;
    ``vocab.FlagMode``, laid out by ``world/observation.py``).

    ``oracle``: "going now enters a gap of at least G px and the crossing fits", the expert's
    own decision (the shipped bases were trained on it). ``paper``: the paper's literal
    feature, "the two ado cars on either side of the ego's path (the last one past it and the
    next one to arrive) are at least G px apart, centre to centre, now", with no prediction of
    the ego's motion. ``none``: no threshold inputs at all. ``gaps``: the gap sizes instead.

    ``standardise``: a JSON file under ``scenarios/`` (empty: off) holding, per mode, a fixed
    offset and scale of every input (``world/observation.standardise``): each input is written
    as ``(x - offset) / scale`` where the observation is built, so every model stays a plain
    SB3 network of the standardised observation.
    """

    flags: FlagMode = FlagMode.ORACLE
    standardise: str = checked("", _stats_file)

    def check(self) -> None:
        if not self.standardise:
            return
        modes = stats_modes(self.standardise)
        if str(self.flags) not in modes:
            raise ValueError(
                f"standardise: scenarios/{self.standardise} holds no input statistics for mode "
                f"{self.flags} (it has {', '.join(modes) or 'no mode'})"
            )


@dataclass(frozen=True)
class SimConfig(Checked):
    """Which simulator trains and evaluates (the highway-env env always records videos).

    ``batched``: ``n_envs`` scenes in numpy (``world/batched.py``), equal to the highway-env
    scene; SB3 then takes one VecEnv step per ``n_envs`` transitions, with ``train_freq`` 1 and
    ``n_envs * gradient_steps / train_freq`` gradient steps per VecEnv step, so that the number
    of gradient steps per transition is the ``[dqn]`` table's. ``highway``: one highway-env env,
    the reference path.
    """

    backend: Backend = Backend.BATCHED
    n_envs: int = checked(20, positive)  # scenes stepped together (divides every eval interval)
    # a study's runs of one configuration trained together (agents/ensemble.py); 1: one by one
    ensemble_size: int = checked(8, positive)
