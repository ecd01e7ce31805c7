"""The study's tasks: one small frozen dataclass per kind, registered by ``TaskKind``.

A task is everything one run needs, as plain data (it travels to a worker process or a Ray
node by pickling). ``run`` calls the harness in the task's own folder ``out``; ``name`` is its
folder relative to the study's (the task's label in ``study.json``). ``TASKS`` maps each kind
to its class; adding a kind means one class here and its place in a plan (``plan.py``).
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict, dataclass
from enum import StrEnum
from pathlib import Path
from typing import ClassVar

from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.agents.interventions import intervene
from intersection_adapt.atomic import atomic_path
from intersection_adapt.config import Scenario, load_scenario
from intersection_adapt.provenance import run_record
from intersection_adapt.records.summaries import read_record, relative_path
from intersection_adapt.run.adapt import (
    BASE_GAP_PX,
    AdaptRequest,
    AdaptRun,
    prepare,
    run_adaptation,
)
from intersection_adapt.run.folder import RunDir, save_model
from intersection_adapt.run.together import adapt_together, train_together
from intersection_adapt.run.train import TrainRun, train_base
from intersection_adapt.seeds import eval_seeds, stream_seed
from intersection_adapt.studies import dose_bases
from intersection_adapt.studies import ground_truth as gt
from intersection_adapt.studies.qvalues import QTable, estimate, q_errors
from intersection_adapt.vocab import Backend, BaseKind, FlagMode, Ladder
from intersection_adapt.world.env import make_env


class TaskKind(StrEnum):
    TRAIN = "train"  # a base of the reproduction, trained on the original rule
    ADAPT = "adapt"  # a reproduction adaptation, from the base its seed trained
    MCQ = "mcq"  # the reproduction's Monte-Carlo Q table of the expert
    QERROR = "qerror"  # a reproduction base's Q error against that table
    TRANSFER = "transfer"  # an adaptation with its own gap, regime and base checkpoint
    DOSE_LADDER = "dose-ladder"  # the dose study's DQN budget ladder of one seed
    DOSE_REGIME = "dose-regime"  # a dose-study DQN base of one regime and seed
    DOSE_BCQ = "dose-bcq"  # the dose study's Q-regressed bases of one seed
    DOSE_GT = "dose-gt"  # the dose study's Monte-Carlo ground truth
    DOSE_QERROR = "dose-qerror"  # every dose base's Q error against the ground truth
    BASE = "base"  # a family base of one mode, source rule, kind and seed (``--design bases``)
    INTERVENE = "intervene"  # one variant of a base's Q error (``--design interventions``)


TASKS: dict[TaskKind, type[Task]] = {}


def registered(cls: type[Task]) -> type[Task]:
    """Class decorator: register a task class under its ``kind``."""
    TASKS[cls.kind] = cls
    return cls


@dataclass(frozen=True)
class Task:
    """What every task has.

    Attributes:
        out: its folder.
        scenario: the scenario it runs in (a name or path).
        command: the study's command as typed (every task's record names it).
        sim, flags: the study's simulator and observation mode (None: the scenario's).
    """

    kind: ClassVar[TaskKind]
    out: str
    scenario: str
    command: str = ""
    sim: Backend | None = None
    flags: FlagMode | None = None

    @property
    def name(self) -> str:
        raise NotImplementedError

    def run(self) -> None:
        raise NotImplementedError

    def ensemble_key(self) -> tuple | None:
        """Tasks with one key (not None) may train together as one ensemble (``run_together``):
        the same kind, scenario and everything else but the seed and the folders."""
        return None

    @classmethod
    def run_together(cls, tasks: list[Task]) -> None:
        """Run ``tasks`` (of this class, one ensemble key) as one ensemble."""
        raise NotImplementedError

    def resolved(self) -> Scenario:
        """The task's scenario on the study's simulator and observation mode."""
        return load_scenario(self.scenario).with_sim(self.sim).with_flags(self.flags)

    def record_command(self) -> str:
        """The command its record names: the study's, with the task."""
        return f"{self.command} (task {self.name})" if self.command else f"study task {self.name}"

    def run_dir(self) -> RunDir:
        """Its run folder, emptied of any unfinished attempt."""
        run = RunDir(Path(self.out))
        run.prepare(force=True)
        return run


