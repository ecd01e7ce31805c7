"""Scenario files -> frozen dataclasses: the one path by which settings enter the study.

A scenario is a TOML file in ``scenarios/``. It is read with ``tomllib`` and merged *deeply* over
the dataclass defaults (a nested table replaces only the keys it names); ``extends = "NAME"``
merges the file over another scenario first. Unknown keys and values of the wrong type are
errors naming the key and the file.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the problem."""


def _finite(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not math.isfinite(value):
            raise ValueError(f"'{name}' must be a finite number, not {value!r}")


def _positive(obj: Any, *names: str) -> None:
    _finite(obj, *names)
    for name in names:
        if not getattr(obj, name) > 0:
            raise ValueError(f"'{name}' must be positive, not {getattr(obj, name)!r}")


def _at_least(obj: Any, low: float, *names: str) -> None:
    _finite(obj, *names)
    for name in names:
        if not getattr(obj, name) >= low:
            raise ValueError(f"'{name}' must be at least {low:g}, not {getattr(obj, name)!r}")


def _fraction(obj: Any, *names: str) -> None:
    _finite(obj, *names)
    for name in names:
        if not 0.0 <= getattr(obj, name) <= 1.0:
            raise ValueError(f"'{name}' must be in [0, 1], not {getattr(obj, name)!r}")


def _regime(obj: Any, name: str) -> None:
    from intersection_adapt.agents.regimes import parse_regime

    parse_regime(getattr(obj, name))


@dataclass(frozen=True)
class SceneConfig:
    """The crossing: two perpendicular one-way lanes, the ego's and the ado traffic's.

    World coordinates are metres with highway-env's screen convention (y grows downwards). The ado
    lane runs along x = 0 towards +y; the ego lane along y = 0 towards +x.
    """

    px_per_m: float = 5.0  # render scale [px/m]; the gap rules are in these pixels
    lane_width_m: float = 4.0
    ado_lane_length_m: float = 100.0  # centred on the crossing
    ego_lane_length_m: float = 60.0  # centred on the crossing
    stop_line_gap_m: float = 1.0  # ego front bumper to the ado lane's edge at the start
    ego_go_speed_mps: float = 11.0  # the "go" action's fixed speed
    ado_speed_mps: float = 9.0  # ado target (and initial) speed
    headway_min_m: float = 10.0  # ado headways, centre to centre, uniform in [min, max]
    headway_max_m: float = 30.0
    # Free cars (Cowan's M3 headway model): this share of headways is instead
    # long_headway_min_m + an exponential excess of mean long_headway_mean_m, capped at
    # long_headway_max_m. At share 0 (every shipped scenario but the family) it is never drawn.
    long_headway_share: float = 0.0
    long_headway_min_m: float = 16.0
    long_headway_mean_m: float = 14.0  # mean of the exponential excess over the minimum
    long_headway_max_m: float = 50.0
    idm_distance_wanted_m: float = 6.0  # ado IDM jam distance, centre to centre
    idm_time_wanted_s: float = 0.5  # ado IDM time headway
    max_duration_s: float = 60.0  # frozen after this long without crossing
    simulation_hz: int = 15
    policy_hz: int = 5
    observed_ado: int = 10  # ado cars in the observation
    observation_range_m: float = 60.0  # positions are divided by this
    fast: bool = True  # targeted overrides of highway-env's generic code paths (same dynamics)

    def __post_init__(self) -> None:
        _positive(
            self,
            "px_per_m",
            "lane_width_m",
            "ado_lane_length_m",
            "ego_lane_length_m",
            "ego_go_speed_mps",
            "ado_speed_mps",
            "headway_min_m",
            "headway_max_m",
            "idm_distance_wanted_m",
            "idm_time_wanted_s",
            "max_duration_s",
            "simulation_hz",
            "policy_hz",
            "observed_ado",
            "observation_range_m",
        )
        _at_least(self, 0.0, "stop_line_gap_m")
        _positive(self, "long_headway_min_m", "long_headway_mean_m", "long_headway_max_m")
        _fraction(self, "long_headway_share")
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
class RuleConfig:
    """The crossing rule: the smallest gap the ego may pass through."""

    gap_px: float = 80.0

    def __post_init__(self) -> None:
        _positive(self, "gap_px")


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward table (its Experiment 2 figure), in the paper's units."""

    safe_crossing: float = 3000.0
    unsafe_crossing: float = -9500.0
    collision: float = -9500.0
    frozen: float = -20000.0
    progress_step: float = -1.0
    no_progress_step: float = -6.0
    scale: float = 1.0  # multiplies every reward given to a learner; reports stay unscaled

    def __post_init__(self) -> None:
        _finite(
            self,
            "safe_crossing",
            "unsafe_crossing",
            "collision",
            "frozen",
            "progress_step",
            "no_progress_step",
        )
        _positive(self, "scale")


@dataclass(frozen=True)
class ExpertConfig:
    """The rule-based demonstrator."""

    safety_margin_m: float = 1.0  # clearance it keeps to every ado car's body

    def __post_init__(self) -> None:
        _at_least(self, 0.0, "safety_margin_m")


@dataclass(frozen=True)
class RenderConfig:
    screen_width_px: int = 600
    screen_height_px: int = 400

    def __post_init__(self) -> None:
        _positive(self, "screen_width_px", "screen_height_px")


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation episodes use seeds from ``seed_offset`` on: disjoint from training seeds.

    Test-while-train uses block ``curve_block`` (``curve_episodes`` fixed episodes); final
    figures use block 0 (the layout of every stream: ``intersection_adapt.seeds``).
    """

    seed_offset: int = 1_000_000
    curve_block: int = 1
    curve_episodes: int = 50
    final_episodes: int = 500
    target_accuracy: float = 0.9  # "steps to reach" and "settle at or above" this accuracy
    # The transfer metrics' robust criterion: an evaluation counts as at the target accuracy
    # when its Wilson 95% lower bound is at least this (0.85 over 200 episodes: >= 90% safe).
    settle_lower_bound: float = 0.85

    def __post_init__(self) -> None:
        from intersection_adapt import seeds

        low, high = 0, (1 << seeds.STREAM_BITS) - seeds.SEEDS_PER_BLOCK * seeds.MAX_SEED
        if not low <= self.seed_offset <= high:
            raise ValueError(
                f"'seed_offset' must be in [{low}, {high}] (below every training "
                f"stream), not {self.seed_offset}"
            )
        for name in ("curve_block",):
            seeds.check_seed(getattr(self, name), f"'{name}'")
        for name in ("curve_episodes", "final_episodes"):
            if not 1 <= getattr(self, name) <= seeds.SEEDS_PER_BLOCK:
                raise ValueError(
                    f"'{name}' must be in [1, {seeds.SEEDS_PER_BLOCK}], not {getattr(self, name)}"
                )
        _positive(self, "target_accuracy", "settle_lower_bound")
        _fraction(self, "target_accuracy", "settle_lower_bound")


@dataclass(frozen=True)
class DQNConfig:
    """Stable-baselines3 DQN keyword arguments (the paper gives only the network)."""

    net_arch: tuple[int, ...] = (1024,)  # 16-1024-2, ReLU (SB3's default activation)
    learning_rate: float = 1e-4
    buffer_size: int = 100_000
    learning_starts: int = 1_000  # transitions before the first gradient step
    batch_size: int = 64
    gamma: float = 0.99
    train_freq: int = 4
    gradient_steps: int = 1
    target_update_interval: int = 1_000
    exploration_fraction: float = 0.1
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    max_grad_norm: float = 10.0
    loss: str = "huber"  # "huber" (SB3's) or "mse" (the paper's)
    fused_adam: bool = True  # torch's fused CPU Adam kernel (the same update, one pass)

    def __post_init__(self) -> None:
        if self.loss not in ("huber", "mse"):
            raise ValueError(f"dqn.loss must be 'huber' or 'mse', not {self.loss!r}")
        if not self.net_arch or any(n < 1 for n in self.net_arch):
            raise ValueError(f"'net_arch' must list positive layer sizes, not {self.net_arch}")
        _positive(
            self,
            "learning_rate",
            "buffer_size",
            "batch_size",
            "train_freq",
            "gradient_steps",
            "target_update_interval",
            "exploration_fraction",
            "max_grad_norm",
        )
        _at_least(self, 0, "learning_starts")
        _fraction(
            self,
            "gamma",
            "exploration_fraction",
            "exploration_initial_eps",
            "exploration_final_eps",
        )


FLAG_MODES = ("oracle", "paper", "none")


@dataclass(frozen=True)
class ObservationConfig:
    """What the observation's threshold inputs say (one per ``flag_gaps_px`` threshold).

    ``oracle``: "going now enters a gap of at least G px and the crossing fits", the expert's
    own decision (the shipped bases were trained on it). ``paper``: the paper's literal
    feature, "the two ado cars on either side of the ego's path (the last one past it and the
    next one to arrive) are at least G px apart, centre to centre, now", with no prediction of
    the ego's motion. ``none``: no threshold inputs at all.
    """

    flags: str = "oracle"

    def __post_init__(self) -> None:
        if self.flags not in FLAG_MODES:
            raise ValueError(f"observation.flags must be one of {FLAG_MODES}, not {self.flags!r}")


@dataclass(frozen=True)
class SimConfig:
    """Which simulator trains and evaluates (the highway-env env always records videos).

    ``batched``: ``n_envs`` scenes in numpy (``world/batched.py``), equal to the highway-env
    scene; SB3 then takes one VecEnv step per ``n_envs`` transitions, with ``train_freq`` 1 and
    ``n_envs * gradient_steps / train_freq`` gradient steps per VecEnv step, so that the number
    of gradient steps per transition is the ``[dqn]`` table's. ``highway``: one highway-env env,
    the reference path.
    """

    backend: str = "batched"
    n_envs: int = 20  # scenes stepped together (a divisor of every evaluation interval)

    def __post_init__(self) -> None:
        if self.backend not in ("batched", "highway"):
            raise ValueError(f"sim.backend must be 'batched' or 'highway', not {self.backend!r}")
        _positive(self, "n_envs")


@dataclass(frozen=True)
class TrainConfig:
    """Base DQN training by Q-learning."""

    regime: str = "random+expert"  # the paper's: random and expert actions in alternate episodes
    steps: int = 60_000
    eval_every_steps: int = 5_000

    def __post_init__(self) -> None:
        _regime(self, "regime")
        _positive(self, "steps", "eval_every_steps")


@dataclass(frozen=True)
class BCConfig:
    """Behaviour cloning into the same network, saved as a DQN checkpoint."""

    episodes: int = 400  # roll-outs collected for the dataset, in ``rounds`` equal parts
    rounds: int = 8  # after each part: train, then evaluate (the curve's points)
    epochs_per_round: int = 5  # passes over the whole dataset so far, per round
    perturb_prob: float = 0.3  # per step, a perturbed roll-out acts at random instead
    perturbed_fraction: float = 0.5  # of the roll-outs are perturbed; the rest follow the expert
    batch_size: int = 256
    learning_rate: float = 1e-3
    target: str = "onehot"  # "onehot" (MSE on one-hot expert actions, the paper's) or "ce"

    def __post_init__(self) -> None:
        if self.target not in ("onehot", "ce"):
            raise ValueError(f"bc.target must be 'onehot' or 'ce', not {self.target!r}")
        _positive(self, "episodes", "rounds", "epochs_per_round", "batch_size", "learning_rate")
        _fraction(self, "perturb_prob", "perturbed_fraction")
        if self.rounds > self.episodes:
            raise ValueError(
                f"'rounds' ({self.rounds}) must not exceed 'episodes' ({self.episodes})"
            )


@dataclass(frozen=True)
class AdaptConfig:
    """Retraining a base on the target rule with deep Q-learning."""

    regime: str = "policy+expert"  # on-policy and expert-demonstration episodes alternate
    steps: int = 50_000
    exploration_eps: float = 0.05  # constant epsilon of on-policy episodes (no restart at 1.0)
    learning_starts: int = 1_000
    eval_every_steps: int = 2_500

    def __post_init__(self) -> None:
        _regime(self, "regime")
        _positive(self, "steps", "eval_every_steps")
        _at_least(self, 0, "learning_starts")
        _fraction(self, "exploration_eps")


@dataclass(frozen=True)
class StudyConfig:
    """The multi-seed study's Monte-Carlo Q estimate."""

    q_block: int = 2  # evaluation block whose episodes provide the sampled states
    q_episodes: int = 6  # episodes per source (expert and random)
    q_every: int = 3  # keep every k-th state
    q_rollouts: int = 10  # futures per (state, action)

    def __post_init__(self) -> None:
        from intersection_adapt.seeds import check_seed

        check_seed(self.q_block, "'q_block'")
        _positive(self, "q_episodes", "q_every", "q_rollouts")


