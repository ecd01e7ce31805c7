"""The scenario schema: every setting of the study, as frozen dataclasses with units in names.

A scenario is a TOML file in ``scenarios/``, read by ``config.loader`` and merged *deeply* over
these defaults (a nested table replaces only the keys it names); ``extends = "NAME"`` merges
the file over another scenario first (beside the file, else a shipped one). Each field
declares its checks (``checked``); cross-field checks stay in ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from intersection_adapt import seeds
from intersection_adapt.config.loader import (
    at_least,
    build,
    checked,
    each,
    finite,
    fraction,
    increasing,
    non_empty,
    one_of,
    positive,
    read,
    run_checks,
    shown,
)
from intersection_adapt.errors import ScenarioError
from intersection_adapt.provenance import ROOT
from intersection_adapt.vocab import Backend, BaseKind, FlagMode, Ladder, parse_regime

SCENARIO_DIR = ROOT / "scenarios"


def _stats_file(name: str, value: Any) -> None:
    """An input-statistics file under ``scenarios/`` (or empty)."""
    if not isinstance(value, str):
        raise ValueError(f"{name} must be a file name under scenarios/, not {value!r}")
    if value and not (SCENARIO_DIR / value).is_file():
        raise ValueError(f"{name}: no file scenarios/{value}")


def valid_regime(name: str, value: Any) -> None:
    """A behaviour regime name (``policy+expert``)."""
    parse_regime(value)


def valid_seed(name: str, value: Any) -> None:
    """A seed or block index in the seed layout (``intersection_adapt.seeds``)."""
    seeds.check_seed(value, f"'{name}'")


def block_size(name: str, value: Any) -> None:
    """A number of episodes that fits one evaluation block."""
    if not 1 <= value <= seeds.SEEDS_PER_BLOCK:
        raise ValueError(f"'{name}' must be in [1, {seeds.SEEDS_PER_BLOCK}], not {value}")


def valid_offset(name: str, value: Any) -> None:
    """Evaluation seeds start here, below every training stream."""
    low, high = 0, (1 << seeds.STREAM_BITS) - seeds.SEEDS_PER_BLOCK * seeds.MAX_SEED
    if not low <= value <= high:
        raise ValueError(
            f"'{name}' must be in [{low}, {high}] (below every training stream), not {value}"
        )


def valid_gap(name: str, value: Any) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"'{name}' must be positive numbers of pixels, not {value!r}")


def folder_name(name: str, value: Any) -> None:
    if value and not re.fullmatch(r"[A-Za-z0-9_-]+", value):
        raise ValueError(
            f"'{name}' must be a folder name of letters, digits, '-' and '_', not {value!r}"
        )


class Checked:
    """Runs the declared field checks, then the class's own cross-field ``check``."""

    def __post_init__(self) -> None:
        run_checks(self)
        self.check()

    def check(self) -> None:
        """Cross-field checks (none by default)."""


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
class EvalConfig(Checked):
    """Evaluation episodes use seeds from ``seed_offset`` on: disjoint from training seeds.

    Test-while-train uses block ``curve_block`` (``curve_episodes`` fixed episodes); final
    figures use block 0 (the layout of every stream: ``intersection_adapt.seeds``).
    """

    seed_offset: int = checked(1_000_000, valid_offset)
    curve_block: int = checked(1, valid_seed)
    curve_episodes: int = checked(50, block_size)
    final_episodes: int = checked(500, block_size)
    # "steps to reach" and "settle at or above" this accuracy
    target_accuracy: float = checked(0.9, positive, fraction)
    # The transfer metrics' robust criterion: an evaluation counts as at the target accuracy
    # when its Wilson 95% lower bound is at least this (0.85 over 200 episodes: >= 90% safe).
    settle_lower_bound: float = checked(0.85, positive, fraction)


