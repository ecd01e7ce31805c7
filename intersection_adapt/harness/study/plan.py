"""A study's plan: its tasks in phases, one plan function per design (``PLANS``).

``reproduction``: per seed, train the DQN and BC bases on the original rule and estimate the
expert's Monte-Carlo Q; then adapt each base and a fresh network (``scratch``) to the target
rule and measure each base's Q error. ``transfer``: the task family's ``[transfer_study]``.
``dose``: the crossing's ``[dose_study]``. ``bases``: the family's ``[base_study]``. A phase
starts once the one before it has ended.
Adding a design means one plan function here and, if it runs something new, one task kind
(``tasks.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from intersection_adapt.agents.checkpoints import check_spaces
from intersection_adapt.config import check_gap, load_scenario
from intersection_adapt.errors import UsageError, require_module, writable_dir
from intersection_adapt.harness import dose
from intersection_adapt.harness.adapt import BASE_GAP_PX
from intersection_adapt.harness.study.tasks import (
    AdaptTask,
    BaseTask,
    DoseBcqTask,
    DoseLadderTask,
    DoseQErrorTask,
    DoseRegimeTask,
    GroundTruthTask,
    McqTask,
    QErrorTask,
    SeededTask,
    Task,
    TrainTask,
    TransferTask,
)
from intersection_adapt.harness.train import shipped_checkpoint
from intersection_adapt.harness.vecenv import BatchedVecEnv
from intersection_adapt.seeds import MAX_SEED
from intersection_adapt.vocab import Backend, BaseKind, FlagMode

Phases = list[list[Task]]


class Design(StrEnum):
    REPRODUCTION = "reproduction"
    TRANSFER = "transfer"
    DOSE = "dose"
    BASES = "bases"


class Executor(StrEnum):
    LOCAL = "local"  # a process pool on this machine
    RAY = "ray"  # Ray tasks (a local cluster, or one joined by ``address``)


#: The scenario each design reads when none is given.
DEFAULT_SCENARIOS = {
    Design.REPRODUCTION: "gap80",
    Design.TRANSFER: "family",
    Design.DOSE: "family-dose",
    Design.BASES: "family",
}


@dataclass(frozen=True)
class StudyRun:
    """A whole study: its seeds, folder, scenarios, executor and ensemble size."""

    seeds: list[int]
    out: Path
    scenario: str = "gap80"
    target_scenario: str = "gap120"
    executor: Executor = Executor.LOCAL
    workers: int = 1
    address: str | None = None
    command: str = ""
    sim: Backend | None = None
    flags: FlagMode | None = None
    design: Design = Design.REPRODUCTION
    ensemble: int | None = None  # members per ensemble (None: the scenario's sim.ensemble_size)

    def ensemble_size(self) -> int:
        """Members per ensemble: the study's, or its scenario's ``[sim] ensemble_size``."""
        if self.ensemble is not None:
            return self.ensemble
        return load_scenario(self.scenario).sim.ensemble_size

    def common(self) -> dict[str, object]:
        """The fields every task of this study shares, but its folder."""
        return {
            "scenario": self.scenario,
            "command": self.command,
            "sim": self.sim,
            "flags": self.flags,
        }


def reproduction_plan(study: StudyRun) -> Phases:
    """Bases and the Q estimate, then adaptations and base Q errors."""
    c = study.common()

    def seeded(cls: type[SeededTask], bases, **extra) -> list[Task]:
        return [
            cls(str(study.out / cls.label_of(s, b)), **c, seed=s, base=b, **extra)
            for s in study.seeds
            for b in bases
        ]

    first = [*seeded(TrainTask, BaseKind.trained()), McqTask(str(study.out / "mc-q"), **c)]
    second = seeded(AdaptTask, BaseKind, target_scenario=study.target_scenario)
    second += seeded(QErrorTask, BaseKind.trained())
    return [first, second]


def transfer_label(flags: str, gap: float, regime: str, seed: int, base: str) -> str:
    """A transfer task's name and folder: ``FLAGS/gapG/REGIME/seedS/BASE``."""
    return f"{flags}/gap{gap:g}/{regime}/seed{seed}/{base}"


def transfer_plan(study: StudyRun) -> Phases:
    """The family's transfer study (``[transfer_study]``): scratch runs first, then the bases'
    (each pointed at the scratch run of its seed, mode and target, for its transfer ratio)."""
    cfg = load_scenario(study.scenario).transfer_study
    c = study.common()
    paired = BaseKind.SCRATCH in cfg.bases

    def task(flags: FlagMode, gap: float, regime: str, seed: int, base: BaseKind) -> Task:
        label = transfer_label(flags, gap, regime, seed, base)
        scratch = study.out / transfer_label(flags, gap, cfg.regime, seed, BaseKind.SCRATCH)
        reference = None if base == BaseKind.SCRATCH or not paired else str(scratch)
        return TransferTask(
            str(study.out / label),
            **{**c, "flags": flags},
            label=label,
            seed=seed,
            base=base,
            gap=gap,
            regime=regime,
            scratch=reference,
        )

    headline = [
        task(m, g, cfg.regime, s, b)
        for m in cfg.modes
        for g in cfg.targets_px
        for s in study.seeds
        for b in cfg.bases
    ]
    ablation = [
        task(cfg.ablation_mode, cfg.ablation_target_px, r, s, b)
        for r in cfg.ablation_regimes
        for s in study.seeds[: cfg.ablation_seeds]
        for b in cfg.ablation_bases
    ]
    first = [t for t in headline if t.base == BaseKind.SCRATCH]
    return [first, [t for t in headline if t.base != BaseKind.SCRATCH] + ablation]


