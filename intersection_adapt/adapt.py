"""The adaptation harness: ``python -m intersection_adapt.adapt --base dqn --gap 120``.

    python -m intersection_adapt.adapt --base dqn|bc|scratch --gap G [--regime policy+expert]
        [--steps N] [--seed S] [--base-checkpoint PATH] [--source-gap 80] [--scenario gap120]
        [--out DIR]
        [--video N] [--no-hud] [--force | --resume] [--tensorboard DIR]

``dqn`` and ``bc`` retrain the shipped checkpoints of the source rule ``--source-gap`` (default
80: ``checkpoints/BASE-gap80.zip``; a scenario's bases in ``checkpoints/FOLDER/BASE-gapG-FLAGS``)
unless ``--base-checkpoint`` names another; ``scratch`` starts from a fresh network (the control
the paper lacks). Outputs go to ``--out`` (default ``runs/adapt-BASE-gapG-seedS``); ``--resume``
continues an interrupted run exactly. What is retrained and how: ``run/adapt.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from intersection_adapt import cli
from intersection_adapt.locks import folder_lock
from intersection_adapt.records.curves import plot_run
from intersection_adapt.run import adapt
from intersection_adapt.vocab import BaseKind, choices

FLAGS = {
    "--base": {"choices": choices(BaseKind), "required": True},
    "--gap": {"type": cli.positive_float, "required": True, "help": "the target rule [px]"},
    "--regime": {"type": cli.regime, "help": "retraining regime (default adapt.regime)"},
    "--steps": {"type": cli.positive_int, "help": "env steps (default adapt.steps)"},
    "--seed": {"type": cli.seed_int, "default": 0},
    "--base-checkpoint": {"type": Path, "help": "the checkpoint to retrain"},
    "--scenario": {"default": "gap120", "help": "scenario name or path (default gap120)"},
    "--out": {"type": Path, "help": "run folder (default runs/adapt-BASE-gapG-seedS)"},
    "--scratch-reference": {"type": Path, "help": "finished scratch run: transfer_ratio"},
    "--source-gap": {
        "type": cli.positive_float,
        "default": 80.0,
        "help": "the rule the base was trained on [px]: which shipped base, and where "
        "forgetting is measured (default 80)",
    },
}


def main(argv: list[str] | None = None, callbacks: list | None = None) -> int:
    p = cli.Parser(
        prog="python -m intersection_adapt.adapt",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    cli.add_video_arguments(p)
    cli.add_run_arguments(p, resumable=True)
    args = p.parse_args(argv)
    request = cli.request(adapt.AdaptRequest, args)
    command = cli.command_line("intersection_adapt.adapt", argv)
    run = adapt.prepare(request, command, create_folder=False)
    with folder_lock(run.out.path, command, wait=args.wait):
        adapt.claim(run, force=request.force)
        torch.set_num_threads(args.threads)
        summary = adapt.run_adaptation(run, callbacks)
        plot_run(run.out.path)  # the run's figure (a study's runs keep only curve.csv)
    c, final, reach = summary.curve, summary.final_evaluation, summary.curve["steps_to_reach"]
    when = f"at {reach} steps" if reach is not None else f"never within {summary.env_steps} steps"
    print(
        f"adapted {run.base} -> gap {args.gap:g}: final accuracy {final['accuracy']:.3f} "
        f"({final['episodes']} episodes); first >= {c['threshold']:.0%} {when}; "
        f"outputs in {run.out.path}/"
    )
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