@dataclass(frozen=True)
class LabelledTask(Task):
    """A task whose folder name is given by its plan (``label``)."""

    label: str = ""

    @property
    def name(self) -> str:
        return self.label


@dataclass(frozen=True)
class SeededTask(Task):
    """A reproduction task of one seed and base, in the folder ``seedS/KIND-BASE``."""

    seed: int = 0
    base: BaseKind = BaseKind.DQN

    @classmethod
    def label_of(cls, seed: int, base: BaseKind) -> str:
        """The folder (and name) of this kind's task for ``seed`` and ``base``."""
        return f"seed{seed}/{cls.kind}-{base}"

    @property
    def name(self) -> str:
        return self.label_of(self.seed, self.base)


@registered
@dataclass(frozen=True)
class TrainTask(SeededTask):
    """A reproduction base: ``base`` trained on the scenario's rule with seed ``seed``."""

    kind: ClassVar[TaskKind] = TaskKind.TRAIN

    def train_run(self) -> TrainRun:
        """The resolved run (its folder emptied of any unfinished attempt)."""
        scenario, run = self.resolved(), self.run_dir()
        steps = scenario.train.steps
        return TrainRun(self.base, scenario, self.seed, steps, run, command=self.record_command())

    def run(self) -> None:
        train_base(self.train_run())

    def ensemble_key(self) -> tuple | None:
        if self.base != BaseKind.DQN:  # BC bases are a short supervised loop, one at a time
            return None
        return (self.kind, self.scenario, self.sim, self.flags, self.base)

    @classmethod
    def run_together(cls, tasks: list[Task]) -> None:
        train_together([t.train_run() for t in tasks])


@registered
@dataclass(frozen=True)
class AdaptTask(SeededTask):
    """A reproduction adaptation: the base its seed trained (its sibling ``train-BASE``
    folder), or a fresh network, to ``target_scenario``'s rule."""

    kind: ClassVar[TaskKind] = TaskKind.ADAPT
    target_scenario: str = "gap120"

    def adapt_run(self) -> AdaptRun:
        """The resolved run (``run.adapt.prepare``)."""
        checkpoint = None if self.base == BaseKind.SCRATCH else base_checkpoint(self)
        gap = load_scenario(self.target_scenario).rule.gap_px
        return _adapt_run(self, self.target_scenario, gap, None, checkpoint, None)

    def run(self) -> None:
        run_adaptation(self.adapt_run())

    def ensemble_key(self) -> tuple | None:
        return (self.kind, self.scenario, self.target_scenario, self.sim, self.flags, self.base)

    @classmethod
    def run_together(cls, tasks: list[Task]) -> None:
        adapt_together([t.adapt_run() for t in tasks])


@registered
@dataclass(frozen=True)
class TransferTask(LabelledTask):
    """An adaptation with its own target ``gap``, ``regime`` and base ``checkpoint`` (None:
    the shipped base of its mode and ``source_gap``), paired with the ``scratch`` run of its
    seed (its folder); ``steps`` None: the scenario's ``[adapt] steps``."""

    kind: ClassVar[TaskKind] = TaskKind.TRANSFER
    seed: int = 0
    base: BaseKind = BaseKind.DQN
    gap: float = 0.0
    regime: str | None = None
    scratch: str | None = None
    checkpoint: str | None = None
    source_gap: float = BASE_GAP_PX
    steps: int | None = None

    def adapt_run(self) -> AdaptRun:
        """The resolved run (``run.adapt.prepare``)."""
        checkpoint = Path(self.checkpoint) if self.checkpoint else None
        reference = None if self.scratch is None else Path(self.scratch)
        return _adapt_run(
            self,
            self.scenario,
            self.gap,
            self.regime,
            checkpoint,
            reference,
            source_gap=self.source_gap,
            steps=self.steps,
        )

    def run(self) -> None:
        run_adaptation(self.adapt_run())

    def ensemble_key(self) -> tuple | None:
        key = (self.scenario, self.sim, self.flags, self.base, self.gap, self.regime)
        return (self.kind, *key, self.source_gap, self.steps)

    @classmethod
    def run_together(cls, tasks: list[Task]) -> None:
        adapt_together([t.adapt_run() for t in tasks])


