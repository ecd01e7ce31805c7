"""Evaluate a policy on the crossing: ``python -m intersection_adapt.evaluate``.

    python -m intersection_adapt.evaluate --policy expert|random|CHECKPOINT.zip \
        [--expert-gap 80] --gap 80|120 --episodes N --seed S [--scenario gap80] [--json]

``--seed S`` is the evaluation block: env seeds ``seed_offset + 10_000 * S + i`` (``i < N``),
disjoint from every training stream (``intersection_adapt.seeds``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from intersection_adapt.cli import Parser, add_policy_arguments, run_cli, shown
from intersection_adapt.config import check_gap, load_scenario
from intersection_adapt.run.evaluate import EvalRequest, evaluate_policy


def main(argv: list[str] | None = None) -> int:
    p = Parser(
        prog="python -m intersection_adapt.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_policy_arguments(p, episodes=100)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_gap(args.gap).with_flags(args.flags)
    expert_gap = check_gap(scenario, args.expert_gap or args.gap, "expert's gap")
    request = EvalRequest(args.policy, scenario, expert_gap, args.seed, args.episodes)
    result = evaluate_policy(request)
    report = {
        "policy": args.policy,
        "gap_px": args.gap,
        "expert_gap_px": expert_gap,
        "scenario": scenario.name,
        "seed": args.seed,
        **asdict(result),
    }
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:>18}: {shown(value)}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
