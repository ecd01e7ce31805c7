"""The multi-seed study of the crossing, as tasks run on a local process pool or on Ray.

Per seed it trains the DQN and BC bases on the original rule, adapts each of them and a fresh
network (``scratch``) to the target rule, and measures the bases' Q-value error against a
Monte-Carlo estimate of the expert's Q (``analysis/qvalues.py``). Each task calls the harness
(``train_base``, ``run_adaptation``) in its own folder ``seedS/NAME``; a finished task (its
``summary.json`` exists) is skipped on restart, a failed one is reported and does not stop the
others. On Ray a task lost with its node is retried elsewhere (``RAY_TASK_RETRIES``). Every
task's record carries its commit; ``check_provenance`` refuses to mix commits.
"""

from __future__ import annotations

import os
import signal
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from intersection_adapt import provenance
from intersection_adapt.atomic import atomic_path
from intersection_adapt.cli import UsageError, run_record
from intersection_adapt.config import load_scenario

ADAPT_BASES = ("dqn", "bc", "scratch")
TRAIN_BASES = ("dqn", "bc")
RAY_TASK_RETRIES = 3  # a task whose worker or node dies is run again, up to this many times
#: Test hook (``tests/test_study_ray.py``): a worker that sees this variable kills its own Ray
#: node (its raylet) the first time a task starts there; the value is a marker file's path.
KILL_NODE_ENV = "INTERSECTION_ADAPT_TEST_KILL_NODE"


@dataclass(frozen=True)
class Task:
    """One run: ``train`` a base, ``adapt`` from a base, ``qerror`` of a base, or ``mcq``.

    Attributes:
        kind, seed, base: what runs.
        out: its folder.
        scenario, target_scenario: the original and the adapted task's scenarios.
        command: the study's command as typed (every task's record names it).
    """

    kind: str
    seed: int
    base: str
    out: str
    scenario: str
    target_scenario: str
    command: str = ""
    sim: str | None = None
    flags: str | None = None
    gap: float | None = None  # transfer tasks: the target rule [px]
    regime: str | None = None  # transfer tasks: the retraining regime
    scratch: str | None = None  # transfer tasks: the scratch run of the same seed (its folder)
    label: str = ""  # transfer and dose tasks: the name (its folder under the study's)
    checkpoint: str | None = None  # dose adaptations: the base checkpoint retrained
    root: str | None = None  # dose tasks: the study's bases folder

    @property
    def name(self) -> str:
        if self.label:
            return self.label
        return f"seed{self.seed}/{self.kind}-{self.base}" if self.kind != "mcq" else "mc-q"


@dataclass(frozen=True)
class StudyRun:
    """A whole study: its seeds, folder, scenarios and executor."""

    seeds: list[int]
    out: Path
    scenario: str = "gap80"
    target_scenario: str = "gap120"
    executor: str = "local"
    workers: int = 1
    address: str | None = None
    command: str = ""
    sim: str | None = None
    flags: str | None = None
    design: str = "reproduction"  # "transfer" (``transfer_plan``) or "dose" (``dose_plan``)


def transfer_label(flags: str, gap: float, regime: str, seed: int, base: str) -> str:
    """A transfer task's name and folder: ``FLAGS/gapG/REGIME/seedS/BASE``."""
    return f"{flags}/gap{gap:g}/{regime}/seed{seed}/{base}"