@registered
@dataclass(frozen=True)
class BaseTask(TrainTask):
    """A family base: a ``TrainTask`` on the rule ``gap`` (its source), in the folder its plan
    names (``label``); never shipped: its folder is its record."""

    kind: ClassVar[TaskKind] = TaskKind.BASE
    label: str = ""
    gap: float = 0.0

    @property
    def name(self) -> str:
        return self.label

    def resolved(self) -> Scenario:
        """The study's scenario, mode and simulator, on this base's source rule."""
        return super().resolved().with_gap(self.gap)

    def ensemble_key(self) -> tuple | None:
        key = super().ensemble_key()
        return None if key is None else (*key, self.gap)


@registered
@dataclass(frozen=True)
class McqTask(Task):
    """The reproduction's Monte-Carlo Q table of the expert (``studies/qvalues.py``)."""

    kind: ClassVar[TaskKind] = TaskKind.MCQ

    @property
    def name(self) -> str:
        return "mc-q"

    def run(self) -> None:
        scenario = load_scenario(self.scenario).with_flags(self.flags)
        cfg = scenario.monte_carlo_q
        run = self.run_dir()
        seeds = eval_seeds(scenario.evaluation.seed_offset, cfg.q_block, cfg.q_episodes)
        env = make_env(scenario)
        table = estimate(env, seeds, cfg.q_rollouts, scenario.dqn.gamma, cfg.q_every, seed=0)
        with atomic_path(run.file("qtable.npz")) as tmp:
            table.save(tmp)
        extra = {"states": len(table.q), "mean_se": float(table.se.mean())}
        run.write("summary.json", run_record(self.record_command(), asdict(cfg), **extra))


@registered
@dataclass(frozen=True)
class QErrorTask(SeededTask):
    """A reproduction base's Q error against the ``mc-q`` table."""

    kind: ClassVar[TaskKind] = TaskKind.QERROR

    def run(self) -> None:
        table = QTable.load(Path(self.out).parent.parent / "mc-q" / "qtable.npz")
        checkpoint = base_checkpoint(self)
        model = load_dqn(checkpoint)
        run = self.run_dir()
        settings = {"base_checkpoint": relative_path(checkpoint)}
        extra = {"base": self.base, "seed": self.seed, **q_errors(model, table)}
        run.write("summary.json", run_record(self.record_command(), settings, **extra))


@dataclass(frozen=True)
class DoseTask(LabelledTask):
    """A task of the dose study (``studies/dose_bases.py``); ``root``: the study's bases folder."""

    seed: int = 0
    root: str = ""


@registered
@dataclass(frozen=True)
class DoseLadderTask(DoseTask):
    kind: ClassVar[TaskKind] = TaskKind.DOSE_LADDER

    def run(self) -> None:
        dose_bases.train_ladder(self.resolved(), self.seed, Path(self.root), self.record_command())


@registered
@dataclass(frozen=True)
class DoseRegimeTask(DoseTask):
    kind: ClassVar[TaskKind] = TaskKind.DOSE_REGIME
    regime: str = ""

    def run(self) -> None:
        command = self.record_command()
        dose_bases.train_regime(self.resolved(), self.regime, self.seed, Path(self.root), command)


