"""Evaluate a policy on the crossing: ``python -m intersection_adapt.evaluate``.

    python -m intersection_adapt.evaluate --policy expert|random|CHECKPOINT.zip \
        [--expert-gap 80] --gap 80|120 --episodes N --seed S [--scenario gap80] [--json]

Evaluation episodes use the env seeds ``seed_offset + 10_000 * S + i`` (``i < N``), with
``seed_offset`` from the scenario's ``[evaluation]`` table: fixed, and disjoint from every
training stream (``intersection_adapt.seeds``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from intersection_adapt.cli import Parser, run_cli
from intersection_adapt.config import check_gap, load_scenario
from intersection_adapt.env import make_env
from intersection_adapt.policies import Policy, add_policy_arguments, make_policy
from intersection_adapt.seeds import eval_seeds


@dataclass(frozen=True)
class EvalResult:
    """Rates over ``episodes`` (fractions), mean return in the paper's units, mean length."""

    episodes: int
    accuracy: float
    collision: float
    unsafe: float
    frozen: float
    mean_return: float
    mean_length: float


def evaluate(policy: Policy, env: gym.Env, seeds: list[int]) -> EvalResult:
    """Run one episode per seed and tally the outcomes."""
    counts = {"safe": 0, "collision": 0, "unsafe": 0, "frozen": 0}
    returns, lengths = [], []
    for s in seeds:
        obs, info = env.reset(seed=s)
        total, steps, done = 0.0, 0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs, env))
            total += info["reward_unscaled"]
            steps += 1
            done = terminated or truncated
        counts[info["outcome"]] = counts.get(info["outcome"], 0) + 1
        returns.append(total)
        lengths.append(steps)
    n = len(seeds)
    return EvalResult(
        episodes=n,
        accuracy=counts["safe"] / n,
        collision=counts["collision"] / n,
        unsafe=counts["unsafe"] / n,
        frozen=counts["frozen"] / n,
        mean_return=float(np.mean(returns)),
        mean_length=float(np.mean(lengths)),
    )


def main(argv: list[str] | None = None) -> int:
    p = Parser(
        prog="python -m intersection_adapt.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_policy_arguments(p, episodes=100)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_gap(args.gap)
    env = make_env(scenario)
    expert_gap = check_gap(scenario, args.expert_gap or args.gap, "expert's gap")
    policy = make_policy(args.policy, env, expert_gap, seed=args.seed)
    seeds = eval_seeds(scenario.evaluation.seed_offset, args.seed, args.episodes)
    result = evaluate(policy, env, seeds)
    report = {
        "policy": args.policy,
        "gap_px": args.gap,
        "expert_gap_px": args.expert_gap,
        "scenario": scenario.name,
        "seed": args.seed,
        **asdict(result),
    }
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:>14}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
