"""The learnability study's Q errors and table: ``python -m intersection_adapt.learnability``.

    python -m intersection_adapt.learnability runs/learnability [--scenario family-learn]

For every rule the study's finished runs learnt, builds the expert's Monte-Carlo Q at the
truth's states (``studies/learnability.build_truth``), once, into
``STUDY/truth/gapG-MODE.npz`` with its record ``gapG.json``; then measures every finished
run's Q error against its rule's truth in its mode (``STUDY/q_errors.csv``) and writes the
table with them (``STUDY/learnability.md``, ``learnability.csv``). Rerun it as runs finish:
the truth is kept, the rest is recomputed (a run whose ``model.zip`` is gone, as in a packed
study under ``results/``, keeps the row it had). Each rule and mode's held-out decision states
of the supervised ceiling (``STUDY/truth/decisions-gapG-MODE.npz``) are rolled out once too,
and each run's go recall is read on them.
"""

from __future__ import annotations

import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.atomic import atomic_path, write_atomic
from intersection_adapt.config import as_dict, load_scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.locks import folder_lock
from intersection_adapt.provenance import run_record
from intersection_adapt.studies import learnability as ln


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(
        prog="python -m intersection_adapt.learnability", description=__doc__.split("\n")[0]
    )
    p.add_argument("study", type=Path, help="the study's folder (study --design learnability)")
    p.add_argument("--scenario", default="family-learn", help="the study's scenario")
    cli.add_wait_argument(p)
    args = p.parse_args(argv)
    cfg = load_scenario(args.scenario).learnability_study
    root = args.study
    if not root.is_dir():
        raise UsageError(f"{root}: no such study folder")
    command = cli.command_line("intersection_adapt.learnability", argv)
    with folder_lock(root, command, args.wait):
        runs = ln.all_runs(root, cfg)
        if not runs:
            raise UsageError(f"{root}: no finished run of {args.scenario}'s learnability study")
        modes = list(dict.fromkeys((cfg.screen_mode, *cfg.modes)))
        for gap in dict.fromkeys(r.gap_px for r in runs):
            if all(ln.truth_path(root, gap, m).is_file() for m in modes):
                continue
            scenario = load_scenario(cfg.variants[0]).with_gap(gap)
            tables, summary = ln.build_truth(scenario, modes)
            (root / ln.TRUTH_DIR).mkdir(exist_ok=True)
            for mode, table in tables.items():
                with atomic_path(ln.truth_path(root, gap, mode)) as tmp:
                    table.save(tmp)
            record = ln.truth_path(root, gap, "x").with_name(f"gap{gap:g}.json")
            write_atomic(record, run_record(command, as_dict(scenario), **summary))
            print(f"truth of the {gap:g} px rule: {summary['states']} states")
        for line in ln.ensure_decisions(root, cfg, runs):
            print(line)
        rows = ln.measure_q_errors(root, cfg, runs)
        write_atomic(root / ln.Q_ERRORS, ln.q_errors_csv(rows))
        screen = ln.screen_runs(root, cfg, sorted({r.seed for r in runs}))
        chosen = [] if screen is None else [cfg.variants[0], *ln.choose(screen, cfg)]
        by_run = {row["run"]: row for row in rows}
        write_atomic(root / ln.ROWS, ln.to_csv(runs))
        write_atomic(root / ln.TABLE, ln.to_markdown(runs, cfg, chosen, by_run))
    print(f"{len(rows)} runs' Q errors in {root / ln.Q_ERRORS}; table in {root / ln.TABLE}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
