"""Draw any finished run's curve: ``python -m intersection_adapt.curve RUN_FOLDER [--out F]``.

Figures are drawn on demand from ``curve.csv`` (a study's runs keep no PNG): accuracy and the
collision, unsafe and frozen rates against env steps, with the run's threshold
(``records/curves.plot_run``). Writes ``RUN_FOLDER/curve.png`` unless ``--out`` names a file.
"""

from __future__ import annotations

import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.records.curves import plot_run


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.curve", description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a finished run's folder (summary.json, curve.csv)")
    p.add_argument("--out", type=Path, default=None, help="the PNG (default RUN/curve.png)")
    args = p.parse_args(argv)
    if args.out is not None:
        cli.writable_dir(args.out.parent, "--out folder")
    print(f"curve drawn to {plot_run(args.run, args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
