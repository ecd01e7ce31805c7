"""Pack a finished study for the repository: ``python -m intersection_adapt.pack STUDY...``.

Stores each distinct resolved scenario of a study's records once, as
``STUDY/scenarios/SHA.json`` (named by the sha256 of its canonical JSON), rewrites each
``summary.json`` to reference it (``"settings": {"sha256": SHA}``) and removes each run's
``scenario.json`` that repeats its record's settings (``records/summaries.pack``). Every reader
loads a packed record as the unpacked one (``read_record``); ``report`` reads the same numbers.
Run it on a study's folder once the study has finished, before committing it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.locks import folder_lock
from intersection_adapt.records.summaries import pack


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.pack", description=__doc__.split("\n")[0])
    p.add_argument("study", type=Path, nargs="+", help="a finished study's folder")
    cli.add_wait_argument(p)
    args = p.parse_args(argv)
    for study in args.study:
        if not (study / "study.json").is_file() and not any(study.rglob("summary.json")):
            raise cli.UsageError(f"{study} holds no study's records")
    command = cli.command_line("intersection_adapt.pack", argv)
    for study in args.study:
        with folder_lock(study, command, args.wait):
            records, scenarios, removed = pack(study)
        print(f"{study}: {records} records reference {scenarios} scenarios; {removed} removed")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
