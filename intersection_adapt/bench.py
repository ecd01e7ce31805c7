"""Throughput and memory, measured side by side in one run: ``python -m intersection_adapt.bench``.

Default: env steps/s of stock ``intersection-v0`` and the crossing (``--plain``: also without its
overrides), medians of alternating runs, their ratio. ``--training``: base training and adaptation
on both paths, the gradient step and its limit. ``--ensemble``: the single path against ensembles
of 1, 4, 8, 16 (per core), ms per member-update, speedup, FLOP floor, RSS, ``study_rate``.
``--memory``: RSS through a long adaptation (exit 1 unless flat). ``--profile``: an ensemble step
by phase. ``--rivals``: the update against rivals. ``--against TREE``: ``study_rate`` and TREE's.
"""

from __future__ import annotations

import json
import sys

import torch

from intersection_adapt import cli
from intersection_adapt.config import load_scenario
from intersection_adapt.studies import bench, profile, rivals
from intersection_adapt.vocab import FlagMode, choices

FLAGS = {
    "--steps": {"type": cli.positive_int, "default": 2000, "help": "steps per run"},
    "--repeats": {"type": cli.positive_int, "default": 3, "help": "alternating runs of each"},
    "--scenario": {"default": "gap80", "help": "crossing scenario (default gap80)"},
    "--plain": {"action": "store_true", "help": "also the crossing without overrides"},
    "--seed": {"type": cli.seed_int, "default": 0},
    "--json": {"action": "store_true", "help": "print one JSON object"},
    "--flags": {"choices": choices(FlagMode), "help": "observation mode (default: the scenario's)"},
    "--training": {"action": "store_true", "help": "time DQN learning instead"},
    "--ensemble": {"action": "store_true", "help": "time K members learning together"},
    "--memory": {"action": "store_true", "help": "sample RSS through a long adaptation"},
    "--profile": {"action": "store_true", "help": "an ensemble step's time by phase"},
    "--rivals": {"action": "store_true", "help": "the update against its rivals"},
    "--against": {"type": cli.checkout_dir, "help": "study_rate beside this checkout's"},
    "--memory-steps": {"type": cli.positive_int, "default": 200_000, "help": "--memory steps"},
    "--every": {"type": cli.positive_int, "default": 10_000, "help": "--memory: sample every"},
    "--max-growth": {"type": cli.positive_float, "default": 0.05, "help": "--memory: allowed"},
}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.bench", description=__doc__.split("\n")[0])
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_flags(args.flags)
    torch.set_num_threads(1)
    if args.memory:
        result = bench.bench_memory(scenario, args.memory_steps, args.every, args.max_growth)
        rows = bench.memory_rows(result)
    elif args.against:
        rows = result = profile.study_rate_against(scenario, args.flags, args.against, args.repeats)
    elif args.rivals:
        result = rivals.bench_rivals(scenario, args.repeats)
        rows = rivals.rows(result)
    elif args.profile:
        result = profile.profile(scenario, bench.ENSEMBLE_SIZES, args.steps, args.repeats)
        rows = profile.rows(result)
    elif args.ensemble:
        result = bench.bench_ensemble(scenario, args.steps, args.repeats, args.seed)
        rows = bench.ensemble_rows(result)
    elif args.training:
        result = bench.bench_training(scenario, args.steps, args.repeats, args.seed)
        rows = bench.training_rows(result)
    else:
        result = bench.bench_env(scenario, args.steps, args.repeats, args.seed, args.plain)
        rows = bench.env_rows(result)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in rows.items():
            print(f"{key:<40} {cli.shown(value)}")
        print(f"(medians of {args.repeats} alternating runs)" if not args.memory else "")
    return 0 if result.get("flat", True) else 1


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
