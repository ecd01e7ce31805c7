"""Train a base model on a rule: ``python -m intersection_adapt.train --base dqn|bc --gap 80``.

    python -m intersection_adapt.train --base dqn|bc --gap 80 [--seed S] [--steps N]
        [--episodes N] [--scenario gap80] [--out DIR] [--ship] [--force] [--tensorboard DIR]

``dqn``: Q-learning with the scenario's ``[train]`` regime (default ``random+expert``, the
paper's); ``bc``: behaviour cloning (``[bc]``). Both write an SB3 DQN checkpoint with its curve
and record (``intersection_adapt.run.train``); ``--ship`` also copies it to
``checkpoints/BASE-gapG.zip``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import torch

from intersection_adapt import cli
from intersection_adapt.config import load_scenario
from intersection_adapt.locks import folder_lock
from intersection_adapt.records.curves import plot_run
from intersection_adapt.run.folder import RunDir
from intersection_adapt.run.train import BASES, CHECKPOINT_DIR, TrainRun, train_base


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(
        prog="python -m intersection_adapt.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--base", choices=[str(b) for b in BASES], required=True)
    p.add_argument("--gap", type=cli.positive_float, default=80.0, help="the rule [px]")
    p.add_argument("--seed", type=cli.seed_int, default=0)
    p.add_argument("--steps", type=cli.positive_int, default=None, help="DQN env steps")
    p.add_argument("--episodes", type=cli.positive_int, default=None, help="BC roll-outs")
    p.add_argument("--scenario", default="gap80", help="scenario name or path (default gap80)")
    p.add_argument("--out", type=Path, default=None, help="run folder")
    p.add_argument("--ship", action="store_true", help="also copy to checkpoints/")
    cli.add_run_arguments(p)
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_gap(args.gap).with_sim(args.sim)
    scenario = scenario.with_flags(args.flags)
    if args.episodes:
        bc = cli.replaced(scenario.bc, episodes=args.episodes)
        scenario = dataclasses.replace(scenario, bc=bc)
    if args.ship:
        cli.writable_dir(CHECKPOINT_DIR, "checkpoint folder")
    cli.tensorboard_dir(args.tensorboard)
    out = RunDir(args.out or Path("runs") / f"train-{args.base}-gap{args.gap:g}-seed{args.seed}")
    command = cli.command_line("intersection_adapt.train", argv)
    with folder_lock(out.path, command, wait=args.wait):
        out.prepare(force=args.force)
        torch.set_num_threads(args.threads)
        steps = args.steps or scenario.train.steps
        progress, board = not args.no_progress, args.tensorboard
        run = TrainRun(
            args.base, scenario, args.seed, steps, out, progress, command, args.ship, board
        )
        summary = train_base(run)
        plot_run(out.path)  # the run's figure (a study's runs keep only curve.csv)
    final = summary.final_evaluation
    print(
        f"{args.base} base: accuracy {final['accuracy']:.3f} on {final['episodes']} "
        f"evaluation episodes; outputs in {out.path}/"
    )
    if args.ship:
        print(f"shipped to {summary.shipped_to}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
