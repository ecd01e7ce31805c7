"""Dose or kind, for a dose-response study: ``python -m intersection_adapt.dose --grid DIR``.

    python -m intersection_adapt.dose --grid results/grid-dose [--resamples 2000]

Reads ``python -m grid --dose``'s folder, applies the within-kind statistics and the verdict
rule of ``analysis/dose.py`` (docs/dose.md) per retraining regime and Q-error measure, and
writes ``dose.json``, ``dose.md`` and one figure per regime into the same folder.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.analysis import dose
from intersection_adapt.atomic import write_atomic


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.dose", description=__doc__.split("\n")[0])
    p.add_argument("--grid", type=Path, required=True, help="a `python -m grid --dose` folder")
    p.add_argument("--resamples", type=cli.positive_int, default=2000)
    args = p.parse_args(argv)
    if not (args.grid / "bases.csv").is_file() or not (args.grid / "runs.csv").is_file():
        raise cli.UsageError(f"--grid {args.grid}: no bases.csv and runs.csv (run grid --dose)")
    results = {}
    for regime, d in dose.load_grid_dose(args.grid).items():
        results[regime] = {
            m: dose.analyse(d[m], d["cost"], d["kind"], resamples=args.resamples)
            for m in ("mse_q", "mse_star")
        }
        dose.figure(
            d["mse_q"],
            d["cost"],
            d["kind"],
            args.grid / f"dose_{regime}.png",
            f"grid: retrained with {regime} on the swapped task",
            "log10 base MSEq (all Q-states, original task)",
            "episodes to settle at 100% (never: 20,000)",
        )
    data = {r: {m: dataclasses.asdict(x) for m, x in by.items()} for r, by in results.items()}
    record = json.loads(cli.run_record(cli.command_line("intersection_adapt.dose", argv), {}))
    write_atomic(args.grid / "dose.json", json.dumps({**record, "results": data}, indent=2))
    markdown = dose.to_markdown(results, str(args.grid))
    write_atomic(args.grid / "dose.md", markdown)
    print(markdown, end="")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