@dataclass(frozen=True)
class TransferStudyConfig:
    """The transfer study of a task family (``analysis/study.py``, ``--design transfer``).

    Headline: every base of ``bases`` x every mode of ``modes`` x every target of
    ``targets_px``, retrained with ``regime``, for every seed. Ablation: the bases of
    ``ablation_bases`` in ``ablation_mode`` to ``ablation_target_px`` under each regime of
    ``ablation_regimes``, for the first ``ablation_seeds`` seeds.
    Bases come from the shipped checkpoints of the family (``bases_folder``); every run's budget
    is ``[adapt] steps``; a base's transfer ratio is against scratch of the same seed, mode
    and target (scratch runs first).
    """

    modes: tuple[str, ...] = ("paper", "none")
    targets_px: tuple[float, ...] = (120.0, 160.0)
    bases: tuple[str, ...] = ("dqn", "bc", "scratch")
    regime: str = "policy+expert"
    ablation_bases: tuple[str, ...] = ("dqn", "bc")
    ablation_mode: str = "paper"
    ablation_target_px: float = 120.0
    ablation_regimes: tuple[str, ...] = ("policy", "random+expert")
    ablation_seeds: int = 5  # the ablation runs on the study's first this-many seeds

    def __post_init__(self) -> None:
        _positive(self, "ablation_seeds")
        for mode in (*self.modes, self.ablation_mode):
            if mode not in FLAG_MODES:
                raise ValueError(f"transfer_study modes must be in {FLAG_MODES}, not {mode!r}")
        for base in (*self.bases, *self.ablation_bases):
            if base not in ("dqn", "bc", "scratch"):
                raise ValueError(f"transfer_study bases must be dqn, bc or scratch, not {base!r}")
        if any(
            not (math.isfinite(g) and g > 0) for g in (*self.targets_px, self.ablation_target_px)
        ):
            raise ValueError("transfer_study targets must be positive numbers of pixels")
        for regime in (self.regime, *self.ablation_regimes):
            from intersection_adapt.agents.regimes import parse_regime

            parse_regime(regime)


