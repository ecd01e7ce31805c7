"""A study's plan: its tasks in phases, one plan function per design (``PLANS``).

``reproduction``: per seed, train the DQN and BC bases on the original rule and estimate the
expert's Monte-Carlo Q; then adapt each base and a fresh network (``scratch``) to the target
rule and measure each base's Q error. ``transfer``: the task family's ``[transfer_study]``.
``dose``: the crossing's ``[dose_study]``. ``bases``: the family's ``[base_study]``.
``pilot`` and ``power``: the budget pilot and the transfer study at power (``[power_study]``).
``interventions``: the crossing's interventions on the Q error (``[intervention_study]``).
``learnability``: DQN learners from scratch, screened, then on every rule and mode
(``[learnability_study]``, ``learnability.py``): its second phase is planned from the
screen's records once they are all there (``run_study`` plans again after each pass).
A phase starts once the one before it has ended.
Adding a design means one plan function here and, if it runs something new, one task kind
(``tasks.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from intersection_adapt.config import PowerStudyConfig, direction, load_scenario
from intersection_adapt.provenance import ROOT
from intersection_adapt.run.train import base_label
from intersection_adapt.studies import dose_bases, learnability
from intersection_adapt.studies.study_run import Design, Phases, StudyRun
from intersection_adapt.studies.tasks import (
    AdaptTask,
    BaseTask,
    DoseBcqTask,
    DoseLadderTask,
    DoseQErrorTask,
    DoseRegimeTask,
    GroundTruthTask,
    InterveneTask,
    McqTask,
    QErrorTask,
    SeededTask,
    Task,
    TrainTask,
    TransferTask,
)
from intersection_adapt.vocab import BaseKind, FlagMode, Ladder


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


def transfer_task(study: StudyRun, label: str, flags: FlagMode, **fields) -> TransferTask:
    """One adaptation of a transfer design, into ``study.out / label`` (its name too), with
    the study's common settings in mode ``flags``."""
    return TransferTask(
        str(study.out / label), **{**study.common(), "flags": flags}, label=label, **fields
    )