@dataclass(frozen=True)
class DQNConfig(Checked):
    """Stable-baselines3 DQN keyword arguments (the paper gives only the network)."""

    net_arch: tuple[int, ...] = (1024,)  # 16-1024-2, ReLU (SB3's default activation)
    learning_rate: float = checked(1e-4, positive)
    buffer_size: int = checked(100_000, positive)
    learning_starts: int = checked(1_000, at_least(0))  # transitions before the first step
    batch_size: int = checked(64, positive)
    gamma: float = checked(0.99, fraction)
    train_freq: int = checked(4, positive)
    gradient_steps: int = checked(1, positive)
    target_update_interval: int = checked(1_000, positive)
    exploration_fraction: float = checked(0.1, positive, fraction)
    exploration_initial_eps: float = checked(1.0, fraction)
    exploration_final_eps: float = checked(0.05, fraction)
    max_grad_norm: float = checked(10.0, positive)
    loss: str = checked("huber", one_of("huber", "mse"))  # SB3's, or the paper's
    # learner variants (issue 43; off: SB3's DQN): double DQN's target (the online network
    # chooses the next action, the target network values it), and SB3's Polyak target update
    # (each copy moves the target by ``tau`` towards the online network; 1: a hard copy)
    double: bool = False
    tau: float = checked(1.0, positive, fraction)
    # n-step returns (SB3's ``n_steps``: up to n rewards, cut at an episode's end, then the
    # target network's value discounted by gamma**steps; 1: the 1-step target)
    n_steps: int = checked(1, positive)
    # on the ensemble path only (the SB3 loop refuses them): a dueling head (value plus
    # centred advantages, linear in the last features, so a member saves as a plain
    # ``Linear``), and the target network for evaluation (the curve, ``keep_best`` and the
    # saved Q-network: with ``tau`` < 1, an exponential average of the online network)
    dueling: bool = False
    evaluate_target: bool = False
    # DQfD's large-margin loss on demonstrations (Hester et al., AAAI 2018; ensemble path
    # only): on every replayed transition an expert episode collected, ``margin_weight``
    # times ``max_a [Q(s, a) + margin * (a != a_E)] - Q(s, a_E)`` is added to the TD loss
    # (0: off), so the expert's action is pushed ``margin`` above the other one
    margin_weight: float = checked(0.0, at_least(0))
    margin: float = checked(0.8, positive)
    fused_adam: bool = True  # torch's fused CPU Adam kernel (the same update, one pass)

    def check(self) -> None:
        if not self.net_arch or any(n < 1 for n in self.net_arch):
            raise ValueError(f"'net_arch' must list positive layer sizes, not {self.net_arch}")

    def ensemble_only(self) -> list[str]:
        """The settings on that SB3's own loop cannot train (``dueling``, ``evaluate_target``,
        ``margin_weight``)."""
        names = ("dueling", "evaluate_target", "margin_weight")
        return [name for name in names if getattr(self, name)]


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


@dataclass(frozen=True)
class TrainConfig(Checked):
    """Base DQN training by Q-learning."""

    # the paper's: random and expert actions in alternate episodes
    regime: str = checked("random+expert", valid_regime)
    steps: int = checked(60_000, positive)
    eval_every_steps: int = checked(5_000, positive)
    # the base is the network of the curve point with the highest accuracy (the latest among
    # ties), not the last one: the curve block chooses, the final evaluation's block judges
    keep_best: bool = False


@dataclass(frozen=True)
class BCConfig(Checked):
    """Behaviour cloning into the same network, saved as a DQN checkpoint."""

    episodes: int = checked(400, positive)  # roll-outs for the dataset, in ``rounds`` parts
    rounds: int = checked(8, positive)  # after each part: train, then evaluate (the curve)
    epochs_per_round: int = checked(5, positive)  # passes over the dataset so far, per round
    perturb_prob: float = checked(0.3, fraction)  # per step, a perturbed roll-out acts at random
    perturbed_fraction: float = checked(0.5, fraction)  # of the roll-outs; the rest are expert
    batch_size: int = checked(256, positive)
    learning_rate: float = checked(1e-3, positive)
    # "onehot" (MSE on one-hot expert actions, the paper's) or "ce"
    target: str = checked("onehot", one_of("onehot", "ce"))
    # DAgger (Ross et al., AISTATS 2011): after the first round, the roll-outs follow the
    # network trained so far (greedy, perturbed as above), every state still labelled by the
    # expert; false: every round follows the expert
    dagger: bool = False
    # weigh each state by n / (2 n_label), so that the rare "go" labels count as much as "stop"
    class_balanced: bool = False

    def check(self) -> None:
        if self.rounds > self.episodes:
            raise ValueError(
                f"'rounds' ({self.rounds}) must not exceed 'episodes' ({self.episodes})"
            )


