"""Evaluate a policy on the crossing: ``python -m intersection_adapt.evaluate``.

    python -m intersection_adapt.evaluate --policy expert|random|CHECKPOINT.zip \
        [--expert-gap 80] --gap 80|120 --episodes N --seed S [--scenario gap80] [--json]

Evaluation episodes use the env seeds ``seed_offset + 10_000 * S + i`` (``i < N``), with
``seed_offset`` from the scenario's ``[evaluation]`` table: fixed, and disjoint from training.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from intersection_adapt.cli import Parser, UsageError, run_cli
from intersection_adapt.config import load_scenario
from intersection_adapt.env import make_env
from intersection_adapt.policies import Policy, add_policy_arguments, make_policy

SEEDS_PER_BLOCK = 10_000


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


def eval_seeds(offset: int, seed: int, episodes: int) -> list[int]:
    """The env seeds of an evaluation block."""
    if episodes > SEEDS_PER_BLOCK:
        raise UsageError(f"at most {SEEDS_PER_BLOCK} evaluation episodes per seed")
    return [offset + SEEDS_PER_BLOCK * seed + i for i in range(episodes)]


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
    p = Parser(prog="python -m intersection_adapt.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    add_policy_arguments(p, episodes=100)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    if args.seed < 0:
        raise UsageError(f"--seed must not be negative, got {args.seed}")
    scenario = load_scenario(args.scenario).with_gap(args.gap)
    env = make_env(scenario)
    policy = make_policy(args.policy, env, args.expert_gap or args.gap, seed=args.seed)
    seeds = eval_seeds(scenario.evaluation.seed_offset, args.seed, args.episodes)
    result = evaluate(policy, env, seeds)
    report = {"policy": args.policy, "gap_px": args.gap, "expert_gap_px": args.expert_gap,
              "scenario": scenario.name, "seed": args.seed, **asdict(result)}  # fmt: skip
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:>14}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
