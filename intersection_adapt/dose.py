"""Dose or kind, for the dose-response studies: ``python -m intersection_adapt.dose``.

    python -m intersection_adapt.dose [--grid results/grid-dose] [--crossing results/crossing-dose]
        [--resamples 2000]

Reads ``python -m grid --dose``'s folder and ``study --design dose``'s folder (either or both),
applies the within-kind statistics and the verdict rule of ``analysis/dose.py`` (docs/dose.md)
per cell (retraining regime x Q-error measure), and writes ``dose.json``, ``dose.md`` and the
figures into each folder.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.analysis import dose
from intersection_adapt.atomic import write_atomic

NEEDS = {
    "grid": ("bases.csv", "runs.csv"),
    "crossing": ("ground-truth/summary.json", "q-errors/q_errors.csv"),
}
RUN_WITH = {"grid": "python -m grid --dose", "crossing": "study --design dose"}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.dose", description=__doc__.split("\n")[0])
    p.add_argument("--grid", type=Path, help="a `python -m grid --dose` folder")
    p.add_argument("--crossing", type=Path, help="a `study --design dose` folder")
    p.add_argument("--resamples", type=cli.positive_int, default=2000)
    args = p.parse_args(argv)
    folders = {k: getattr(args, k) for k in NEEDS if getattr(args, k) is not None}
    if not folders:
        raise cli.UsageError("give --grid, --crossing or both")
    for kind, folder in folders.items():
        missing = [n for n in NEEDS[kind] if not (folder / n).is_file()]
        if missing:
            raise cli.UsageError(f"--{kind} {folder}: no {missing[0]} (run {RUN_WITH[kind]})")
    command = cli.command_line("intersection_adapt.dose", argv)
    for kind, folder in folders.items():
        study = dose.grid_study if kind == "grid" else dose.crossing_study
        try:
            results = study(folder, args.resamples)
        except (ValueError, KeyError, OSError) as err:
            raise cli.UsageError(f"--{kind} {folder}: {err}") from None
        data = {r: {m: dataclasses.asdict(x) for m, x in by.items()} for r, by in results.items()}
        record = json.loads(cli.run_record(command, {"resamples": args.resamples}))
        record |= {"results": data, "verdict": dose.experiment_verdict(results)}
        write_atomic(folder / "dose.json", json.dumps(record, indent=2) + "\n")
        markdown = dose.to_markdown(results, str(folder))
        write_atomic(folder / "dose.md", markdown)
        print(markdown, end="")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
