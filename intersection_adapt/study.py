"""The multi-seed study of the crossing: ``python -m intersection_adapt.study``.

    python -m intersection_adapt.study --seeds 5 --out results/intersection
        [--executor local|ray] [--workers N] [--scenario gap80] [--target-scenario gap120]

Per seed it trains the DQN and BC bases on the original rule, adapts each of them and a fresh
network (``scratch``) to the target rule, and measures the bases' Q-value error against a
Monte-Carlo estimate of the expert's Q (``qvalues.py``). Tasks are independent runs of the
``train`` / ``adapt`` commands, each in its own folder ``seedS/NAME``; a finished task (its
``summary.json`` exists) is skipped on restart, a failed one is reported and does not stop the
others. ``--executor ray`` runs the same tasks on Ray (``ray.init()`` joins a running cluster or
starts a local one; install the ``[ray]`` extra). ``python -m intersection_adapt.report`` turns
the results into ``results/REPORT.md``.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from intersection_adapt.cli import Parser, UsageError, positive_int, run_cli, run_record
from intersection_adapt.config import load_scenario

ADAPT_BASES = ("dqn", "bc", "scratch")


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
        return {"task": task.name, "status": "skipped"}
    start = time.perf_counter()
    try:
        if task.kind == "train":
            from intersection_adapt import train

            gap = load_scenario(task.scenario).rule.gap_px
            rc = train.main(["--base", task.base, "--gap", str(gap), "--scenario", task.scenario,
                             "--seed", str(task.seed), "--out", str(out), "--no-progress",
                             "--force"])  # fmt: skip
        elif task.kind == "adapt":
            from intersection_adapt import adapt

            gap = load_scenario(task.target_scenario).rule.gap_px
            argv = ["--base", task.base, "--gap", str(gap), "--scenario", task.target_scenario,
                    "--seed", str(task.seed), "--out", str(out), "--no-progress",
                    "--force"]  # fmt: skip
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
    return {"task": task.name, "status": status, "seconds": time.perf_counter() - start}


def _run_mcq(task: Task) -> int:
    from intersection_adapt.env import make_env
    from intersection_adapt.evaluate import eval_seeds
    from intersection_adapt.qvalues import estimate
    from intersection_adapt.runs import RunDir

    scenario = load_scenario(task.scenario)
    cfg = scenario.study
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    seeds = eval_seeds(scenario.evaluation.seed_offset, cfg.q_block, cfg.q_episodes)
    table = estimate(make_env(scenario), seeds, cfg.q_rollouts, scenario.dqn.gamma, cfg.q_every,
                     seed=0)  # fmt: skip
    tmp = run.file(".qtable.tmp.npz")
    table.save(tmp)
    tmp.replace(run.file("qtable.npz"))
    run.write("summary.json", run_record(["study:mcq"], asdict(cfg), states=len(table.q),
                                         mean_se=float(table.se.mean())))  # fmt: skip
    return 0


def _run_qerror(task: Task) -> int:
    from intersection_adapt.checkpoints import load_dqn
    from intersection_adapt.qvalues import QTable, q_errors
    from intersection_adapt.runs import RunDir

    table = QTable.load(Path(task.out).parent.parent / "mc-q" / "qtable.npz")
    model = load_dqn(_base_checkpoint(task))
    run = RunDir(Path(task.out))
    run.prepare(force=True)
    run.write_json("summary.json", {"base": task.base, "seed": task.seed, **q_errors(model, table)})
    return 0


def execute(tasks: list[Task], executor: str, workers: int,
            on_result: Callable[[dict], None]) -> list[dict]:  # fmt: skip
    """Run tasks locally (a process pool) or on Ray; results in completion order."""
    results = []
    if executor == "ray":
        try:
            import ray
        except ImportError:
            raise UsageError("--executor ray needs the [ray] extra (pip install ray)") from None
        if not ray.is_initialized():
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     ignore_reinit_error=True)  # fmt: skip
        remote = ray.remote(num_cpus=1)(run_task)
        pending = {remote.remote(t): t for t in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                results.append(ray.get(ref))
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
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("results/intersection"))
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1,
                   help="parallel tasks (default: one per core)")  # fmt: skip
    p.add_argument("--scenario", default="gap80", help="the original task (default gap80)")
    p.add_argument("--target-scenario", default="gap120", help="the adapted task (gap120)")
    args = p.parse_args(argv)
    for name in (args.scenario, args.target_scenario):  # fail early on a bad name
        load_scenario(name)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    phases = plan(seeds, args.out, args.scenario, args.target_scenario)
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
        results += execute(phase, args.executor, args.workers, on_result)
    bar.close()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "study.json").write_text(json.dumps({
        "command": [sys.executable, "-m", "intersection_adapt.study", *(argv or sys.argv[1:])],
        "seeds": seeds, "executor": args.executor, "workers": args.workers,
        "wall_s": time.perf_counter() - start, "tasks": sorted(results, key=lambda r: r["task"]),
    }, indent=2) + "\n")  # fmt: skip
    print(f"study: {counts['done']} done, {counts['skipped']} skipped, {counts['failed']} failed "
          f"in {time.perf_counter() - start:.0f} s; results in {args.out}/")  # fmt: skip
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
