"""The supervised ceiling of a rule: ``python -m intersection_adapt.ceiling --gap 160``.

    python -m intersection_adapt.ceiling [--scenario family] [--gap 80 120 160]
        [--flags paper none] [--seeds 5] [--episodes 2000] [--epochs 20] [--out DIR] [--stats F]

For every rule and observation mode given, rolls out a labelled data set (the true-state
expert's actions; every other roll-out perturbed, every fifth held out), trains the
classifiers of ``studies/ceiling.py`` with one seed each, and judges them on the held-out
decision states and, as policies, on the scenario's final evaluation episodes. Writes
``DIR/gapG-MODE.json`` per cell (command, settings, versions, commit) and ``DIR/ceiling.md``,
the table of every cell in DIR; a cell already there is kept (the same command resumes) unless
``--force``. ``--stats F`` writes instead each mode's input offsets and scales over the
roll-outs of the first rule: a scenario's ``[observation] standardise`` file.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from intersection_adapt import cli
from intersection_adapt.atomic import write_atomic
from intersection_adapt.config import as_dict, check_gap, load_scenario
from intersection_adapt.locks import folder_lock
from intersection_adapt.provenance import run_record
from intersection_adapt.studies.ceiling import CeilingDesign, ceiling, input_stats, markdown
from intersection_adapt.vocab import FlagMode, choices

FLAGS = {
    "--scenario": {"default": "family", "help": "scenario name or path (default family)"},
    "--gap": {"type": cli.positive_float, "nargs": "+", "default": [160.0], "help": "rules [px]"},
    "--flags": {"choices": choices(FlagMode), "nargs": "+", "default": [FlagMode.PAPER]},
    "--seeds": {"type": cli.positive_int, "default": 5, "help": "classifier seeds 0..N-1"},
    "--episodes": {"type": cli.positive_int, "default": CeilingDesign.episodes},
    "--epochs": {"type": cli.positive_int, "default": CeilingDesign.epochs},
    "--out": {"type": Path, "default": Path("runs/ceiling")},
    "--force": {"action": "store_true", "help": "redo cells already in --out"},
    "--stats": {"type": Path, "help": "instead: write each mode's input statistics to this file"},
}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.ceiling", description=__doc__.split("\n")[0])
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    cli.add_wait_argument(p)
    args = p.parse_args(argv)
    base = load_scenario(args.scenario).with_raw_inputs()  # "inputs as today": as built
    gaps = [check_gap(base, g, "--gap") for g in args.gap]
    cells = [base.with_gap(g).with_flags(m) for g in gaps for m in args.flags]
    seeds = tuple(range(args.seeds))
    design = CeilingDesign(episodes=args.episodes, epochs=args.epochs, seeds=seeds)
    command = cli.command_line("intersection_adapt.ceiling", argv)
    torch.set_num_threads(1)
    if args.stats is not None:  # a scenario's [observation] standardise file
        write_atomic(args.stats, json.dumps(input_stats(cells, design, command), indent=1) + "\n")
        print(f"input statistics of {len(args.flags)} modes in {args.stats}")
        return 0
    with folder_lock(args.out, command, args.wait):
        for scenario in cells:
            name = f"gap{scenario.rule.gap_px:g}-{scenario.observation.flags}.json"
            if (args.out / name).is_file() and not args.force:  # resume: finished cells stay
                print(f"ceiling {name}: done before, kept")
                continue
            result = ceiling(scenario, design)
            write_atomic(args.out / name, run_record(command, as_dict(scenario), **result))
            print(f"ceiling {name}: {len(result['classifiers'])} classifier runs")
        found = [json.loads(f.read_text()) for f in sorted(args.out.glob("gap*-*.json"))]
        write_atomic(args.out / "ceiling.md", markdown(found))
    print(f"table in {args.out / 'ceiling.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
