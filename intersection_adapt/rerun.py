"""Rerun one study run from its record: ``python -m intersection_adapt.rerun RUN_FOLDER``.

    python -m intersection_adapt.rerun results/family/paper/80-160/policy+expert/dqn/base2/seed3
        [--out runs/rerun]

Reads the run's ``summary.json``, rebuilds the study its command names (``--out`` set to where
the run lies now), reruns that one task alone into ``--out``/TASK on the path the study ran it
(``studies/rerun.py``), and compares the two field by field (every measured key of the
record, every curve row but wall time; ``compare --identical``). Prints one line: identical,
or what differs (exit 1); and one more line when the record was made on another host or
commit, where bit-for-bit equality is not promised (``docs/reliability.md``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.analysis.compare import identical
from intersection_adapt.studies import rerun
from intersection_adapt.study import study_run


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m intersection_adapt.rerun", description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a study run's folder (it holds summary.json)")
    p.add_argument("--out", type=Path, default=Path("runs/rerun"), help="the rerun's study folder")
    args = p.parse_args(argv)
    try:
        record = json.loads((args.run / "summary.json").read_text())
    except (OSError, ValueError):
        raise cli.UsageError(f"{args.run} holds no readable summary.json") from None
    study_args, name = rerun.parse_record_command(record.get("command", ""))
    root = rerun.study_root(args.run, name)
    command = record["command"].rsplit(" (task ", 1)[0]  # the study's, as its records name it
    study, _ = study_run([*study_args, "--out", str(root)], command=command)
    task = rerun.find_task(study, name)
    out, status = rerun.rerun_task(study, task, args.out)
    if status.get("status") != "done":
        print(f"rerun {name}: {status.get('status')} (see {out}/error.txt)")
        return 1
    compared, problems = identical(args.run, out, roots=(root, args.out))
    if note := rerun.host_note(record):
        print(note)
    if problems:
        print(f"rerun {name}: differs from its record in {out}/: {'; '.join(problems)}")
        return 1
    print(f"rerun {name}: {compared} files repeat its record bit for bit; the rerun is in {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