@dataclass(frozen=True)
class DoseStudyConfig:
    """The crossing's dose-response study (``analysis/study.py``, ``--design dose``;
    docs/dose.md): bases of three kinds, their Q error against a Monte-Carlo ground truth, and
    their adaptation to ``target_px`` with ``[adapt]``, once per study seed.

    Kinds: ``dqn-budget`` (snapshots at ``ladder_steps`` of one DQN run per ``ladder_seeds``),
    ``dqn-regime`` (a ``regime_steps`` run per regime and seed) and ``bc-q`` (a fresh network
    regressed onto Monte-Carlo Q-values of the expert at ``bcq_states`` states, per seed).
    Ground truth: ``gt_states_per_source`` states from each of ``gt_sources`` (``expert``,
    ``target-expert``, ``random`` or a base's label), every (state, action) under the source
    and the target rule, with roll-outs doubled from ``gt_rollouts`` until its standard error is
    below ``gt_se_share`` of the rule's spread of values (at most ``gt_max_rollouts``).
    """

    target_px: float = 120.0
    ladder_seeds: tuple[int, ...] = (0, 1)
    ladder_steps: tuple[int, ...] = (25_000, 50_000, 100_000, 200_000, 300_000, 400_000)
    regimes: tuple[str, ...] = ("policy", "random+expert", "policy+expert", "random+policy")
    regime_seeds: tuple[int, ...] = (0, 1)
    regime_steps: int = 150_000
    bcq_seeds: tuple[int, ...] = (0, 1)
    bcq_states: tuple[int, ...] = (250, 500, 1000, 2000, 4000, 8000)
    bcq_epochs: int = 40  # passes over each dataset
    bcq_rollouts: int = 4  # Monte-Carlo futures per (state, action) of a label
    gt_block: int = 6  # evaluation block whose episodes provide the ground truth's states
    gt_states_per_source: int = 100
    gt_sources: tuple[str, ...] = (
        "expert",
        "target-expert",
        "random",
        "dqn-budget/seed0/steps25000",
        "dqn-budget/seed0/steps400000",
        "dqn-regime/policy/seed0",
    )
    gt_keep_prob: float = 0.2  # each live state of a source's episodes is kept with this chance
    gt_rollouts: int = 32
    gt_max_rollouts: int = 1024
    gt_se_share: float = 0.05

    def __post_init__(self) -> None:
        from intersection_adapt.agents.regimes import parse_regime

        _positive(
            self,
            "target_px",
            "regime_steps",
            "bcq_epochs",
            "bcq_rollouts",
            "gt_states_per_source",
            "gt_rollouts",
            "gt_max_rollouts",
            "gt_se_share",
            "gt_keep_prob",
        )
        _fraction(self, "gt_keep_prob")
        for name in ("ladder_seeds", "ladder_steps", "regimes", "regime_seeds", "bcq_seeds"):
            if not getattr(self, name):
                raise ValueError(f"dose_study.{name} must not be empty")
        for name in ("ladder_steps", "bcq_states"):
            values = getattr(self, name)
            if any(v <= 0 for v in values) or list(values) != sorted(set(values)):
                raise ValueError(f"dose_study.{name} must be increasing positive numbers")
        from intersection_adapt.seeds import check_seed

        check_seed(self.gt_block, "'dose_study.gt_block'")
        for name in ("ladder_seeds", "regime_seeds", "bcq_seeds"):
            for seed in getattr(self, name):
                check_seed(seed, f"'dose_study.{name}'")
        if self.gt_max_rollouts < self.gt_rollouts or self.gt_rollouts < 2:
            raise ValueError("dose_study needs 2 <= gt_rollouts <= gt_max_rollouts")
        for regime in self.regimes:
            parse_regime(regime)


