"""Compare two crossing studies: ``python -m intersection_adapt.compare REFERENCE NEW``.

Prints, per base and metric, the IQM and 95% CI of both studies, whether the new IQM lies
inside the reference CI, and a two-sample permutation p with Holm's correction
(``analysis/compare.py``); ``--out FILE`` also writes the table. Either folder may be a
crossing study or one cell of a family study (``seedS/BASE``). ``--identical`` asks instead
whether NEW repeats REFERENCE number for number (a study regenerated at a later commit).
"""

from __future__ import annotations

import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.analysis.claim_inputs import ReportConfig
from intersection_adapt.analysis.compare import compare, identical, load_study, markdown
from intersection_adapt.atomic import write_atomic


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.compare", description=__doc__.split("\n")[0])
    p.add_argument("reference", type=Path, help="the reference study folder")
    p.add_argument("new", type=Path, help="the study folder to check against it")
    p.add_argument("--out", type=Path, default=None, help="also write the table here")
    p.add_argument(
        "--identical",
        action="store_true",
        help="instead: does NEW repeat REFERENCE number for number (records, curves, tables)?",
    )
    args = p.parse_args(argv)
    if args.out is not None:
        cli.writable_dir(args.out.parent, "--out folder")
    if args.identical:
        for folder in (args.reference, args.new):
            if not folder.is_dir():
                raise cli.UsageError(f"{folder} is not a folder")
        compared, problems = identical(args.reference, args.new)
        if compared == 0:
            raise cli.UsageError(f"no run records under {args.reference}")
        text = "".join(f"{line}\n" for line in problems) + (
            f"{compared - len(problems)} of {compared} files of `{args.reference}` are repeated "
            f"number for number in `{args.new}`.\n"
        )
        if args.out is not None:
            write_atomic(args.out, text)
        print(text, end="")
        return 0
    rows = compare(load_study(args.reference), load_study(args.new), ReportConfig())
    text = markdown(rows, str(args.reference), str(args.new))
    if args.out is not None:
        write_atomic(args.out, text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