@dataclass(frozen=True)
class AdaptConfig(Checked):
    """Retraining a base on the target rule with deep Q-learning."""

    # on-policy and expert-demonstration episodes alternate
    regime: str = checked("policy+expert", valid_regime)
    steps: int = checked(50_000, positive)
    # constant epsilon of on-policy episodes (no restart at 1.0)
    exploration_eps: float = checked(0.05, fraction)
    learning_starts: int = checked(1_000, at_least(0))
    eval_every_steps: int = checked(2_500, positive)


@dataclass(frozen=True)
class StudyConfig(Checked):
    """The multi-seed study's Monte-Carlo Q estimate."""

    q_block: int = checked(2, valid_seed)  # evaluation block whose episodes provide the states
    q_episodes: int = checked(6, positive)  # episodes per source (expert and random)
    q_every: int = checked(3, positive)  # keep every k-th state
    q_rollouts: int = checked(10, positive)  # futures per (state, action)


@dataclass(frozen=True)
class TransferStudyConfig(Checked):
    """The transfer study of a task family (``studies``, ``--design transfer``).

    Headline: every base of ``bases`` x every mode of ``modes`` x every target of
    ``targets_px``, retrained with ``regime``, for every seed. Ablation: the bases of
    ``ablation_bases`` in ``ablation_mode`` to ``ablation_target_px`` under each regime of
    ``ablation_regimes``, for the first ``ablation_seeds`` seeds.
    Bases come from the shipped checkpoints of the family (``bases_folder``); every run's budget
    is ``[adapt] steps``; a base's transfer ratio is against scratch of the same seed, mode
    and target (scratch runs first).
    """

    modes: tuple[FlagMode, ...] = (FlagMode.PAPER, FlagMode.NONE)
    targets_px: tuple[float, ...] = checked((120.0, 160.0), each(valid_gap))
    bases: tuple[BaseKind, ...] = (BaseKind.DQN, BaseKind.BC, BaseKind.SCRATCH)
    regime: str = checked("policy+expert", valid_regime)
    ablation_bases: tuple[BaseKind, ...] = (BaseKind.DQN, BaseKind.BC)
    ablation_mode: FlagMode = FlagMode.PAPER
    ablation_target_px: float = checked(120.0, valid_gap)
    ablation_regimes: tuple[str, ...] = checked(("policy", "random+expert"), each(valid_regime))
    ablation_seeds: int = checked(5, positive)  # the ablation runs on the first this-many seeds


@dataclass(frozen=True)
class BaseStudyConfig(Checked):
    """The family's bases (``studies``, ``--design bases``): for every mode of
    ``modes``, source rule of ``sources_px`` and kind of ``kinds``, one base per study seed,
    trained on the source rule as ``train`` trains a base (DQN: ``[train]``, members of one
    cell in ensembles; BC: ``[bc]``). A base below ``evaluation.target_accuracy`` stays in
    the study; its record says it."""

    modes: tuple[FlagMode, ...] = checked((FlagMode.PAPER, FlagMode.NONE), non_empty)
    sources_px: tuple[float, ...] = checked((80.0, 160.0), non_empty, each(valid_gap))
    kinds: tuple[BaseKind, ...] = checked((BaseKind.DQN, BaseKind.BC), non_empty)

    def check(self) -> None:
        if BaseKind.SCRATCH in self.kinds:
            raise ValueError("base_study.kinds: scratch is no base (it starts from nothing)")


