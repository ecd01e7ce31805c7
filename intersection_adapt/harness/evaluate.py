"""Evaluation: run a policy for one episode per seed and tally the outcomes.

Evaluation episodes use the env seeds ``seed_offset + 10_000 * block + i`` (``i < n``), with
``seed_offset`` from the scenario's ``[evaluation]`` table: fixed, and disjoint from every
training stream (``intersection_adapt.seeds``).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from intersection_adapt.agents.policies import Policy, make_policy
from intersection_adapt.config import Scenario
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import make_env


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


@dataclass(frozen=True)
class EvalRequest:
    """What ``evaluate_policy`` runs.

    Attributes:
        policy: ``expert``, ``random`` or an SB3 checkpoint path.
        scenario: the scenario, its rule the one judged by.
        expert_gap_px: the expert's own threshold [px] (``expert`` policy).
        block: the evaluation block (``intersection_adapt.seeds``).
        episodes: episodes, at most 10,000.
    """

    policy: str
    scenario: Scenario
    expert_gap_px: float
    block: int
    episodes: int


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


def evaluate_policy(request: EvalRequest) -> EvalResult:
    """Evaluate ``request.policy`` on its evaluation block."""
    env = make_env(request.scenario)
    policy = make_policy(request.policy, env, request.expert_gap_px, seed=request.block)
    ev = request.scenario.evaluation
    return evaluate(policy, env, eval_seeds(ev.seed_offset, request.block, request.episodes))
