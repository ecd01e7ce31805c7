"""Record episodes headlessly to mp4: ``python -m intersection_adapt.record``.

    python -m intersection_adapt.record --policy expert|random|CHECKPOINT.zip --gap G \
        --episodes N --out videos/ [--expert-gap G] [--seed S] [--scenario gap80] [--no-hud]
        [--still FRAME.png]
    python -m intersection_adapt.record --study runs/family-power --out results/family/videos \
        [--regime policy+expert] [--rerun DIR | --prepare-rerun DIR]

Each video carries a small overlay (rule, observation flags, step, action, gap at entry,
outcome) unless ``--no-hud``; ``--study``: one per cell and kind of a study's adapted policies
and the manifest the report links; ``--rerun``: reruns (laid out by ``--prepare-rerun``) whose
models stand in for chosen runs that lost theirs (``studies/videos.py``; docs/journal/).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.agents.checkpoints import check_checkpoint_file
from intersection_adapt.config import check_gap, load_scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.provenance import command_line
from intersection_adapt.run.recorder import record
from intersection_adapt.studies.videos import study_videos


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(
        prog="python -m intersection_adapt.record",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cli.add_policy_arguments(p, episodes=1, required=False)
    p.add_argument("--study", type=Path, help="a study folder: one video per cell and kind")
    p.add_argument("--regime", type=cli.regime, help="with --study (default: power_study's)")
    p.add_argument("--rerun", type=Path, help="with --study: reruns of runs without a model")
    p.add_argument("--prepare-rerun", type=Path, help="with --study: lay out such a folder")
    p.add_argument("--out", type=Path, default=Path("videos"), help="folder (default videos/)")
    p.add_argument("--no-hud", action="store_true", help="videos without the overlay")
    p.add_argument("--json", action="store_true", help="print the outcomes as JSON")
    p.add_argument("--still", type=Path, help="also write the first episode's entry frame, PNG")
    args = p.parse_args(argv)
    if args.study is not None:
        if args.policy is not None or args.gap is not None:
            raise UsageError("--study chooses its policies and rules: drop --policy and --gap")
        regime = args.regime or load_scenario(args.scenario).power_study.regime
        command = command_line("intersection_adapt.record", argv)
        paths = (args.study, args.out, args.rerun, args.prepare_rerun)
        print("\n".join(study_videos(*paths, regime, command)))
        return 0
    if args.rerun is not None or args.prepare_rerun is not None:
        raise UsageError("--rerun and --prepare-rerun go with --study")
    if args.policy is None or args.gap is None:
        raise UsageError("--policy and --gap are required (or --study)")
    scenario = load_scenario(args.scenario).with_gap(args.gap).with_flags(args.flags)
    expert_gap = check_gap(scenario, args.expert_gap or args.gap, "expert's gap")
    if args.policy not in ("expert", "random"):
        check_checkpoint_file(Path(args.policy))
    cli.writable_dir(args.out, "--out")
    if args.still is not None:
        cli.writable_dir(args.still.parent, "--still folder")
    hud, policy = not args.no_hud, args.policy
    results = record(
        scenario, policy, expert_gap, args.episodes, args.seed, args.out, hud, args.still
    )
    if args.json:
        print(json.dumps(results))
    else:
        for r in results:
            gap = "-" if r["gap_px"] is None else f"{r['gap_px']:.0f} px"
            print(f"{r['video']}: {r['outcome']}, gap {gap}, {r['frames']} frames")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_cli(main))
