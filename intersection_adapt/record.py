"""Record episodes headlessly to mp4: ``python -m intersection_adapt.record``.

    python -m intersection_adapt.record --policy expert|random|CHECKPOINT.zip --gap G \
        --episodes N --out videos/ [--expert-gap G] [--seed S] [--scenario gap80] [--no-hud]
        [--still FRAME.png]

Each video carries a small overlay (rule, observation flags, step, action, gap at entry,
outcome) unless ``--no-hud``; how frames are made: ``harness/record.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from intersection_adapt import cli
from intersection_adapt.agents.checkpoints import check_checkpoint_file
from intersection_adapt.config import check_gap, load_scenario
from intersection_adapt.harness.record import record


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(
        prog="python -m intersection_adapt.record",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cli.add_policy_arguments(p, episodes=1)
    p.add_argument("--out", type=Path, default=Path("videos"), help="folder (default videos/)")
    p.add_argument("--no-hud", action="store_true", help="videos without the overlay")
    p.add_argument("--json", action="store_true", help="print the outcomes as JSON")
    p.add_argument("--still", type=Path, help="also write the first episode's entry frame, PNG")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_gap(args.gap).with_flags(args.flags)
    expert_gap = check_gap(scenario, args.expert_gap or args.gap, "expert's gap")
    if args.policy not in ("expert", "random"):
        check_checkpoint_file(Path(args.policy))
    cli.writable_dir(args.out, "--out")
    if args.still is not None:
        cli.writable_dir(args.still.parent, "--still folder")
    results = record(
        scenario,
        args.policy,
        expert_gap,
        args.episodes,
        args.seed,
        args.out,
        not args.no_hud,
        args.still,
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
