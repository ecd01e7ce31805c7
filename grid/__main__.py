"""Command line of the grid study: ``python -m grid --out results/grid``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from grid.dp import true_q
from grid.learning import TARGET_ENTRIES, LearnerConfig
from grid.plots import figure_curves, figure_q_tables
from grid.study import ACCURACY_MODES, StudyConfig, StudyResult, run_study, total_episodes
from grid.tables import (
    BASE_TITLES,
    table1_markdown,
    table1_rows,
    table2_markdown,
    table2_rows,
    to_csv,
)
from grid.world import ACTIONS, ORIGINAL, SWAPPED, TASKS
from intersection_adapt.argtypes import Parser, positive_int, seed_below
from intersection_adapt.atomic import atomic_path, write_atomic
from intersection_adapt.errors import UsageError
from intersection_adapt.locks import folder_lock
from intersection_adapt.provenance import provenance, versions

OUTPUTS = (
    "table1.md",
    "table1.csv",
    "table2.md",
    "table2.csv",
    "per_seed.csv",
    "true_q.csv",
    "curves.npz",
    "figure1_true_q.png",
    "figure1_learned_q.png",
    "curves_table1.png",
    "curves_table2.png",
    "run.json",
)
#: where a side study keeps its finished batched calls until it ends (``grid.dose``)
PARTS = ".parts"
QUICK = {"seeds": 3, "episodes": 2000}
RUN_KEYS = ("base", "regime", "retrain_seed", "epi", "epi_censored", "final_accuracy", "auc")


#: the grid's study seeds: numpy's seed range
GRID_SEED = seed_below(2**31)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = Parser(
        prog="python -m grid",
        description="The paper's grid study: Tables 1 and 2 over seeds, with figures.",
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default results/grid)")
    p.add_argument("--quick", action="store_true", help="a first look: 3 seeds, 2000 episodes")
    p.add_argument("--seeds", type=positive_int, default=None, help="number of seeds (default 10)")
    p.add_argument("--first-seed", type=GRID_SEED, default=0, help="first study seed (default 0)")
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="training episodes per network (default 20000)",
    )
    p.add_argument(
        "--target-entry",
        choices=TARGET_ENTRIES,
        default="taken",
        help="entry of the Q-target replaced: taken action's or largest",
    )
    p.add_argument(
        "--accuracy",
        choices=ACCURACY_MODES,
        default="exact",
        help="exact over the 7 starts, or random roll-outs",
    )
    p.add_argument(
        "--rollouts", type=positive_int, default=250, help="roll-outs per evaluation (default 250)"
    )
    p.add_argument(
        "--dose",
        action="store_true",
        help="the dose-response study instead (grid/dose.py; default out results/grid-dose)",
    )
    p.add_argument(
        "--interventions",
        action="store_true",
        help="the Q-error interventions instead (grid/interventions.py; default out "
        "results/grid-interventions)",
    )
    p.add_argument(
        "--pilot",
        action="store_true",
        help="the budget pilot of the exact-Q bases under random+expert instead (grid/pilot.py; "
        "default out results/grid-pilot)",
    )
    p.add_argument("--force", action="store_true", help="overwrite a finished run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    seeds = args.seeds or (QUICK["seeds"] if args.quick else 10)
    episodes = args.episodes or (QUICK["episodes"] if args.quick else 20_000)
    learner = LearnerConfig(episodes=episodes, target_entry=args.target_entry)
    return StudyConfig(
        seeds=seeds,
        first_seed=args.first_seed,
        learner=learner,
        accuracy=args.accuracy,
        rollouts=args.rollouts,
    )


#: the packages whose versions shape the grid's results
PACKAGES = ("numpy", "torch", "numba", "matplotlib")


def _true_q_csv() -> str:
    lines = ["task,y,x,action,q"]
    for name, world in TASKS.items():
        q = true_q(world)
        for c in world.start_cells():
            y, x = divmod(int(c), 3)
            lines += [f"{name},{y},{x},{ACTIONS[a]},{q[c, a]:g}" for a in range(4)]
    return "\n".join(lines) + "\n"


def _per_seed_csv(result: StudyResult) -> str:
    lines = ["table,base,regime,seed,final_acc,epi,mse_star,mse_q"]
    for table, groups in (("1", result.table1), ("2", result.table2)):
        for g in groups:
            for i, seed in enumerate(result.config.seed_list):
                lines.append(
                    f"{table},{g.base or ''},{g.regime.name},{seed},{g.curves[i, -1]:.6g},"
                    f"{g.settling[i].label},{g.mse_star[i]:.6g},{g.mse_q[i]:.6g}"
                )
    return "\n".join(lines) + "\n"


def write_outputs(result: StudyResult, out: Path, command: list[str], wall: float) -> None:
    """Every table, figure and the run record into ``out``."""
    cfg = result.config
    t1, t2 = table1_rows(result), table2_rows(result)
    eps = cfg.learner.episodes
    write_atomic(out / "table1.md", table1_markdown(t1, cfg.seeds, eps))
    write_atomic(out / "table1.csv", to_csv(t1))
    write_atomic(out / "table2.md", table2_markdown(t2, cfg.seeds, eps))
    write_atomic(out / "table2.csv", to_csv(t2))
    write_atomic(out / "per_seed.csv", _per_seed_csv(result))
    write_atomic(out / "true_q.csv", _true_q_csv())
    curves = {f"table1/{g.regime.name}": g.curves for g in result.table1}
    curves |= {f"table2/{g.base}/{g.regime.name}": g.curves for g in result.table2}
    with atomic_path(out / "curves.npz") as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **curves)

    q0, q1 = true_q(ORIGINAL), true_q(SWAPPED)
    figure_q_tables(
        [("true Q, original task", q0, ORIGINAL, q0), ("true Q, swapped task", q1, SWAPPED, q1)],
        out / "figure1_true_q.png",
        cols=2,
    )
    seed0 = cfg.seed_list[0]
    figure_q_tables(
        [
            (f"{g.regime.number}. {g.regime.name} (seed {seed0})", g.q[0], ORIGINAL, g.q[0])
            for g in result.table1
        ],
        out / "figure1_learned_q.png",
    )
    ee = cfg.learner.eval_every
    figure_curves(
        [("Table 1: original task", [(g.regime.name, g.curves) for g in result.table1])],
        ee,
        out / "curves_table1.png",
    )
    figure_curves(
        [
            (
                f"Table 2: swapped task from the {BASE_TITLES.get(b, b)} base",
                [(g.regime.name, g.curves) for g in result.table2 if g.base == b],
            )
            for b in cfg.bases
        ],
        ee,
        out / "curves_table2.png",
    )
    record = {
        "command": command,
        "settings": dataclasses.asdict(cfg),
        "seeds": cfg.seed_list,
        "versions": versions(PACKAGES),
        "wall_seconds": {"total": wall, **result.wall_seconds},
        "training_episodes": total_episodes(cfg),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        **provenance(),
    }
    write_atomic(out / "run.json", json.dumps(record, indent=2) + "\n")


def _csv(keys: tuple[str, ...], rows: list[dict[str, object]]) -> str:
    """Rows as CSV text: ``keys`` as the header, None as an empty field."""
    lines = [",".join(keys)]
    lines += [",".join("" if r[k] is None else f"{r[k]}" for k in keys) for r in rows]
    return "\n".join(lines) + "\n"


def write_tables(
    tables: dict[str, tuple[tuple[str, ...], list[dict[str, object]]]],
    cfg,
    out: Path,
    command: str,
    wall: float,
    wall_parts: dict[str, float],
) -> None:
    """A study's CSV tables (file name -> (columns, rows)) and its ``run.json`` record."""
    for name, (keys, rows) in tables.items():
        write_atomic(out / name, _csv(keys, rows))
    record = {
        "command": command,
        "settings": dataclasses.asdict(cfg),
        **{name.removesuffix(".csv"): len(rows) for name, (_, rows) in tables.items()},
        "versions": versions(PACKAGES),
        "wall_seconds": {"total": wall, **wall_parts},
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        **provenance(),
    }
    write_atomic(out / "run.json", json.dumps(record, indent=2) + "\n")


