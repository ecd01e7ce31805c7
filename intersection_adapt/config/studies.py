"""Each study's table: the reproduction's Monte-Carlo Q sizes, the transfer, bases, power,
intervention, learnability and dose studies (``study --design DESIGN``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from intersection_adapt.config.fields import (
    Checked,
    valid_gap,
    valid_regime,
    valid_seed,
)
from intersection_adapt.config.loader import (
    checked,
    each,
    finite,
    fraction,
    increasing,
    non_empty,
    positive,
)
from intersection_adapt.vocab import BaseKind, FlagMode, Ladder


@dataclass(frozen=True)
class MonteCarloQConfig(Checked):
    """The reproduction study's Monte-Carlo estimate of the expert's Q (``[monte_carlo_q]``)."""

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
