"""Ship a bases study's bases: ``python -m intersection_adapt.ship runs/family-bases``.

    python -m intersection_adapt.ship STUDY [--scenario family] [--force]

Per kind, mode and source rule of the scenario's ``[base_study]``, copies the lowest seed that
has learnt its rule to ``checkpoints/BASES_FOLDER/BASE-gapG-MODE.zip`` (with its record), where
``adapt --source-gap G`` finds it, and writes ``bases.csv`` (every base, learnt or not) into
STUDY (``studies/shipping.py``). It refuses to replace shipped bases without ``--force``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.config import load_scenario
from intersection_adapt.records.summaries import relative_path
from intersection_adapt.studies.shipping import ship_bases

FLAGS = {
    "study": {"type": Path, "help": "the bases study's --out folder"},
    "--scenario": {"default": "family", "help": "the study's scenario (default family)"},
    "--force": {"action": "store_true", "help": "replace shipped bases"},
}


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.ship", description=__doc__)
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    if not args.study.is_dir():
        raise cli.UsageError(f"{args.study}: no such study folder")
    shipped = ship_bases(args.study, scenario, args.force)
    for (base, flags, gap), path in shipped.items():
        where = relative_path(path) if path else "nothing (no seed learnt its rule)"
        print(f"{base} {flags} gap {gap:g}: {where}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
