"""Running a study's tasks: one at a time in a process (``run_task``), on a local process
pool or on Ray (``execute``), phase after phase (``run_study``).

Tasks of one configuration (``Task.ensemble_key``) are grouped into ensembles of up to
``ensemble`` members (``groups``; ``[sim] ensemble_size`` unless the study says), and a group
is the unit the pool or Ray runs (``run_group``): one process trains its members together
(``agents/ensemble.py``). With ``ensemble`` >= 2 a group of one is an ensemble of one (a
member's numbers do not depend on its group); ``ensemble`` 1 runs every task on SB3's
single-run loop, the reproduction's path. A finished task (its
``summary.json`` exists) is skipped on restart and never joins a group; a failed one is
reported and does not stop the others. On Ray a group lost with its node is retried elsewhere,
whole (``RAY_TASK_RETRIES``); its members write their records only at its end, so nothing is
written twice. Every task's record carries its commit; ``check_provenance`` refuses to mix
commits.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from intersection_adapt import provenance
from intersection_adapt.atomic import write_atomic
from intersection_adapt.errors import UsageError
from intersection_adapt.studies.plan import plan
from intersection_adapt.studies.study_run import Design, Executor, StudyRun
from intersection_adapt.studies.tasks import Task

RAY_TASK_RETRIES = 3  # a task whose worker or node dies is run again, up to this many times
#: Ray runs its workers at nice 15 by default (``worker_niceness``), so on a busy machine they
#: starve beside anything at nice 0: importing torch took 56.8 s in such a worker beside two
#: training processes, 2.7 s at 0. A cluster this process starts gives its workers the local
#: pool's priority; one joined with ``--address`` keeps its own setting.
RAY_WORKER_NICENESS = 0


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


def groups(tasks: list[Task], size: int) -> list[list[Task]]:
    """``tasks`` as the units to run, in plan order: unfinished tasks of one ensemble key in
    groups of up to ``size``, every other task alone."""
    out: list[list[Task]] = []
    filling: dict[tuple, list[Task]] = {}
    for task in tasks:
        key = task.ensemble_key() if size > 1 else None
        if key is None or (Path(task.out) / "summary.json").is_file():
            out.append([task])
            continue
        group = filling.get(key)
        if group is None or len(group) == size:
            group = filling[key] = []
            out.append(group)
        group.append(task)
    return out


def run_group(group: list[Task], together: bool = True) -> list[dict[str, object]]:
    """Run one unit in this process: a task alone (``run_task``), or its tasks as one ensemble
    (the members' statuses; never raises). Tasks the ensemble refuses to hold together
    (``EnsembleMismatch``: e.g. bases whose Adam step counts differ) run as one ensemble per
    base checkpoint, or one ensemble of one after another when they share one.

    With ``together`` (a study of ``--ensemble`` K >= 2), an unfinished task that can train in
    an ensemble does so even alone, as an ensemble of one: a member's numbers do not depend on
    K (``agents/ensemble.py``), so a unit left with one member by a resume, or a rerun of one
    task, gives the numbers it would have given in any ensemble. Without it (``--ensemble 1``)
    each task runs SB3's single-run loop (``run_task``), the reproduction's path."""
    provenance.remember_start()
    first = group[0]
    finished = (Path(first.out) / "summary.json").is_file()
    if len(group) == 1 and (not together or finished or first.ensemble_key() is None):
        return [run_task(first)]
    import torch

    from intersection_adapt.agents.ensemble import EnsembleMismatch

    torch.set_num_threads(1)
    start = time.perf_counter()
    try:
        type(group[0]).run_together(group)
        status = "done"
    except EnsembleMismatch as err:
        parts = _by_checkpoint(group)
        if len(group) == 1:  # cannot happen for one member; the single path, to be safe
            return [run_task(first) | {"alone": str(err)}]
        if len(parts) == 1:  # one base for all: nothing to split, so one at a time
            return [r | {"alone": str(err)} for t in group for r in run_group([t])]
        return [r for part in parts for r in run_group(part)]
    except BaseException as err:  # a failed ensemble fails its members, the others go on
        status = f"failed ({type(err).__name__}: {err})"
        for task in group:
            Path(task.out).mkdir(parents=True, exist_ok=True)
            (Path(task.out) / "error.txt").write_text(traceback.format_exc())
    seconds = time.perf_counter() - start
    return [
        {
            "task": t.name,
            "status": status,
            "seconds": seconds,
            "ensemble": len(group),
            "provenance": _task_provenance(t),
        }
        for t in group
    ]


def _by_checkpoint(group: list[Task]) -> list[list[Task]]:
    """``group`` split by base checkpoint, in order: bases whose Adam step counts differ (BC
    bases of different data sizes) cannot share one ensemble, but each base's retraining
    seeds can."""
    parts: dict[object, list[Task]] = {}
    for task in group:
        parts.setdefault(getattr(task, "checkpoint", None), []).append(task)
    return list(parts.values())


def run_task(task: Task) -> dict[str, object]:
    """Run one task in this process; returns its status (never raises)."""
    import torch

    provenance.remember_start()
    torch.set_num_threads(1)
    out = Path(task.out)
    if (out / "summary.json").is_file():
        return {"task": task.name, "status": "skipped", "provenance": _task_provenance(task)}
    start = time.perf_counter()
    try:
        task.run()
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


def run_local(
    units: list[list[Task]], workers: int, on_result: Callable[[dict], None], together: bool
) -> list[dict]:
    """Run units (``groups``) on a local process pool; results in completion order."""
    results: list[dict] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for future in as_completed([pool.submit(run_group, u, together) for u in units]):
            for result in future.result():
                results.append(result)
                on_result(result)
    return results


def run_ray(
    units: list[list[Task]],
    workers: int,
    on_result: Callable[[dict], None],
    address: str | None,
    together: bool,
) -> list[dict]:
    """Run units (``groups``) on Ray; a unit whose worker or node dies is retried whole
    (``RAY_TASK_RETRIES``), and one lost for good is reported as failed, like one that
    raised."""
    import ray

    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                log_to_driver=False,
                _system_config={"worker_niceness": RAY_WORKER_NICENESS},
            )
    remote = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(run_group)
    pending = {remote.remote(u, together): u for u in units}
    results: list[dict] = []
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            unit = pending.pop(ref)
            try:
                got = ray.get(ref)
            except Exception as err:  # lost with its node after every retry
                message = str(err).splitlines()[0] if str(err) else type(err).__name__
                got = [{"task": t.name, "status": f"failed (ray: {message})"} for t in unit]
            for result in got:
                results.append(result)
                on_result(result)
    return results


def execute(
    tasks: list[Task],
    executor: Executor,
    workers: int,
    on_result: Callable[[dict], None],
    address: str | None = None,
    ensemble: int = 1,
) -> list[dict]:
    """Run tasks locally (a process pool) or on Ray, in ensembles of up to ``ensemble``
    members (``groups``); one result per task, in completion order."""
    units, together = groups(tasks, ensemble), ensemble > 1
    if executor == Executor.RAY:
        return run_ray(units, workers, on_result, address, together)
    return run_local(units, workers, on_result, together)


def run_study(study: StudyRun, here: dict, on_result: Callable[[dict], None]) -> dict:
    """Run every phase; write and return ``study.json`` (provenance, tasks, wall time)."""
    start = time.perf_counter()
    results: list[dict] = []
    size = study.ensemble_size()
    seen: set[str] = set()
    while True:  # a plan may grow once its first phases are done (``learnability_plan``)
        phases = [[t for t in phase if t.name not in seen] for phase in plan(study)]
        phases = [phase for phase in phases if phase]
        if not phases:
            break
        for phase in phases:
            results += execute(phase, study.executor, study.workers, on_result, study.address, size)
            seen.update(t.name for t in phase)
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
        "ensemble": size,
        "wall_s": time.perf_counter() - start,
        "tasks": sorted(results, key=lambda r: r["task"]),
    }
    write_atomic(study.out / "study.json", json.dumps(record, indent=2) + "\n")
    AFTER.get(study.design, lambda s: None)(study)
    return record


def write_pilot_budgets(study: StudyRun) -> None:
    """After a pilot: its budgets table (``pilot.PILOT_TABLE``), if any run finished."""
    from intersection_adapt.config import load_scenario
    from intersection_adapt.studies import pilot

    scenario = load_scenario(study.scenario)
    cells = pilot.load_pilot(study.out, scenario)
    if cells:
        write_atomic(study.out / pilot.PILOT_TABLE, pilot.to_markdown(cells, scenario))


def write_learnability(study: StudyRun) -> None:
    """After a learnability study (or a part of it): its table and one row per run."""
    from intersection_adapt.config import load_scenario
    from intersection_adapt.studies import learnability as ln

    cfg = load_scenario(study.scenario).learnability_study
    runs = ln.all_runs(study.out, cfg)
    if not runs:
        return
    screen = ln.screen_runs(study.out, cfg, study.seeds)
    chosen = [] if screen is None else [cfg.variants[0], *ln.choose(screen, cfg)]
    write_atomic(study.out / ln.ROWS, ln.to_csv(runs))
    write_atomic(study.out / ln.TABLE, ln.to_markdown(runs, cfg, chosen))


#: What a design writes once its tasks are done, beyond ``study.json``.
AFTER: dict[Design, Callable[[StudyRun], None]] = {
    Design.PILOT: write_pilot_budgets,
    Design.LEARNABILITY: write_learnability,
}