def direction(text: str) -> tuple[float, float]:
    """``"80-160"``: the source and the target rule of a transfer direction [px].

    Raises:
        ValueError: not two positive numbers joined by ``-``.
    """
    parts = str(text).split("-")
    try:
        source, target = (float(p) for p in parts)
    except ValueError:
        raise ValueError(
            f"a direction is 'SOURCE-TARGET' in px, like '80-160', not {text!r}"
        ) from None
    if not all(math.isfinite(g) and g > 0 for g in (source, target)) or source == target:
        raise ValueError(f"a direction joins two different positive rules, not {text!r}")
    return source, target


def valid_directions(name: str, value: Any) -> None:
    for text in value:
        try:
            direction(text)
        except ValueError as err:
            raise ValueError(f"'{name}': {err}") from None


@dataclass(frozen=True)
class PowerStudyConfig(Checked):
    """The family's transfer study at power (issue 22; ``--design pilot``, ``--design power``,
    docs/family.md).

    Pilot: ``pilot_seeds`` scratch runs of ``pilot_steps`` per target of ``directions`` and
    mode; the budget is the step at which ``settle_share`` of a cell's pilot has settled.
    Headline: per direction, mode and base kind of ``kinds``, every base of ``bases_dir`` (a
    bases study's ``--out``: seeds ``base_seeds``) retrained ``seeds_per_base`` times with
    ``regime``; scratch gets as many seeds. ``middle`` directions the same with
    ``middle_seeds_per_base``. Ablation: ``ablation_kinds`` in ``ablation_mode`` under every
    regime of ``ablation_regimes``, ``ablation_seeds_per_base`` each. Every retraining's budget
    is ``[adapt] steps``.
    """

    bases_dir: str = "checkpoints/family-v2/bases"
    directions: tuple[str, ...] = checked(("80-160", "160-80"), non_empty, valid_directions)
    middle: tuple[str, ...] = checked(("80-120",), valid_directions)
    modes: tuple[FlagMode, ...] = checked((FlagMode.PAPER, FlagMode.NONE), non_empty)
    kinds: tuple[BaseKind, ...] = (BaseKind.DQN, BaseKind.BC, BaseKind.SCRATCH)
    base_seeds: tuple[int, ...] = checked((0, 1, 2, 3, 4), non_empty, each(valid_seed))
    seeds_per_base: int = checked(4, positive)
    middle_seeds_per_base: int = checked(2, positive)
    regime: str = checked("policy+expert", valid_regime)
    ablation_kinds: tuple[BaseKind, ...] = (BaseKind.DQN, BaseKind.BC)
    ablation_mode: FlagMode = FlagMode.PAPER
    ablation_regimes: tuple[str, ...] = checked(
        ("policy", "policy+expert", "random+expert"), each(valid_regime)
    )
    ablation_seeds_per_base: int = checked(2, positive)
    pilot_steps: int = checked(1_000_000, positive)
    pilot_seeds: int = checked(5, positive)
    settle_share: float = checked(0.8, fraction)

    def check(self) -> None:
        if BaseKind.SCRATCH in self.ablation_kinds:
            raise ValueError("power_study.ablation_kinds: scratch has no base to ablate")


def shrink_factor(name: str, value: Any) -> None:
    finite(name, value)
    if not 0.0 < value < 1.0:
        raise ValueError(f"'{name}' must lie strictly between 0 and 1, not {value!r}")