@dataclass(frozen=True)
class Scenario:
    """Everything one run needs to know about its world and rule."""

    name: str = "default"
    description: str = ""
    scene: SceneConfig = field(default_factory=SceneConfig)
    rule: RuleConfig = field(default_factory=RuleConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    evaluation: EvalConfig = field(default_factory=EvalConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    adapt: AdaptConfig = field(default_factory=AdaptConfig)
    study: StudyConfig = field(default_factory=StudyConfig)
    transfer_study: TransferStudyConfig = field(default_factory=TransferStudyConfig)
    dose_study: DoseStudyConfig = field(default_factory=DoseStudyConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    flag_gaps_px: tuple[float, ...] = (80.0, 120.0)  # the observation's "gap of at least" flags
    bases_folder: str = ""  # the shipped bases of this world: checkpoints/<bases_folder>/

    def __post_init__(self) -> None:
        if self.bases_folder and not re.fullmatch(r"[A-Za-z0-9_-]+", self.bases_folder):
            raise ValueError(
                f"'bases_folder' must be a folder name of letters, digits, '-' and '_', "
                f"not {self.bases_folder!r}"
            )
        if any(not (math.isfinite(g) and g > 0) for g in self.flag_gaps_px):
            raise ValueError(f"'flag_gaps_px' must be positive numbers, not {self.flag_gaps_px}")
        n, d = self.sim.n_envs, self.dqn
        if self.sim.backend == "batched" and (n * d.gradient_steps) % d.train_freq:
            raise ValueError(
                f"sim.n_envs ({n}) x dqn.gradient_steps ({d.gradient_steps}) must be a multiple "
                f"of dqn.train_freq ({d.train_freq}) to keep the gradient steps per transition"
            )

    def with_gap(self, gap_px: float) -> Scenario:
        """The same scenario under another gap rule.

        Raises:
            ScenarioError: ``gap_px`` is not positive, or wider than any gap the ado stream
                spawns (``scene.largest_gap_px``), so that no crossing could succeed.
        """
        check_gap(self, gap_px)
        return dataclasses.replace(self, rule=RuleConfig(gap_px=float(gap_px)))

    @property
    def obs_size(self) -> int:
        """Observation length: the ado cars, 4 ego features, and the threshold inputs (none in
        ``none`` mode)."""
        flags = 0 if self.observation.flags == "none" else len(self.flag_gaps_px)
        return self.scene.observed_ado + 4 + flags

    def with_flags(self, mode: str | None) -> Scenario:
        """The same scenario with another observation mode (None: unchanged).

        Raises:
            ScenarioError: an unknown mode.
        """
        if mode is None:
            return self
        try:
            return dataclasses.replace(self, observation=ObservationConfig(flags=mode))
        except ValueError as err:
            raise ScenarioError(str(err)) from None

    def with_sim(self, backend: str | None) -> Scenario:
        """The same scenario on another simulator (``batched`` or ``highway``; None: unchanged).

        Raises:
            ScenarioError: an unknown backend, or scenes that break the gradient-step ratio.
        """
        if backend is None:
            return self
        try:
            return dataclasses.replace(self, sim=dataclasses.replace(self.sim, backend=backend))
        except ValueError as err:
            raise ScenarioError(str(err)) from None


def check_gap(scenario: Scenario, gap_px: float, what: str = "gap") -> float:
    """``gap_px`` if a rule (or an expert) at this threshold can be met in ``scenario``.

    Raises:
        ScenarioError: not a positive finite number, or above ``scene.largest_gap_px``.
    """
    gap = float(gap_px)
    if not (math.isfinite(gap) and gap > 0):
        raise ScenarioError(f"the {what} must be a positive number of pixels, not {gap_px!r}")
    largest = scenario.scene.largest_gap_px
    if gap > largest:
        raise ScenarioError(
            f"the {what} of {gap:g} px is wider than any gap scenario '{scenario.name}' spawns: "
            f"the largest reachable gap is {largest:g} px (largest headway "
            f"{scenario.scene.largest_headway_m:g} m x {scenario.scene.px_per_m:g} px/m)"
        )
    return gap


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A new dict: ``override`` merged into ``base``, recursing into nested dicts."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _check_type(value: Any, hint: Any, where: str, source: str) -> Any:
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{source}: '{where}' must be a number, not {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{source}: '{where}' must be a whole number, not {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{source}: '{where}' must be true or false, not {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{source}: '{where}' must be a string, not {value!r}")
        return value
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(hint):
            if option is type(None) and value is None:
                return None
            try:
                return _check_type(value, option, where, source)
            except ScenarioError as err:
                errors.append(err)
        raise errors[0]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ScenarioError(f"{source}: '{where}' must be a list, not {value!r}")
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        return tuple(_check_type(v, item, f"{where}[]", source) for v in value)
    raise TypeError(f"unsupported field type {hint!r} at {where}")


def build(cls: type, data: dict[str, Any], source: str, prefix: str = "") -> Any:
    """A frozen dataclass from a (merged) dict, rejecting unknown keys and wrong types."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ScenarioError(f"{source}: unknown key '{prefix}{unknown[0]}'")
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        where = f"{prefix}{name}"
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ScenarioError(f"{source}: '{where}' must be a table")
            kwargs[name] = build(hint, value, source, prefix=f"{where}.")
        else:
            kwargs[name] = _check_type(value, hint, where, source)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{source}: {err}") from None


def scenario_path(name_or_path: str | Path) -> Path:
    """``scenarios/NAME.toml`` for a bare name, else the path as given."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text:
        return Path(text)
    return SCENARIO_DIR / f"{text}.toml"


def _read(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    if path.resolve() in chain:
        raise ScenarioError(f"{path}: 'extends' loops back to itself")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{path}: not valid TOML ({err})") from None
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: 'extends' must be a scenario name")
    base = _read(
        scenario_path(parent) if "/" in parent else path.parent / f"{parent}.toml",
        (*chain, path.resolve()),
    )
    return deep_merge(base, data)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (``"gap80"``) or path.

    Raises:
        ScenarioError: the file is missing, not TOML, or has an unknown key or a wrong type.
    """
    path = scenario_path(name_or_path)
    data = _read(path)
    data.setdefault("name", path.stem)
    return build(Scenario, data, str(path))


def as_dict(obj: Any) -> dict[str, Any]:
    """A dataclass (scenario, config) as plain data, for run records."""
    return dataclasses.asdict(obj)
