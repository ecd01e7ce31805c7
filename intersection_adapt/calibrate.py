"""Calibrate a task family: ``python -m intersection_adapt.calibrate --scenario family``.

    python -m intersection_adapt.calibrate [--scenario family] [--rules 80 100 120 140 160]
        [--episodes 500] [--search-episodes 200] [--patience K] [--out results/calibration]

Prints and saves (``calibration.json``, ``calibration.md``) how the expert, the source rule's
expert, a random policy, "go iff the 120-px paper input" and the best single-input policy of
each observation mode fare under each rule, and whether the family's bounds are met
(``studies/calibration.py``). It measures: it exits 0 whether or not a bound is met.
"""

from __future__ import annotations

import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.atomic import write_atomic
from intersection_adapt.config import as_dict, check_gap, load_scenario
from intersection_adapt.studies.calibration import calibrate
from intersection_adapt.studies.calibration_table import to_markdown

FLAGS = {
    "--scenario": {"default": "family", "help": "scenario name or path (default family)"},
    "--rules": {"type": cli.positive_float, "nargs": "+", "default": [80, 100, 120, 140, 160]},
    "--episodes": {"type": cli.block_episodes, "default": 500, "help": "held-out, per cell"},
    "--search-episodes": {"type": cli.block_episodes, "default": 200},
    "--patience": {
        "type": cli.non_negative_int,
        "help": "judge with this many acceptable gaps let pass (default: the scenario's)",
    },
    "--out": {"type": Path, "default": Path("results/calibration")},
}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.calibrate", description=__doc__)
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_raw_inputs()  # the observation expert's inputs
    if args.patience is not None:
        scenario = scenario.with_patience(args.patience)
    rules = [check_gap(scenario, rule, "rule") for rule in args.rules]
    out = cli.writable_dir(args.out, "--out")
    command = cli.command_line("intersection_adapt.calibrate", argv)
    table = calibrate(scenario, rules, args.episodes, args.search_episodes)
    write_atomic(out / "calibration.json", cli.run_record(command, as_dict(scenario), **table))
    markdown = to_markdown(table)
    write_atomic(out / "calibration.md", markdown)
    print(markdown, end="")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