def dose_plan(study: StudyRun) -> Phases:
    """The crossing's dose-response study (``[dose_study]``, ``harness/dose.py``): the bases
    (longest runs first), then the ground truth and every base's adaptation to the target
    (one per study seed), then every base's Q error."""
    scenario = load_scenario(study.scenario)
    cfg = scenario.dose_study
    root = study.out / "bases"
    c = {**study.common(), "root": str(root)}

    def at(label: str) -> dict[str, str]:
        return {"out": str(study.out / label), "label": label}

    first: list[Task] = [
        DoseLadderTask(**at(f"bases/dqn-budget/seed{s}"), **c, seed=s) for s in cfg.ladder_seeds
    ]
    first += [
        DoseRegimeTask(**at(f"bases/{dose.regime_label(r, s)}"), **c, seed=s, regime=r)
        for r in cfg.regimes
        for s in cfg.regime_seeds
    ]
    first += [DoseBcqTask(**at(f"bases/bc-q/seed{s}"), **c, seed=s) for s in cfg.bcq_seeds]
    second: list[Task] = [GroundTruthTask(**at("ground-truth"), **c)]
    for label in dose.base_labels(scenario):
        base = BaseKind.BC if dose.kind_of(label) == "bc-q" else BaseKind.DQN
        for s in study.seeds:
            second.append(
                TransferTask(
                    **at(f"adapt/{label}/seed{s}"),
                    **study.common(),
                    seed=s,
                    base=base,
                    gap=cfg.target_px,
                    checkpoint=str(root / label / "model.zip"),
                )
            )
    return [first, second, [DoseQErrorTask(**at("q-errors"), **c)]]


def base_label(flags: str, gap: float, base: str, seed: int) -> str:
    """A family base's name and folder: ``FLAGS/gapG/BASE/seedS``."""
    return f"{flags}/gap{gap:g}/{base}/seed{seed}"


def bases_plan(study: StudyRun) -> Phases:
    """The family's bases (``[base_study]``): one phase, the DQN cells first (an ensemble
    each, the long runs; the first source rule's cells before the next), then BC (minutes
    each, one at a time), so that an interrupted study loses a short unit."""
    cfg = load_scenario(study.scenario).base_study
    c = study.common()
    kinds = sorted(cfg.kinds, key=lambda k: k != BaseKind.DQN)
    tasks: list[Task] = []
    for base in kinds:
        for gap in cfg.sources_px:
            for flags in cfg.modes:
                for s in study.seeds:
                    label = base_label(flags, gap, base, s)
                    tasks.append(
                        BaseTask(
                            str(study.out / label),
                            **{**c, "flags": flags},
                            label=label,
                            seed=s,
                            base=base,
                            gap=gap,
                        )
                    )
    return [tasks]


PLANS: dict[Design, Callable[[StudyRun], Phases]] = {
    Design.REPRODUCTION: reproduction_plan,
    Design.TRANSFER: transfer_plan,
    Design.DOSE: dose_plan,
    Design.BASES: bases_plan,
}


def plan(study: StudyRun) -> Phases:
    """The study's tasks, in phases."""
    return PLANS[study.design](study)


def validate(study: StudyRun) -> None:
    """Check seeds, scenarios, executor and output folder before any work.

    Raises:
        UsageError, ScenarioError: bad input.
    """
    if max(study.seeds) >= MAX_SEED:
        raise UsageError(f"--first-seed + --seeds must not exceed {MAX_SEED}")
    for name in (study.scenario, study.target_scenario):
        load_scenario(name)
    CHECKS.get(study.design, lambda s: None)(study)
    if study.executor == Executor.RAY:
        require_module("ray", "--executor ray needs the [ray] extra (pip install ray)")
    elif study.address:
        raise UsageError("--address is for --executor ray")
    writable_dir(study.out, "--out")


def _check_transfer_bases(study: StudyRun) -> None:
    """Every shipped base and target the transfer plan needs exists and fits, before any work.

    Raises:
        UsageError, ScenarioError: a missing base, a target no gap reaches, or a bad mode.
    """
    base = load_scenario(study.scenario)
    needed = {(t.flags, t.gap, t.base) for phase in transfer_plan(study) for t in phase}
    for flags, gap, kind in sorted(needed):
        scenario = base.with_flags(flags).with_gap(gap)
        if kind != BaseKind.SCRATCH:
            path = shipped_checkpoint(kind, BASE_GAP_PX, scenario)
            check_spaces(path, *BatchedVecEnv.spaces_of(scenario))


def _check_dose(study: StudyRun) -> None:
    """The dose design's target can be met and its ground-truth sources exist.

    Raises:
        UsageError, ScenarioError: a target no gap reaches, or an unknown source.
    """
    scenario = load_scenario(study.scenario)
    cfg = scenario.dose_study
    check_gap(scenario, cfg.target_px, "dose_study target")
    labels = set(dose.base_labels(scenario))
    for source in cfg.gt_sources:
        if source not in (*dose.POLICY_SOURCES, *labels):
            raise UsageError(
                f"dose_study.gt_sources: {source!r} is neither one of "
                f"{', '.join(dose.POLICY_SOURCES)} nor a base of the study"
            )


def _check_bases(study: StudyRun) -> None:
    """Every source rule of ``[base_study]`` can be met in the scenario.

    Raises:
        ScenarioError: a source no gap of the ado stream reaches.
    """
    scenario = load_scenario(study.scenario)
    for gap in scenario.base_study.sources_px:
        check_gap(scenario, gap, "base_study source")


#: What each design checks before any work, beyond seeds, scenarios and the output folder.
CHECKS: dict[Design, Callable[[StudyRun], None]] = {
    Design.TRANSFER: _check_transfer_bases,
    Design.DOSE: _check_dose,
    Design.BASES: _check_bases,
}