@dataclass(frozen=True)
class InterventionStudyConfig(Checked):
    """The crossing's interventions on the Q error (issue 23; ``--design interventions``,
    docs/dose.md).

    Per direction ``SOURCE-TARGET`` of ``directions``, every base of ``bases_dir`` (a bases
    study's bases as ``ship`` keeps them: ``FLAGS/gapSOURCE/dqn/seedB``, seeds ``base_seeds``)
    in observation mode ``mode`` becomes one variant per level: value shifts of
    ``value_levels`` and advantage perturbations of RMS ``advantage_levels`` (scaled-reward
    units, RMS over the ground truth's states), a head reset if ``head_reset``, and
    shrink-and-perturb at ``shrink_levels`` (``lam``) with weight ``shrink_noise``; the
    untouched base is one more. Each variant is retrained on the target with ``regime``
    ``seeds`` times, run seeds ``i * seeds + r`` for the i-th base (shared by its variants),
    for ``[adapt] steps``. The dose error is measured on the scenario's ``[dose_study]``
    ground truth, whose two rules must be the directions' two.
    """

    bases_dir: str = "checkpoints/family-v2/bases"
    directions: tuple[str, ...] = checked(("80-160", "160-80"), non_empty, valid_directions)
    mode: FlagMode = FlagMode.PAPER
    base_seeds: tuple[int, ...] = checked((0, 1, 2, 3, 4), non_empty, each(valid_seed))
    seeds: int = checked(10, positive)
    regime: str = checked("policy+expert", valid_regime)
    value_levels: tuple[float, ...] = checked((1.0, 2.0, 4.0), each(positive))
    advantage_levels: tuple[float, ...] = checked((1.0, 2.0, 4.0), each(positive))
    head_reset: bool = True
    shrink_levels: tuple[float, ...] = checked((0.8, 0.4), each(shrink_factor))
    shrink_noise: float = checked(0.1, positive)

    def variants(self) -> list[tuple[Ladder, float]]:
        """Every (ladder, level) of one base, the untouched base first (level 0)."""
        out = [(Ladder.BASE, 0.0)]
        out += [(Ladder.VALUE, float(c)) for c in self.value_levels]
        out += [(Ladder.ADVANTAGE, float(e)) for e in self.advantage_levels]
        out += [(Ladder.HEAD, 0.0)] if self.head_reset else []
        return out + [(Ladder.SHRINK, float(lam)) for lam in self.shrink_levels]


@dataclass(frozen=True)
class LearnabilityStudyConfig(Checked):
    """The learnability study (``--design learnability``; its rules in docs/learnability.md):
    DQN bases from scratch on the ensemble path, each learner a scenario of ``variants``
    (the first is today's learner, each other one change to it, in the order of simplicity
    that breaks ties). The screen trains every variant on ``screen_gap_px`` in
    ``screen_mode`` with the study's first ``screen_seeds`` seeds, beside BC bases of every
    ``bc_variants`` scenario; then the first variant and the ``carried`` best of the screen
    (``studies/learnability.choose``) train on every rule of ``gaps_px`` and mode of
    ``modes`` with every study seed, beside BC bases of the first of ``bc_variants`` (the
    others are measured on the screen's cell only). "Learnt at t": the curve (the validation block,
    ``evaluation.curve_block``) is at least ``event_accuracy`` at ``event_evaluations``
    consecutive evaluations ending at t."""

    variants: tuple[str, ...] = ()
    screen_gap_px: float = checked(160.0, valid_gap)
    screen_mode: FlagMode = FlagMode.PAPER
    screen_seeds: int = checked(3, positive)
    carried: int = checked(2, positive)
    gaps_px: tuple[float, ...] = checked((80.0, 120.0, 160.0), non_empty, each(valid_gap))
    modes: tuple[FlagMode, ...] = checked((FlagMode.PAPER, FlagMode.NONE, FlagMode.GAPS), non_empty)
    event_accuracy: float = checked(0.95, fraction)
    event_evaluations: int = checked(3, positive)
    bc_variants: tuple[str, ...] = ()


