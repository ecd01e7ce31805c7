"""Evaluation: run a policy for one episode per seed and tally the outcomes.

Evaluation episodes use the env seeds ``seed_offset + 10_000 * block + i`` (``i < n``), with
``seed_offset`` from the scenario's ``[evaluation]`` table: fixed, and disjoint from every
training stream (``intersection_adapt.seeds``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from intersection_adapt.agents.policies import Policy, make_policy
from intersection_adapt.config import Scenario
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.vocab import Backend
from intersection_adapt.world.batched import OUTCOMES, BatchedCrossing
from intersection_adapt.world.env import make_env

#: A batched policy: (observations of the scenes still running ``(m, d)``, the simulator,
#: their mask ``(n,)``) -> actions ``(m,)``.
BatchPolicy = Callable[[np.ndarray, BatchedCrossing, np.ndarray], np.ndarray]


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
    outcomes, returns, lengths = [], [], []
    for s in seeds:
        obs, info = env.reset(seed=s)
        total, steps, done = 0.0, 0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs, env))
            total += info["reward_unscaled"]
            steps += 1
            done = terminated or truncated
        outcomes.append(info["outcome"])
        returns.append(total)
        lengths.append(steps)
    return tally(outcomes, returns, lengths)


def greedy(model) -> Policy:
    """A model's greedy action for one observation."""
    return lambda obs, env: int(model.predict(obs, deterministic=True)[0])


def greedy_batch(model) -> BatchPolicy:
    """A model's greedy actions for a batch of observations: one forward pass."""
    return lambda obs, sim, active: np.asarray(model.predict(obs, deterministic=True)[0])


def expert_batch(gap_px: float) -> BatchPolicy:
    """The true-state expert of threshold ``gap_px``, for every running scene."""
    return lambda obs, sim, active: sim.expert_actions(gap_px)[active]


def tally(outcomes: list[str], returns, lengths) -> EvalResult:
    n = len(outcomes)
    return EvalResult(
        episodes=n,
        accuracy=outcomes.count("safe") / n,
        collision=outcomes.count("collision") / n,
        unsafe=outcomes.count("unsafe") / n,
        frozen=outcomes.count("frozen") / n,
        mean_return=float(np.mean(returns)),
        mean_length=float(np.mean(lengths)),
    )


def play_batched(
    scenario: Scenario,
    seeds: list[int],
    act: Callable[[np.ndarray, BatchedCrossing, np.ndarray], np.ndarray],
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """One episode per seed, all in one ``BatchedCrossing``, stepping the scenes still running
    together. ``act(obs (n, d), sim, active (n,))`` gives every scene's action ``(n,)`` (those
    of ended scenes are ignored). Returns each episode's outcome, unscaled return and length."""
    n = len(seeds)
    sim = BatchedCrossing(scenario, n)
    for i, s in enumerate(seeds):
        sim.reset_scene(i, s)
    obs, active = sim.observe(), np.ones(n, bool)
    returns, lengths = np.zeros(n), np.zeros(n, np.int64)
    outcome = np.zeros(n, np.int64)
    while active.any():
        out = sim.step(np.where(active, act(obs, sim, active), 0), active)
        returns[active] += out["reward"][active]
        lengths[active] += 1
        ended = active & out["terminated"]
        outcome[ended] = out["outcome"][ended]
        active &= ~ended
        obs = out["obs"]
    return [OUTCOMES[k] for k in outcome], returns, lengths


def evaluate_batched(policy: BatchPolicy, scenario: Scenario, seeds: list[int]) -> EvalResult:
    """One episode per seed (``play_batched``): the same episodes as ``evaluate`` on the
    highway-env env with those seeds; the policy sees the running scenes only."""

    def act(obs: np.ndarray, sim: BatchedCrossing, active: np.ndarray) -> np.ndarray:
        actions = np.zeros(len(obs), np.int64)
        actions[active] = policy(obs[active], sim, active)
        return actions

    return tally(*play_batched(scenario, seeds, act))


def model_evaluator(scenario: Scenario, seeds: list[int], sim: str | None = None):
    """``model -> EvalResult`` of the greedy policy on ``seeds``, on the scenario's simulator
    (``sim.backend``, or ``sim``): batched, or the highway-env env."""
    if (sim or scenario.sim.backend) == Backend.HIGHWAY:
        env = make_env(scenario)
        return lambda model: evaluate(greedy(model), env, seeds)
    return lambda model: evaluate_batched(greedy_batch(model), scenario, seeds)


def evaluate_policy(request: EvalRequest) -> EvalResult:
    """Evaluate ``request.policy`` on its evaluation block."""
    env = make_env(request.scenario)
    policy = make_policy(request.policy, env, request.expert_gap_px, seed=request.block)
    ev = request.scenario.evaluation
    return evaluate(policy, env, eval_seeds(ev.seed_offset, request.block, request.episodes))