def write_dose_outputs(result: dict, cfg, out: Path, command: str, wall: float) -> None:
    """The dose-response study's ``bases.csv``, ``runs.csv`` and ``run.json``."""
    bases = [
        {"base": b.index, "kind": b.kind, "seed": b.seed, "episodes": b.episodes}
        | {"mse_star": f"{b.mse_star:.6g}", "mse_q": f"{b.mse_q:.6g}"}
        for b in result["bases"]
    ]
    tables = {
        "bases.csv": (("base", "kind", "seed", "episodes", "mse_star", "mse_q"), bases),
        "runs.csv": (RUN_KEYS, result["runs"]),
    }
    write_tables(tables, cfg, out, command, wall, result["wall_seconds"])


def write_intervention_outputs(result: dict, cfg, out: Path, command: str, wall: float) -> None:
    """The intervention study's ``variants.csv``, ``runs.csv`` and ``run.json``."""
    variants = result["variants"]
    tables = {
        "variants.csv": (tuple(variants[0]), variants),
        "runs.csv": (("variant", *RUN_KEYS[1:]), result["runs"]),
    }
    write_tables(tables, cfg, out, command, wall, result["wall_seconds"])


def write_pilot_outputs(result: dict, cfg, out: Path, command: str, wall: float) -> None:
    """The pilot's ``runs.csv`` (every run read at every budget), ``pilot.md`` (the settled
    share per rate and budget, and the budget chosen) and ``run.json``."""
    keys = ("lr", "base", "retrain_seed", "budget", "settled", "epi", "cost")
    tables = {"runs.csv": (keys, result["runs"])}
    write_tables(tables, cfg, out, command, wall, result["wall_seconds"])
    chosen = result["chosen"]
    lines = [
        "| learning rate / budget (episodes) | settled share |",
        "|---|---:|",
        *(f"| {k} | {v:.2f} |" for k, v in result["shares"].items()),
        "",
        f"Chosen (docs/statistics.md, rule 6): learning rate {chosen['lr']:g}, budget "
        f"{chosen['budget']:,} episodes"
        + (" (no budget reached the share: censored)" if chosen["censored"] else "")
        + ".",
    ]
    write_atomic(out / "pilot.md", "\n".join(lines) + "\n")