@registered
@dataclass(frozen=True)
class DoseBcqTask(DoseTask):
    kind: ClassVar[TaskKind] = TaskKind.DOSE_BCQ

    def run(self) -> None:
        dose_bases.train_bcq(self.resolved(), self.seed, Path(self.root), self.record_command())


@registered
@dataclass(frozen=True)
class GroundTruthTask(DoseTask):
    kind: ClassVar[TaskKind] = TaskKind.DOSE_GT

    def run(self) -> None:
        scenario, run = self.resolved(), self.run_dir()
        dose_bases.build_ground_truth(scenario, Path(self.root), run, self.record_command())


@registered
@dataclass(frozen=True)
class DoseQErrorTask(DoseTask):
    kind: ClassVar[TaskKind] = TaskKind.DOSE_QERROR

    def run(self) -> None:
        scenario, run, root = self.resolved(), self.run_dir(), Path(self.root)
        table = root.parent / "ground-truth" / "ground_truth.npz"
        rows = dose_bases.measure_q_errors(scenario, root, table)
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        run.write("q_errors.csv", text.getvalue())
        settings = {"ground_truth": relative_path(table)}
        run.write("summary.json", run_record(self.record_command(), settings, bases=len(rows)))


@registered
@dataclass(frozen=True)
class InterveneTask(LabelledTask):
    """One variant of the intervention study: the base ``checkpoint`` changed by ``ladder``
    at ``level`` (``agents/interventions.py``; its random parts drawn from ``base_seed``
    alone, so a base's variants share them), saved as ``model.zip``. Its record holds the
    base's and the variant's Q errors against the ground truth ``table`` (``q_errors``, the
    value and advantage parts among them) and the base's ``env_steps``."""

    kind: ClassVar[TaskKind] = TaskKind.INTERVENE
    checkpoint: str = ""
    table: str = ""
    ladder: Ladder = Ladder.BASE
    level: float = 0.0
    base_seed: int = 0
    noise: float = 0.1

    def run(self) -> None:
        checkpoint, run = Path(self.checkpoint), self.run_dir()
        truth = gt.GroundTruth.load(Path(self.table))
        model = load_dqn(checkpoint)
        before = gt.q_errors(model, truth)
        seed = stream_seed("intervention", self.base_seed)
        intervene(model, self.ladder, self.level, truth.obs, seed, self.noise)
        save_model(model, run.file("model.zip"))
        base_record = read_record(checkpoint.parent / "summary.json")
        settings = {
            "base_checkpoint": relative_path(checkpoint),
            "ground_truth": relative_path(Path(self.table)),
            "ladder": self.ladder,
            "level": self.level,
            "noise": self.noise,
            "intervention_seed": seed,
        }
        extra = {
            "base_seed": self.base_seed,
            "env_steps": base_record.get("env_steps"),
            "base_q_errors": before,
            "q_errors": gt.q_errors(model, truth),
        }
        run.write("summary.json", run_record(self.record_command(), settings, **extra))


def base_checkpoint(task: SeededTask) -> Path:
    """The checkpoint a reproduction task's seed trained for its base (``seedS/train-BASE``)."""
    return Path(task.out).parent / f"train-{task.base}" / "model.zip"


def _adapt_run(
    task: Task,
    scenario: str,
    gap: float,
    regime: str | None,
    checkpoint: Path | None,
    reference: Path | None,
    source_gap: float = BASE_GAP_PX,
    steps: int | None = None,
) -> AdaptRun:
    request = AdaptRequest(
        base=task.base,
        gap=gap,
        regime=regime,
        seed=task.seed,
        base_checkpoint=checkpoint,
        scenario=scenario,
        out=Path(task.out),
        force=True,
        no_progress=True,
        sim=task.sim,
        flags=task.flags,
        scratch_reference=reference,
        source_gap=source_gap,
        steps=steps,
    )
    return prepare(request, task.record_command())
