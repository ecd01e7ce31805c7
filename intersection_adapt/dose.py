"""Dose or kind, and the interventions, for the dose studies: ``python -m intersection_adapt.dose``.

    python -m intersection_adapt.dose [--grid results/grid-dose] [--crossing results/crossing-dose]
        [--grid-interventions results/grid-interventions] [--crossing-interventions DIR]

Reads ``python -m grid --dose``'s, ``study --design dose``'s, ``python -m grid --interventions``'s
and ``study --design interventions``' folders (any of them; ``--resamples 2000``), applies
``analysis/dose_response.py``'s within-kind rule per cell, or ``intervention_effects.py``'s
(docs/dose.md), and writes ``dose.json``, ``dose.md`` (``interventions.*``) and figures there.
"""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.analysis import dose_response, intervention_effects
from intersection_adapt.atomic import write_atomic

#: Per flag: the files it needs, the command that makes them, the output stem, the analysis.
STUDIES = {
    "grid": (("bases.csv", "runs.csv"), "python -m grid --dose", "dose", dose_response.summarise),
    "crossing": (  # one study, or one per direction: its reader checks them (crossing_folders)
        (),
        "study --design dose",
        "dose",
        functools.partial(dose_response.summarise, crossing=True),
    ),
    "grid_interventions": (
        ("variants.csv", "runs.csv", "run.json"),
        "python -m grid --interventions",
        "interventions",
        intervention_effects.summarise,
    ),
    "crossing_interventions": (
        ("ground-truth/summary.json",),
        "study --design interventions",
        "interventions",
        functools.partial(intervention_effects.summarise, crossing=True),
    ),
}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.dose", description=__doc__.split("\n")[0])
    p.add_argument("--grid", type=Path, help="a `python -m grid --dose` folder")
    p.add_argument("--crossing", type=Path, help="a `study --design dose` folder")
    p.add_argument("--grid-interventions", type=Path, help="a `python -m grid --interventions` one")
    p.add_argument("--crossing-interventions", type=Path, help="a `study --design interventions`")
    p.add_argument("--resamples", type=cli.positive_int, default=2000)
    args = p.parse_args(argv)
    folders = {k: getattr(args, k) for k in STUDIES if getattr(args, k) is not None}
    if not folders:
        raise cli.UsageError("give --grid, --crossing or an --*-interventions folder, or several")
    for kind, folder in folders.items():
        needs, run_with, _, _ = STUDIES[kind]
        missing = [n for n in needs if not (folder / n).is_file()]
        if missing:
            flag = kind.replace("_", "-")
            raise cli.UsageError(f"--{flag} {folder}: no {missing[0]} (run {run_with})")
    command, done = cli.command_line("intersection_adapt.dose", argv), {}
    for kind, folder in folders.items():  # every analysis before anything is written
        try:
            done[kind] = STUDIES[kind][3](folder, args.resamples)
        except (ValueError, KeyError, OSError) as err:
            raise cli.UsageError(f"--{kind.replace('_', '-')} {folder}: {err}") from None
    for kind, (block, markdown) in done.items():
        record = json.loads(cli.run_record(command, {"resamples": args.resamples})) | block
        stem = folders[kind] / STUDIES[kind][2]
        write_atomic(stem.with_suffix(".json"), json.dumps(record, indent=2) + "\n")
        write_atomic(stem.with_suffix(".md"), markdown)
        print(markdown, end="")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
