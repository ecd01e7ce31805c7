"""The multi-seed study of the crossing: ``python -m intersection_adapt.study``.

    python -m intersection_adapt.study --seeds 5 --out results/intersection
        [--executor local|ray] [--address HOST:PORT] [--workers N] [--scenario gap80]
        [--target-scenario gap120] [--allow-mixed] [--ensemble K]
    python -m intersection_adapt.study --design transfer --seeds 3 --out results/family
    python -m intersection_adapt.study --design interventions --out runs/family-interventions

Runs every task (``studies/``) on a local pool or Ray (``--address``: a running cluster);
designs but the reproduction read their scenario's study table (``DEFAULT_SCENARIOS``). Runs of
one configuration train as ensembles of up to ``--ensemble`` (default ``[sim] ensemble_size``;
a member's numbers do not depend on K >= 2; 1: SB3's own loop). Refuses a dirty tree or another
commit's results unless ``--allow-mixed``, and a folder another command writes (``--wait``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from intersection_adapt import cli
from intersection_adapt import studies as runner
from intersection_adapt.locks import folder_lock
from intersection_adapt.studies import DEFAULT_SCENARIOS, Design, Executor
from intersection_adapt.vocab import Backend, FlagMode, choices

FLAGS = {
    "--seeds": {"type": cli.positive_int, "default": 5},
    "--first-seed": {"type": cli.seed_int, "default": 0},
    "--out": {"type": Path, "default": Path("results/intersection")},
    "--executor": {"choices": choices(Executor), "default": Executor.LOCAL},
    "--address": {"help": "Ray: join this running cluster (HOST:6379 or ray://HOST:10001)"},
    "--workers": {"type": cli.positive_int, "default": os.cpu_count() or 1, "help": "at once"},
    "--design": {"choices": choices(Design), "default": Design.REPRODUCTION},
    "--scenario": {"help": "the original task (gap80; dose: family-dose; else family...)"},
    "--target-scenario": {"default": "gap120", "help": "the adapted task (default gap120)"},
    "--allow-mixed": {"action": "store_true", "help": "mix commits or run from a dirty tree"},
    "--sim": {"choices": choices(Backend), "help": "simulator (default: the scenario's)"},
    "--flags": {"choices": choices(FlagMode), "help": "observation mode (default: the scenario's)"},
    "--ensemble": {"type": cli.positive_int, "help": "members per ensemble (1: SB3's own loop)"},
    "--wait": {"action": "store_true", "help": "wait while another command writes --out"},
}


def study_run(argv: list[str] | None, command: str | None = None) -> tuple[runner.StudyRun, Any]:
    """The study ``argv`` describes (checked by its parser), and the parsed flags."""
    p = cli.Parser(prog="python -m intersection_adapt.study", description=__doc__.split("\n")[0])
    for flag, options in FLAGS.items():
        p.add_argument(flag, **options)
    args = p.parse_args(argv)
    design = Design(args.design)
    study = runner.StudyRun(
        seeds=list(range(args.first_seed, args.first_seed + args.seeds)),
        scenario=args.scenario or DEFAULT_SCENARIOS[design],
        executor=Executor(args.executor),
        command=command or cli.command_line("intersection_adapt.study", argv),
        **{k: getattr(args, k) for k in ("out", "target_scenario", "workers", "address", "sim")},
        flags=args.flags,
        design=design,
        ensemble=args.ensemble,
    )
    return study, args


def main(argv: list[str] | None = None) -> int:
    study, args = study_run(argv)
    runner.validate(study)
    with folder_lock(args.out, study.command, wait=args.wait):
        here = runner.check_provenance(study, args.allow_mixed)
        progress = cli.TaskProgress(sum(len(phase) for phase in runner.plan(study)))
        record = runner.run_study(study, here, progress)
        counts = progress.close()
    print(f"study: {counts} in {record['wall_s']:.0f} s; results in {args.out}/")
    return 1 if progress.counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