def transfer_plan(study: StudyRun) -> list[list[Task]]:
    """The family's transfer study (``[transfer_study]``): scratch runs first, then the bases'
    (each pointed at the scratch run of its seed, mode and target, for its transfer ratio)."""
    cfg = load_scenario(study.scenario).transfer_study

    def task(flags: str, gap: float, regime: str, seed: int, base: str) -> Task:
        label = transfer_label(flags, gap, regime, seed, base)
        scratch = study.out / transfer_label(flags, gap, cfg.regime, seed, "scratch")
        return Task(
            "transfer",
            seed,
            base,
            str(study.out / label),
            study.scenario,
            study.scenario,
            study.command,
            study.sim,
            flags,
            gap,
            regime,
            None if base == "scratch" or "scratch" not in cfg.bases else str(scratch),
            label,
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
    first = [t for t in headline if t.base == "scratch"]
    return [first, [t for t in headline if t.base != "scratch"] + ablation]


def dose_plan(study: StudyRun) -> list[list[Task]]:
    """The crossing's dose-response study (``[dose_study]``, ``harness/dose.py``): the bases
    (longest runs first), then the ground truth and every base's adaptation to the target
    (one per study seed), then every base's Q error."""
    from intersection_adapt.harness import dose

    cfg = load_scenario(study.scenario).dose_study
    root = study.out / "bases"

    def task(kind: str, label: str, seed: int = 0, **extra) -> Task:
        fields = (study.scenario, study.scenario, study.command, study.sim, study.flags)
        out = str(study.out / label)
        return Task(kind, seed, "dqn", out, *fields, label=label, root=str(root), **extra)

    first = [task("dose-ladder", f"bases/dqn-budget/seed{s}", s) for s in cfg.ladder_seeds]
    first += [
        task("dose-regime", f"bases/{dose.regime_label(r, s)}", s, regime=r)
        for r in cfg.regimes
        for s in cfg.regime_seeds
    ]
    first += [task("dose-bcq", f"bases/bc-q/seed{s}", s) for s in cfg.bcq_seeds]
    second = [task("dose-gt", "ground-truth")]
    for label in dose.base_labels(load_scenario(study.scenario)):
        base = "bc" if dose.kind_of(label) == "bc-q" else "dqn"
        for s in study.seeds:
            second.append(
                replace(
                    task("transfer", f"adapt/{label}/seed{s}", s, gap=cfg.target_px),
                    base=base,
                    checkpoint=str(root / label / "model.zip"),
                )
            )
    return [first, second, [task("dose-qerror", "q-errors")]]


def plan(study: StudyRun) -> list[list[Task]]:
    """Two phases: bases and the Q estimate, then adaptations and base Q errors (or, for the
    ``transfer`` design, ``transfer_plan``)."""
    if study.design == "transfer":
        return transfer_plan(study)
    if study.design == "dose":
        return dose_plan(study)

    def task(kind: str, seed: int, base: str) -> Task:
        name = f"seed{seed}/{kind}-{base}" if kind != "mcq" else "mc-q"
        out = str(study.out / name)
        return Task(
            kind,
            seed,
            base,
            out,
            study.scenario,
            study.target_scenario,
            study.command,
            study.sim,
            study.flags,
        )

    seeds = study.seeds
    first = [task("train", s, b) for s in seeds for b in TRAIN_BASES] + [task("mcq", 0, "expert")]
    second = [task("adapt", s, b) for s in seeds for b in ADAPT_BASES]
    second += [task("qerror", s, b) for s in seeds for b in TRAIN_BASES]
    return [first, second]


def validate(study: StudyRun) -> None:
    """Check seeds, scenarios, executor and output folder before any work.

    Raises:
        UsageError, ScenarioError: bad input.
    """
    from intersection_adapt.cli import require_module, writable_dir
    from intersection_adapt.seeds import MAX_SEED

    if max(study.seeds) >= MAX_SEED:
        raise UsageError(f"--first-seed + --seeds must not exceed {MAX_SEED}")
    for name in (study.scenario, study.target_scenario):
        load_scenario(name)
    if study.design == "transfer":
        _check_transfer_bases(study)
    if study.design == "dose":
        _check_dose(study)
    if study.executor == "ray":
        require_module("ray", "--executor ray needs the [ray] extra (pip install ray)")
    elif study.address:
        raise UsageError("--address is for --executor ray")
    writable_dir(study.out, "--out")


def _check_transfer_bases(study: StudyRun) -> None:
    """Every shipped base and target the transfer plan needs exists and fits, before any work.

    Raises:
        UsageError, ScenarioError: a missing base, a target no gap reaches, or a bad mode.
    """
    from intersection_adapt.agents.checkpoints import check_spaces
    from intersection_adapt.harness.adapt import BASE_GAP_PX
    from intersection_adapt.harness.train import shipped_checkpoint
    from intersection_adapt.harness.vecenv import BatchedVecEnv

    base = load_scenario(study.scenario)
    needed = {(t.flags, t.gap, t.base) for phase in transfer_plan(study) for t in phase}
    for flags, gap, kind in sorted(needed):
        scenario = base.with_flags(flags).with_gap(gap)
        if kind != "scratch":
            path = shipped_checkpoint(kind, BASE_GAP_PX, scenario)
            check_spaces(path, *BatchedVecEnv.spaces_of(scenario))


def _check_dose(study: StudyRun) -> None:
    """The dose design's target can be met and its ground-truth sources exist.

    Raises:
        UsageError, ScenarioError: a target no gap reaches, or an unknown source.
    """
    from intersection_adapt.config import check_gap
    from intersection_adapt.harness import dose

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


def check_provenance(study: StudyRun, allow_mixed: bool) -> dict[str, object]:
    """This checkout's provenance; refuses a dirty tree or earlier results from another commit.

    Raises:
        UsageError: a mixture, without ``allow_mixed``.
    """
    here = provenance.provenance()
    earlier = [
        provenance.of_file(Path(t.out) / "summary.json")
        for phase in plan(study)
        for t in phase
        if (Path(t.out) / "summary.json").is_file()
    ]
    problem = provenance.mixture([provenance.of_record(here), *earlier])
    if problem and not allow_mixed:
        raise UsageError(
            f"refusing to mix {problem}; commit your changes, use a fresh --out, "
            "or pass --allow-mixed"
        )
    return here


def _base_checkpoint(task: Task) -> Path:
    return Path(task.out).parent / f"train-{task.base}" / "model.zip"


def run_task(task: Task) -> dict[str, object]:
    """Run one task in this process; returns its status (never raises)."""
    import torch

    torch.set_num_threads(1)
    out = Path(task.out)
    if (out / "summary.json").is_file():
        return {"task": task.name, "status": "skipped", "provenance": _task_provenance(task)}
    _maybe_kill_own_node()
    start = time.perf_counter()
    runners = {
        "train": _run_train,
        "adapt": _run_adapt,
        "mcq": _run_mcq,
        "qerror": _run_qerror,
        "transfer": _run_adapt,
        "dose-ladder": _run_dose,
        "dose-regime": _run_dose,
        "dose-bcq": _run_dose,
        "dose-gt": _run_dose,
        "dose-qerror": _run_dose,
    }
    try:
        runners[task.kind](task)
        status = "done"
    except BaseException as err:  # a failed task is reported, the others go on
        status = f"failed ({type(err).__name__}: {err})"
        out.mkdir(parents=True, exist_ok=True)
        (out / "error.txt").write_text(traceback.format_exc())
    return {
        "task": task.name,
        "status": status,
        "seconds": time.perf_counter() - start,
        "provenance": _task_provenance(task),
    }


def _task_provenance(task: Task) -> str:
    return provenance.of_file(Path(task.out) / "summary.json")


def _maybe_kill_own_node() -> None:
    """The fault-injection hook (``KILL_NODE_ENV``): SIGKILL this worker's raylet, once."""
    marker = os.environ.get(KILL_NODE_ENV)
    if not marker:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.write(fd, f"{os.getpid()} {os.getppid()}\n".encode())
    os.close(fd)
    os.kill(os.getppid(), signal.SIGKILL)  # the raylet that started this worker
    os._exit(1)


def _task_command(task: Task) -> str:
    return f"{task.command} (task {task.name})" if task.command else f"study task {task.name}"


def _run_train(task: Task) -> None:
    from intersection_adapt.harness.runs import RunDir
    from intersection_adapt.harness.train import TrainRun, train_base

    scenario = load_scenario(task.scenario).with_sim(task.sim).with_flags(task.flags)
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    steps = scenario.train.steps
    train_base(TrainRun(task.base, scenario, task.seed, steps, run, command=_task_command(task)))


def _run_adapt(task: Task) -> None:
    """An adaptation: a reproduction task (``adapt``: the base this seed trained, to the target
    scenario's rule) or a transfer task (its own gap and regime, the shipped base of its mode,
    paired with its scratch run)."""
    from intersection_adapt.harness.adapt import AdaptRequest, prepare, run_adaptation

    gap = task.gap or load_scenario(task.target_scenario).rule.gap_px
    own_base = task.kind == "adapt" and task.base != "scratch"
    checkpoint = _base_checkpoint(task) if own_base else None
    request = AdaptRequest(
        base=task.base,
        gap=gap,
        regime=task.regime,
        seed=task.seed,
        base_checkpoint=Path(task.checkpoint) if task.checkpoint else checkpoint,
        scenario=task.target_scenario,
        out=Path(task.out),
        force=True,
        no_progress=True,
        sim=task.sim,
        flags=task.flags,
        scratch_reference=None if task.scratch is None else Path(task.scratch),
    )
    run_adaptation(prepare(request, _task_command(task)))


def _run_dose(task: Task) -> None:
    """A dose-study task (``harness/dose.py``): a base kind's training, the ground truth, or
    every base's Q error."""
    import csv
    import io

    from intersection_adapt.harness import dose
    from intersection_adapt.harness.runs import RunDir

    scenario = load_scenario(task.scenario).with_sim(task.sim).with_flags(task.flags)
    root, command = Path(task.root or ""), _task_command(task)
    if task.kind == "dose-ladder":
        dose.train_ladder(scenario, task.seed, root, command)
    elif task.kind == "dose-regime":
        dose.train_regime(scenario, task.regime or "", task.seed, root, command)
    elif task.kind == "dose-bcq":
        dose.train_bcq(scenario, task.seed, root, command)
    elif task.kind == "dose-gt":
        run = RunDir(Path(task.out))
        run.prepare(force=True)
        dose.build_ground_truth(scenario, root, run, command)
    else:
        run = RunDir(Path(task.out))
        run.prepare(force=True)
        table = root.parent / "ground-truth" / "ground_truth.npz"
        rows = dose.measure_q_errors(scenario, root, table)
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        run.write("q_errors.csv", text.getvalue())
        settings = {"ground_truth": str(table)}
        run.write("summary.json", run_record(command, settings, bases=len(rows)))


def _run_mcq(task: Task) -> None:
    from intersection_adapt.analysis.qvalues import estimate
    from intersection_adapt.harness.runs import RunDir
    from intersection_adapt.seeds import eval_seeds
    from intersection_adapt.world.env import make_env

    scenario = load_scenario(task.scenario).with_flags(task.flags)
    cfg = scenario.study
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    seeds = eval_seeds(scenario.evaluation.seed_offset, cfg.q_block, cfg.q_episodes)
    env = make_env(scenario)
    table = estimate(env, seeds, cfg.q_rollouts, scenario.dqn.gamma, cfg.q_every, seed=0)
    with atomic_path(run.file("qtable.npz")) as tmp:
        table.save(tmp)
    extra = {"states": len(table.q), "mean_se": float(table.se.mean())}
    run.write("summary.json", run_record(_task_command(task), asdict(cfg), **extra))


def _run_qerror(task: Task) -> None:
    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.analysis.qvalues import QTable, q_errors
    from intersection_adapt.harness.runs import RunDir

    table = QTable.load(Path(task.out).parent.parent / "mc-q" / "qtable.npz")
    model = load_dqn(_base_checkpoint(task))
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    settings = {"base_checkpoint": str(_base_checkpoint(task))}
    extra = {"base": task.base, "seed": task.seed, **q_errors(model, table)}
    run.write("summary.json", run_record(_task_command(task), settings, **extra))


def execute(
    tasks: list[Task],
    executor: str,
    workers: int,
    on_result: Callable[[dict], None],
    address: str | None = None,
) -> list[dict]:
    """Run tasks locally (a process pool) or on Ray; results in completion order.

    On Ray a task whose worker or node dies is retried (``RAY_TASK_RETRIES``); one lost for
    good is reported as failed, like a task that raised.
    """
    results: list[dict] = []
    if executor == "ray":
        import ray

        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        remote = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(run_task)
        pending = {remote.remote(t): t for t in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                task = pending.pop(ref)
                try:
                    results.append(ray.get(ref))
                except Exception as err:  # lost with its node after every retry
                    message = str(err).splitlines()[0] if str(err) else type(err).__name__
                    results.append({"task": task.name, "status": f"failed (ray: {message})"})
                on_result(results[-1])
        return results
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers) as pool:
        for future in as_completed([pool.submit(run_task, t) for t in tasks]):
            results.append(future.result())
            on_result(results[-1])
    return results


def run_study(study: StudyRun, here: dict, on_result: Callable[[dict], None]) -> dict:
    """Run both phases; write and return ``study.json`` (provenance, tasks, wall time)."""
    import json

    start = time.perf_counter()
    results: list[dict] = []
    for phase in plan(study):
        results += execute(phase, study.executor, study.workers, on_result, study.address)
    labels = [r.get("provenance", "unknown") for r in results]
    record = {
        "command": study.command,
        **here,
        "mixed": provenance.mixture(labels),
        "seeds": study.seeds,
        "executor": study.executor,
        "sim": study.sim,
        "flags": study.flags,
        "design": study.design,
        "workers": study.workers,
        "wall_s": time.perf_counter() - start,
        "tasks": sorted(results, key=lambda r: r["task"]),
    }
    from intersection_adapt.atomic import write_atomic

    write_atomic(study.out / "study.json", json.dumps(record, indent=2) + "\n")
    return record