def transfer_plan(study: StudyRun) -> Phases:
    """The family's transfer study (``[transfer_study]``): scratch runs first, then the bases'
    (each pointed at the scratch run of its seed, mode and target, for its transfer ratio)."""
    cfg = load_scenario(study.scenario).transfer_study
    paired = BaseKind.SCRATCH in cfg.bases

    def task(flags: FlagMode, gap: float, regime: str, seed: int, base: BaseKind) -> Task:
        label = transfer_label(flags, gap, regime, seed, base)
        scratch = study.out / transfer_label(flags, gap, cfg.regime, seed, BaseKind.SCRATCH)
        reference = None if base == BaseKind.SCRATCH or not paired else str(scratch)
        return transfer_task(
            study, label, flags, seed=seed, base=base, gap=gap, regime=regime, scratch=reference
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
    """The crossing's dose-response study (``[dose_study]``, ``studies/dose_bases.py``): the bases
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
        DoseRegimeTask(**at(f"bases/{dose_bases.regime_label(r, s)}"), **c, seed=s, regime=r)
        for r in cfg.regimes
        for s in cfg.regime_seeds
    ]
    first += [DoseBcqTask(**at(f"bases/bc-q/seed{s}"), **c, seed=s) for s in cfg.bcq_seeds]
    second: list[Task] = [GroundTruthTask(**at("ground-truth"), **c)]
    for label in dose_bases.base_labels(scenario):
        base = BaseKind.BC if dose_bases.kind_of(label) == "bc-q" else BaseKind.DQN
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


def power_label(flags: str, source: float, target: float, regime: str, kind: str) -> str:
    """A power-study cell's folder: ``FLAGS/SOURCE-TARGET/REGIME/KIND``."""
    return f"{flags}/{source:g}-{target:g}/{regime}/{kind}"


def pilot_plan(study: StudyRun) -> Phases:
    """The budget pilot (``[power_study]``): scratch for ``pilot_steps`` on every direction's
    target, per mode, ``pilot_seeds`` seeds (``pilot/FLAGS/SOURCE-TARGET/...``). ``--seeds``
    is not used: the design is data."""
    cfg = load_scenario(study.scenario).power_study
    tasks: list[Task] = []
    for text in cfg.directions:
        source, target = direction(text)
        for flags in cfg.modes:
            for s in range(cfg.pilot_seeds):
                label = (
                    f"{power_label(flags, source, target, cfg.regime, BaseKind.SCRATCH)}/seed{s}"
                )
                tasks.append(
                    transfer_task(
                        study,
                        label,
                        flags,
                        seed=s,
                        base=BaseKind.SCRATCH,
                        gap=target,
                        regime=cfg.regime,
                        source_gap=source,
                        steps=cfg.pilot_steps,
                    )
                )
    return [tasks]


def _in_repository(folder: str) -> Path:
    """``folder`` relative to the repository root unless absolute."""
    path = Path(folder)
    return path if path.is_absolute() else ROOT / path


def power_bases(study: StudyRun) -> dict[tuple, Path]:
    """Every base checkpoint the power plan retrains: (kind, flags, source, base seed) ->
    ``bases_dir/FLAGS/gapG/KIND/seedS/model.zip`` (``bases_dir`` relative to the repository
    root unless absolute)."""
    cfg = load_scenario(study.scenario).power_study
    root = _in_repository(cfg.bases_dir)
    out = {}
    for text in (*cfg.directions, *cfg.middle):
        source, _ = direction(text)
        for kind in {*cfg.kinds, *cfg.ablation_kinds} - {BaseKind.SCRATCH}:
            for flags in cfg.modes:
                for b in cfg.base_seeds:
                    path = root / base_label(flags, source, kind, b) / "model.zip"
                    out[(kind, flags, source, b)] = path
    return out


@dataclass(frozen=True)
class PowerCell:
    """One cell of the power study: a direction (``"SOURCE->TARGET"``), a mode, the regime
    the bases are retrained with, the kinds it runs and each base's retraining seeds."""

    direction: str
    flags: FlagMode
    regime: str
    kinds: tuple[BaseKind, ...]
    per_base: int


def power_cells(cfg: PowerStudyConfig) -> tuple[list[PowerCell], list[PowerCell]]:
    """The headline's cells (every direction and mode), then the rest: the middle direction's
    and the regime ablation's (a regime other than the headline's, in the ablation's mode)."""
    headline = [
        PowerCell(text, flags, cfg.regime, cfg.kinds, cfg.seeds_per_base)
        for text in cfg.directions
        for flags in cfg.modes
    ]
    middle = [
        PowerCell(text, flags, cfg.regime, cfg.kinds, cfg.middle_seeds_per_base)
        for text in cfg.middle
        for flags in cfg.modes
    ]
    ablation = [  # the headline's own runs serve its regime (their first seeds)
        PowerCell(text, cfg.ablation_mode, regime, cfg.ablation_kinds, cfg.ablation_seeds_per_base)
        for text in cfg.directions
        for regime in cfg.ablation_regimes
        if regime != cfg.regime
    ]
    return headline, middle + ablation


def _power_task(study: StudyRun, cell: PowerCell, label: str, seed: int, kind: BaseKind, **more):
    source, target = direction(cell.direction)
    return transfer_task(
        study,
        label,
        cell.flags,
        seed=seed,
        base=kind,
        gap=target,
        regime=cell.regime,
        source_gap=source,
        **more,
    )


def power_scratch_tasks(study: StudyRun, cfg: PowerStudyConfig, cell: PowerCell) -> list[Task]:
    """The cell's scratch runs: as many seeds as its base runs (``base_seeds`` x
    ``per_base``), none if scratch is not among its kinds."""
    if BaseKind.SCRATCH not in cell.kinds:
        return []
    source, target = direction(cell.direction)
    folder = power_label(cell.flags, source, target, cell.regime, BaseKind.SCRATCH)
    n = len(cfg.base_seeds) * cell.per_base
    return [_power_task(study, cell, f"{folder}/seed{s}", s, BaseKind.SCRATCH) for s in range(n)]


def power_base_tasks(
    study: StudyRun, cfg: PowerStudyConfig, cell: PowerCell, bases: dict[tuple, Path]
) -> list[Task]:
    """The cell's base runs, kind by kind: the i-th base retrained ``per_base`` times with run
    seeds ``i * per_base + r``, each paired with the headline regime's scratch run of its seed
    when the study runs scratch."""
    source, target = direction(cell.direction)
    scratch = study.out / power_label(cell.flags, source, target, cfg.regime, BaseKind.SCRATCH)
    paired = BaseKind.SCRATCH in cfg.kinds
    tasks: list[Task] = []
    for kind in (k for k in cell.kinds if k != BaseKind.SCRATCH):
        folder = power_label(cell.flags, source, target, cell.regime, kind)
        for i, b in enumerate(cfg.base_seeds):
            for r in range(cell.per_base):
                s = i * cell.per_base + r
                tasks.append(
                    _power_task(
                        study,
                        cell,
                        f"{folder}/base{b}/seed{s}",
                        s,
                        kind,
                        checkpoint=str(bases[(kind, cell.flags, source, b)]),
                        scratch=str(scratch / f"seed{s}") if paired else None,
                    )
                )
    return tasks


def power_plan(study: StudyRun) -> Phases:
    """The transfer study at power (``[power_study]``): per direction (headline and middle),
    mode and kind, every base retrained ``seeds_per_base`` times (run seed ``i * n + r`` for
    the i-th base), scratch with as many seeds. Four phases, so that an interrupted study has
    finished the headline first: the headline's scratch runs (each base run is paired with the
    scratch run of its seed), the headline's base runs, the middle direction's scratch runs,
    then its base runs and the regime ablation. ``--seeds`` is not used: the design is data."""
    cfg = load_scenario(study.scenario).power_study
    bases = power_bases(study)
    phases = []
    for cells in power_cells(cfg):
        phases.append([t for c in cells for t in power_scratch_tasks(study, cfg, c)])
        phases.append([t for c in cells for t in power_base_tasks(study, cfg, c, bases)])
    return [phase for phase in phases if phase]


def variant_label(ladder: str, level: float) -> str:
    """A variant's folder name: ``base``, ``head``, or ``LADDER-LEVEL`` (``value-2``)."""
    return str(ladder) if ladder in (Ladder.BASE, Ladder.HEAD) else f"{ladder}-{level:g}"


def intervention_bases(study: StudyRun) -> dict[tuple[float, int], Path]:
    """Every base the intervention plan changes: (source, base seed) ->
    ``bases_dir/MODE/gapSOURCE/dqn/seedB/model.zip`` (relative to the repository root unless
    absolute)."""
    cfg = load_scenario(study.scenario).intervention_study
    root = _in_repository(cfg.bases_dir)
    out = {}
    for text in cfg.directions:
        source, _ = direction(text)
        for b in cfg.base_seeds:
            out[(source, b)] = root / base_label(cfg.mode, source, BaseKind.DQN, b) / "model.zip"
    return out


def interventions_plan(study: StudyRun) -> Phases:
    """The crossing's interventions (``[intervention_study]``): the ground truth of both rules
    (``[dose_study]``'s sources), then every base's variants (``variants/...``), then every
    variant retrained ``seeds`` times (``MODE/SOURCE-TARGET/baseB/VARIANT/seedS``; the i-th
    base's variants share run seeds ``i * seeds + r``). ``--seeds`` is not used."""
    cfg = load_scenario(study.scenario).intervention_study
    c = {**study.common(), "flags": cfg.mode}
    truth = f"{study.out / 'ground-truth'}/ground_truth.npz"
    phases: Phases = [[GroundTruthTask(str(study.out / "ground-truth"), **c, label="ground-truth")]]
    variants: list[Task] = []
    runs: list[Task] = []
    bases = intervention_bases(study)
    for text in cfg.directions:
        source, target = direction(text)
        for i, b in enumerate(cfg.base_seeds):
            for ladder, level in cfg.variants():
                cell = f"{cfg.mode}/{source:g}-{target:g}/base{b}/{variant_label(ladder, level)}"
                folder = study.out / "variants" / cell
                variants.append(
                    InterveneTask(
                        str(folder),
                        **c,
                        label=f"variants/{cell}",
                        checkpoint=str(bases[(source, b)]),
                        table=truth,
                        ladder=ladder,
                        level=level,
                        base_seed=b,
                        noise=cfg.shrink_noise,
                    )
                )
                for r in range(cfg.seeds):
                    s = i * cfg.seeds + r
                    runs.append(
                        TransferTask(
                            str(study.out / cell / f"seed{s}"),
                            **c,
                            label=f"{cell}/seed{s}",
                            seed=s,
                            base=BaseKind.DQN,
                            gap=target,
                            regime=cfg.regime,
                            checkpoint=str(folder / "model.zip"),
                            source_gap=source,
                        )
                    )
    return [*phases, variants, runs]


def learnability_plan(study: StudyRun) -> Phases:
    """The screen (every variant on one rule and mode, the first seeds); once it is finished,
    the BC bases on every rule and mode with every seed, then today's learner and the screen's
    choice there (``[learnability_study]``). BC goes first because the done bar rests on it
    (docs/learnability.md); the order changes no run's numbers, only which finish first."""
    cfg = load_scenario(study.scenario).learnability_study
    c = study.common()

    def task(variant: str, flags: FlagMode, gap: float, base: BaseKind, seed: int) -> Task:
        label = learnability.run_label(variant, flags, gap, base, seed)
        fields = {**c, "scenario": variant, "flags": flags}
        return BaseTask(
            str(study.out / label), **fields, label=label, seed=seed, base=base, gap=gap
        )

    first = study.seeds[: cfg.screen_seeds]
    cell = (cfg.screen_mode, cfg.screen_gap_px)
    screen = [task(v, *cell, BaseKind.DQN, s) for v in cfg.variants for s in first]
    screen += [task(v, *cell, BaseKind.BC, s) for v in cfg.bc_variants for s in first]
    runs = learnability.screen_runs(study.out, cfg, study.seeds)
    if runs is None:
        return [screen]
    chosen = [cfg.variants[0], *learnability.choose(runs, cfg)]
    cells = [(m, g) for g in cfg.gaps_px for m in cfg.modes]
    rest = [
        task(v, *c, BaseKind.BC, s) for v in cfg.bc_variants[:1] for c in cells for s in study.seeds
    ]
    rest += [task(v, *c, BaseKind.DQN, s) for v in chosen for c in cells for s in study.seeds]
    return [screen, rest]


PLANS: dict[Design, Callable[[StudyRun], Phases]] = {
    Design.REPRODUCTION: reproduction_plan,
    Design.TRANSFER: transfer_plan,
    Design.DOSE: dose_plan,
    Design.BASES: bases_plan,
    Design.PILOT: pilot_plan,
    Design.POWER: power_plan,
    Design.INTERVENTIONS: interventions_plan,
    Design.LEARNABILITY: learnability_plan,
}


def plan(study: StudyRun) -> Phases:
    """The study's tasks, in phases."""
    return PLANS[study.design](study)
