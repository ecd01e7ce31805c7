"""The multi-seed study of the crossing: ``python -m intersection_adapt.study``.

    python -m intersection_adapt.study --seeds 5 --out results/intersection
        [--executor local|ray] [--address ADDR] [--workers N] [--scenario gap80]
        [--target-scenario gap120] [--allow-mixed]

Per seed it trains the DQN and BC bases on the original rule, adapts each of them and a fresh
network (``scratch``) to the target rule, and measures the bases' Q-value error against a
Monte-Carlo estimate of the expert's Q (``qvalues.py``). Tasks are independent runs of the
``train`` / ``adapt`` commands, each in its own folder ``seedS/NAME``; a finished task (its
``summary.json`` exists) is skipped on restart, a failed one is reported and does not stop the
others. ``--executor ray`` runs the same tasks on Ray (``--address`` joins a running cluster,
else a local one starts; install the ``[ray]`` extra); a task lost with its node is retried on
another (``RAY_TASK_RETRIES``). Every task records its commit; the study refuses to start from
a dirty tree, or to add to results made at another commit, unless ``--allow-mixed``.
``python -m intersection_adapt.report`` turns the results into ``results/REPORT.md``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from intersection_adapt import provenance
from intersection_adapt.cli import (
    Parser,
    UsageError,
    command_line,
    positive_int,
    run_cli,
    run_record,
    seed_int,
    writable_dir,
    write_atomic,
)
from intersection_adapt.config import load_scenario
from intersection_adapt.seeds import MAX_SEED

ADAPT_BASES = ("dqn", "bc", "scratch")
RAY_TASK_RETRIES = 3  # a task whose worker or node dies is run again, up to this many times
#: Test hook (``tests/test_study_ray.py``): a worker that sees this variable kills its own Ray
#: node (its raylet) the first time a task starts there; the value is a marker file's path.
KILL_NODE_ENV = "INTERSECTION_ADAPT_TEST_KILL_NODE"


@dataclass(frozen=True)
class Task:
    """One run: ``train`` a base, ``adapt`` from a base, ``qerror`` of a base, or ``mcq``."""

    kind: str
    seed: int
    base: str
    out: str
    scenario: str
    target_scenario: str

    @property
    def name(self) -> str:
        return f"seed{self.seed}/{self.kind}-{self.base}" if self.kind != "mcq" else "mc-q"


def plan(seeds: list[int], out: Path, scenario: str, target: str) -> list[list[Task]]:
    """Two phases: bases and the Q estimate, then adaptations and base Q errors."""

    def task(kind: str, seed: int, base: str) -> Task:
        name = f"seed{seed}/{kind}-{base}" if kind != "mcq" else "mc-q"
        return Task(kind, seed, base, str(out / name), scenario, target)

    first = [task("train", s, b) for s in seeds for b in ("dqn", "bc")] + [task("mcq", 0, "expert")]
    second = [task("adapt", s, b) for s in seeds for b in ADAPT_BASES]
    second += [task("qerror", s, b) for s in seeds for b in ("dqn", "bc")]
    return [first, second]


def _base_checkpoint(task: Task) -> str:
    return str(Path(task.out).parent / f"train-{task.base}" / "model.zip")


def run_task(task: Task) -> dict[str, object]:
    """Run one task in this process; returns its status (never raises)."""
    import torch

    torch.set_num_threads(1)
    out = Path(task.out)
    if (out / "summary.json").is_file():
        return {"task": task.name, "status": "skipped", "provenance": _task_provenance(task)}
    _maybe_kill_own_node()
    start = time.perf_counter()
    try:
        if task.kind == "train":
            from intersection_adapt import train

            gap = load_scenario(task.scenario).rule.gap_px
            rc = train.main(
                [
                    "--base",
                    task.base,
                    "--gap",
                    str(gap),
                    "--scenario",
                    task.scenario,
                    "--seed",
                    str(task.seed),
                    "--out",
                    str(out),
                    "--no-progress",
                    "--force",
                ]
            )
        elif task.kind == "adapt":
            from intersection_adapt import adapt

            gap = load_scenario(task.target_scenario).rule.gap_px
            argv = [
                "--base",
                task.base,
                "--gap",
                str(gap),
                "--scenario",
                task.target_scenario,
                "--seed",
                str(task.seed),
                "--out",
                str(out),
                "--no-progress",
                "--force",
            ]
            if task.base != "scratch":
                argv += ["--base-checkpoint", _base_checkpoint(task)]
            rc = adapt.main(argv)
        elif task.kind == "mcq":
            rc = _run_mcq(task)
        else:
            rc = _run_qerror(task)
        status = "done" if rc == 0 else f"failed (exit {rc})"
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


def _run_mcq(task: Task) -> int:
    from intersection_adapt.env import make_env
    from intersection_adapt.qvalues import estimate
    from intersection_adapt.runs import RunDir
    from intersection_adapt.seeds import eval_seeds

    scenario = load_scenario(task.scenario)
    cfg = scenario.study
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    seeds = eval_seeds(scenario.evaluation.seed_offset, cfg.q_block, cfg.q_episodes)
    table = estimate(
        make_env(scenario), seeds, cfg.q_rollouts, scenario.dqn.gamma, cfg.q_every, seed=0
    )
    tmp = run.file(".qtable.tmp.npz")
    table.save(tmp)
    tmp.replace(run.file("qtable.npz"))
    run.write(
        "summary.json",
        run_record("study:mcq", asdict(cfg), states=len(table.q), mean_se=float(table.se.mean())),
    )
    return 0


def _run_qerror(task: Task) -> int:
    from intersection_adapt.checkpoints import load_dqn
    from intersection_adapt.qvalues import QTable, q_errors
    from intersection_adapt.runs import RunDir

    table = QTable.load(Path(task.out).parent.parent / "mc-q" / "qtable.npz")
    model = load_dqn(_base_checkpoint(task))
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    run.write(
        "summary.json",
        run_record(
            "study:qerror",
            {"base_checkpoint": _base_checkpoint(task)},
            base=task.base,
            seed=task.seed,
            **q_errors(model, table),
        ),
    )
    return 0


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
    results = []
    if executor == "ray":
        import ray

        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(
                    num_cpus=workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    ignore_reinit_error=True,
                )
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
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_task, t) for t in tasks]
        for f in as_completed(futures):
            results.append(f.result())
            on_result(results[-1])
    return results


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m intersection_adapt.study", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=positive_int, default=5)
    p.add_argument("--first-seed", type=seed_int, default=0)
    p.add_argument("--out", type=Path, default=Path("results/intersection"))
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument(
        "--address",
        default=None,
        help="Ray: join this running cluster (e.g. ray://host:10001 or host:6379)",
    )
    p.add_argument(
        "--allow-mixed",
        action="store_true",
        help="run from a dirty tree, or add to results made at another commit",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="parallel tasks (default: one per core)",
    )
    p.add_argument("--scenario", default="gap80", help="the original task (default gap80)")
    p.add_argument("--target-scenario", default="gap120", help="the adapted task (gap120)")
    args = p.parse_args(argv)
    if args.first_seed + args.seeds > MAX_SEED:
        raise UsageError(f"--first-seed + --seeds must not exceed {MAX_SEED}")
    for name in (args.scenario, args.target_scenario):  # fail early on a bad name
        load_scenario(name)
    if args.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UsageError("--executor ray needs the [ray] extra (pip install ray)") from None
    elif args.address:
        raise UsageError("--address is for --executor ray")
    writable_dir(args.out, "--out")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    phases = plan(seeds, args.out, args.scenario, args.target_scenario)
    here = provenance.provenance()
    here_label = provenance.of_record(here)
    earlier = [
        provenance.of_file(Path(t.out) / "summary.json")
        for ph in phases
        for t in ph
        if (Path(t.out) / "summary.json").is_file()
    ]
    problem = provenance.mixture([here_label, *earlier])
    if problem and not args.allow_mixed:
        raise UsageError(
            f"refusing to mix {problem}; commit your changes, use a fresh --out, "
            "or pass --allow-mixed"
        )
    total = sum(len(ph) for ph in phases)
    counts = {"done": 0, "skipped": 0, "failed": 0}
    from tqdm import tqdm

    bar = tqdm(total=total, desc="study tasks", unit="task")

    def on_result(r: dict) -> None:
        key = "failed" if str(r["status"]).startswith("failed") else r["status"]
        counts[key] += 1
        bar.update(1)
        bar.set_postfix(counts | {"running": min(args.workers, total - bar.n)})
        if key == "failed":
            tqdm.write(f"task {r['task']} {r['status']}")

    start = time.perf_counter()
    results = []
    for phase in phases:
        results += execute(phase, args.executor, args.workers, on_result, args.address)
    bar.close()
    labels = [r.get("provenance", "unknown") for r in results]
    write_atomic(
        args.out / "study.json",
        json.dumps(
            {
                "command": command_line("intersection_adapt.study", argv),
                **here,
                "mixed": provenance.mixture(labels),
                "allow_mixed": args.allow_mixed,
                "seeds": seeds,
                "executor": args.executor,
                "workers": args.workers,
                "wall_s": time.perf_counter() - start,
                "tasks": sorted(results, key=lambda r: r["task"]),
            },
            indent=2,
        )
        + "\n",
    )
    print(
        f"study: {counts['done']} done, {counts['skipped']} skipped, {counts['failed']} failed "
        f"in {time.perf_counter() - start:.0f} s; results in {args.out}/"
    )
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
