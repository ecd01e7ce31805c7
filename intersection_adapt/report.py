"""The claim-by-claim report: ``python -m intersection_adapt.report``.

    python -m intersection_adapt.report [--grid results/grid] [--intersection results/intersection]
        [--family results/family-v1] [--calibration results/family-v1/calibration]
        [--grid-dose results/grid-dose] [--crossing-dose results/crossing-dose]
        [--grid-interventions results/grid-interventions]
        [--crossing-interventions results/crossing-interventions] [--power results/family]
        [--power-bases checkpoints/family-v2/bases] [--power-calibration results/calibration]
        [--out results/REPORT.md]
        [--readme README.md | --no-readme] [--allow-mixed]

Measures each claim of the paper from saved results only (``analysis/claims.py``), writes
``REPORT.md`` with its figures, and puts the headline table into the README between its
markers. Results from several commits or a dirty tree are refused unless ``--allow-mixed``.
"""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.analysis.report import ReportRequest, build_report

#: One ``--FOLDER`` flag per results folder of the request (its default is the request's).
FOLDERS = [
    f.name
    for f in fields(ReportRequest)
    if isinstance(getattr(ReportRequest(), f.name), Path) and f.name != "out"
]
FLAGS = {
    "--out": {"type": Path, "default": ReportRequest().out},
    "--readme": {"type": Path, "default": Path("README.md"), "help": "README to update"},
    "--no-readme": {"action": "store_true", "help": "leave the README alone"},
    "--allow-mixed": {"action": "store_true", "help": "combine results of several commits"},
}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.report", description=__doc__.split("\n")[0])
    defaults = ReportRequest()
    for name in FOLDERS:
        p.add_argument(f"--{name.replace('_', '-')}", type=Path, default=getattr(defaults, name))
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    cli.add_wait_argument(p)
    args = p.parse_args(argv)
    readme = None if args.no_readme else args.readme
    folders = {name: getattr(args, name) for name in FOLDERS}
    request = ReportRequest(out=args.out, readme=readme, allow_mixed=args.allow_mixed, **folders)
    command = cli.command_line("intersection_adapt.report", argv)

    hold = cli.holding(args.out.parent, command, args.wait, what="report folder")
    measured = build_report(request, hold)
    print(f"report written to {args.out} ({len(measured)} claims)")
    if readme is not None:
        print(f"claims table updated in {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