@dataclass(frozen=True)
class DoseStudyConfig(Checked):
    """The crossing's dose-response study (``studies``, ``--design dose``;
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

    target_px: float = checked(120.0, positive)
    ladder_seeds: tuple[int, ...] = checked((0, 1), non_empty, each(valid_seed))
    ladder_steps: tuple[int, ...] = checked(
        (25_000, 50_000, 100_000, 200_000, 300_000, 400_000), non_empty, increasing
    )
    regimes: tuple[str, ...] = checked(
        ("policy", "random+expert", "policy+expert", "random+policy"), non_empty, each(valid_regime)
    )
    regime_seeds: tuple[int, ...] = checked((0, 1), non_empty, each(valid_seed))
    regime_steps: int = checked(150_000, positive)
    bcq_seeds: tuple[int, ...] = checked((0, 1), non_empty, each(valid_seed))
    bcq_states: tuple[int, ...] = checked((250, 500, 1000, 2000, 4000, 8000), increasing)
    bcq_epochs: int = checked(40, positive)  # passes over each dataset
    bcq_rollouts: int = checked(4, positive)  # Monte-Carlo futures per (state, action)
    gt_block: int = checked(6, valid_seed)  # evaluation block of the ground truth's states
    gt_states_per_source: int = checked(100, positive)
    gt_sources: tuple[str, ...] = (
        "expert",
        "target-expert",
        "random",
        "dqn-budget/seed0/steps25000",
        "dqn-budget/seed0/steps400000",
        "dqn-regime/policy/seed0",
    )
    # each live state of a source's episodes is kept with this chance
    gt_keep_prob: float = checked(0.2, positive, fraction)
    gt_rollouts: int = checked(32, positive)
    gt_max_rollouts: int = checked(1024, positive)
    gt_se_share: float = checked(0.05, positive)

    def check(self) -> None:
        if self.gt_max_rollouts < self.gt_rollouts or self.gt_rollouts < 2:
            raise ValueError("dose_study needs 2 <= gt_rollouts <= gt_max_rollouts")


@dataclass(frozen=True)
class Scenario(Checked):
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
    base_study: BaseStudyConfig = field(default_factory=BaseStudyConfig)
    power_study: PowerStudyConfig = field(default_factory=PowerStudyConfig)
    intervention_study: InterventionStudyConfig = field(default_factory=InterventionStudyConfig)
    dose_study: DoseStudyConfig = field(default_factory=DoseStudyConfig)
    learnability_study: LearnabilityStudyConfig = field(default_factory=LearnabilityStudyConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    # the observation's "gap of at least" flags
    flag_gaps_px: tuple[float, ...] = checked((80.0, 120.0), each(valid_gap))
    # the shipped bases of this world: checkpoints/<bases_folder>/
    bases_folder: str = checked("", folder_name)

    def check(self) -> None:
        n, d = self.sim.n_envs, self.dqn
        if self.sim.backend == Backend.BATCHED and (n * d.gradient_steps) % d.train_freq:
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
        return dataclasses.replace(self, rule=dataclasses.replace(self.rule, gap_px=float(gap_px)))

    def with_patience(self, patience_gaps: int) -> Scenario:
        """The same scenario with another patience (``RuleConfig.patience_gaps``; 0: off).

        Raises:
            ScenarioError: not an integer >= 0.
        """
        if isinstance(patience_gaps, bool) or not isinstance(patience_gaps, int):
            raise ScenarioError(f"patience_gaps must be an integer >= 0, not {patience_gaps!r}")
        try:
            rule = dataclasses.replace(self.rule, patience_gaps=patience_gaps)
        except ValueError as err:
            raise ScenarioError(str(err)) from None
        return dataclasses.replace(self, rule=rule)

    def with_flags(self, mode: str | None) -> Scenario:
        """The same scenario with another observation mode (None: unchanged).

        Raises:
            ScenarioError: an unknown mode.
        """
        if mode is None:
            return self
        try:
            observation = dataclasses.replace(self.observation, flags=FlagMode(mode))
            return dataclasses.replace(self, observation=observation)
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


def scenario_path(name_or_path: str | Path) -> Path:
    """``scenarios/NAME.toml`` for a bare name, else the path as given."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text:
        return Path(text)
    return SCENARIO_DIR / f"{text}.toml"


def _parents(name: str, child: Path) -> list[Path]:
    """Where ``extends = NAME`` is looked for: a path as given; else beside the child, then
    among the shipped scenarios (so a user's file anywhere can extend ``family``)."""
    if "/" in name or name.endswith(".toml"):
        return [scenario_path(name)]
    return [child.parent / f"{name}.toml", SCENARIO_DIR / f"{name}.toml"]


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (``"gap80"``) or path.

    Raises:
        ScenarioError: the file is missing, not TOML, or has an unknown key or a wrong type.
    """
    path = scenario_path(name_or_path)
    data = read(path, _parents)
    data.setdefault("name", path.stem)
    return build(Scenario, data, shown(path))


def as_dict(obj: Any) -> dict[str, Any]:
    """A dataclass (scenario, config) as plain data, for run records."""
    return dataclasses.asdict(obj)