def _side_study(args: argparse.Namespace, learner: LearnerConfig):
    """The dose or intervention study's name, config, runner and writer (None: Tables 1-2)."""
    if sum((args.dose, args.interventions, args.pilot)) > 1:
        raise ValueError("give one of --dose, --interventions and --pilot")
    if args.pilot:
        from grid.pilot import PilotConfig, run_pilot

        cfg = PilotConfig(retrain_seeds=args.seeds or 20, learner=learner)
        return "pilot", cfg, run_pilot, write_pilot_outputs
    if args.dose:
        from grid.dose import DoseConfig, run_dose

        cfg = DoseConfig(retrain_seeds=args.seeds or 10, learner=learner)
        return "dose", cfg, run_dose, write_dose_outputs
    if args.interventions:
        from grid.interventions import InterventionConfig, run_interventions

        cfg = InterventionConfig(retrain_seeds=args.seeds or 20, learner=learner)
        return "interventions", cfg, run_interventions, write_intervention_outputs
    return None


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        cfg = config_from_args(args)
        side = _side_study(args, cfg.learner)
    except ValueError as err:
        print(f"python -m grid: error: {err}", file=sys.stderr)
        return 2
    default = f"results/grid-{side[0]}" if side else "results/grid"
    out = args.out or Path("results/grid-quick" if args.quick else default)
    command = shlex.join(["python", "-m", "grid", *(argv if argv is not None else sys.argv[1:])])
    try:
        with folder_lock(out, command, what="--out"):
            if (out / "run.json").exists() and not args.force:
                raise UsageError(f"{out} already holds a finished run (use --force to overwrite)")
            return _run(args, cfg, side, out, command)
    except UsageError as err:
        print(f"python -m grid: error: {err}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace, cfg: StudyConfig, side, out: Path, command: str) -> int:
    """Run the study into ``out`` (held); a side study keeps its finished batched calls in
    ``out/.parts`` until its outputs are written, so the same command resumes it."""
    start = time.perf_counter()
    if side:
        name, side_cfg, run, write = side
        parts = out / PARTS
        result = run(side_cfg, parts=parts)
        wall = time.perf_counter() - start
        write(result, side_cfg, out, command, wall)
        shutil.rmtree(parts, ignore_errors=True)
        counts = ", ".join(f"{len(v)} {k}" for k, v in result.items() if isinstance(v, list))
        print(f"grid {name} study: {counts} in {wall:.1f} s; outputs in {out}/")
        return 0
    from tqdm import tqdm

    with tqdm(
        total=total_episodes(cfg),
        unit="ep",
        unit_scale=True,
        disable=args.no_progress,
        desc=f"grid study ({cfg.seeds} seeds x {cfg.learner.episodes} episodes)",
    ) as bar:
        result = run_study(cfg, on_progress=bar.update)
    wall = time.perf_counter() - start
    write_outputs(result, out, command, wall)
    print(f"grid study finished in {wall:.1f} s; outputs in {out}/")
    print((out / "table1.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
