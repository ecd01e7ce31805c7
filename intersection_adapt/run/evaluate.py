"""Evaluation: run a policy for one episode per seed and tally the outcomes.

Evaluation episodes use the env seeds ``seed_offset + 10_000 * block + i`` (``i < n``), with
``seed_offset`` from the scenario's ``[evaluation]`` table: fixed, and disjoint from every
training stream (``intersection_adapt.seeds``).
"""

from __future__ import annotations

import functools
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
    """Rates over ``episodes`` (fractions), mean return in the paper's units, mean length.

    Attributes:
        rejected_gaps_mean: acceptable gaps let pass per episode (``GapRule``).
        median_wait_s: median time waited at the line before going (or until the end) [s].
        median_delay_s: over the episodes that crossed, the median of the wait behind the
            rule's own expert on the same traffic [s] (``expert_waits``); None where no
            episode crossed or no reference was given.
    """

    episodes: int
    accuracy: float
    collision: float
    unsafe: float
    frozen: float
    mean_return: float
    mean_length: float
    rejected_gaps_mean: float
    median_wait_s: float
    median_delay_s: float | None


@dataclass(frozen=True)
class Episodes:
    """One row per episode: outcome, unscaled return, length [policy steps], acceptable gaps
    rejected and time waited at the line [s]; arrays of shape ``(e,)``."""

    outcomes: list[str]
    returns: np.ndarray
    lengths: np.ndarray
    rejected_gaps: np.ndarray
    wait_s: np.ndarray

    def __getitem__(self, rows: slice) -> Episodes:
        return Episodes(
            self.outcomes[rows],
            self.returns[rows],
            self.lengths[rows],
            self.rejected_gaps[rows],
            self.wait_s[rows],
        )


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


def evaluate(
    policy: Policy, env: gym.Env, seeds: list[int], reference_wait_s: np.ndarray | None = None
) -> EvalResult:
    """Run one episode per seed and tally the outcomes (``reference_wait_s``: see ``tally``)."""
    outcomes, returns, lengths, rejected, waits = [], [], [], [], []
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
        rejected.append(info["rejected_gaps"])
        waits.append(info["wait_s"])
    episodes = Episodes(outcomes, *(np.asarray(a) for a in (returns, lengths, rejected, waits)))
    return tally(episodes, reference_wait_s)


def greedy(model) -> Policy:
    """A model's greedy action for one observation."""
    return lambda obs, env: int(model.predict(obs, deterministic=True)[0])


def greedy_batch(model) -> BatchPolicy:
    """A model's greedy actions for a batch of observations: one forward pass."""
    return lambda obs, sim, active: np.asarray(model.predict(obs, deterministic=True)[0])


def expert_batch(gap_px: float) -> BatchPolicy:
    """The true-state expert of threshold ``gap_px``, for every running scene."""
    return lambda obs, sim, active: sim.expert_actions(gap_px)[active]


def tally(episodes: Episodes, reference_wait_s: np.ndarray | None = None) -> EvalResult:
    """The rates of ``episodes``; ``reference_wait_s`` ``(e,)``: the rule's expert's wait on
    the same seeds (``expert_waits``), for the delay."""
    outcomes, n = episodes.outcomes, len(episodes.outcomes)
    delay = None
    if reference_wait_s is not None:
        crossed = np.isin(outcomes, ("safe", "unsafe"))
        if crossed.any():
            delay = float(np.median((episodes.wait_s - reference_wait_s)[crossed]))
    return EvalResult(
        episodes=n,
        accuracy=outcomes.count("safe") / n,
        collision=outcomes.count("collision") / n,
        unsafe=outcomes.count("unsafe") / n,
        frozen=outcomes.count("frozen") / n,
        mean_return=float(np.mean(episodes.returns)),
        mean_length=float(np.mean(episodes.lengths)),
        rejected_gaps_mean=float(np.mean(episodes.rejected_gaps)),
        median_wait_s=float(np.median(episodes.wait_s)),
        median_delay_s=delay,
    )


#: (observations of the simulator's scenes ``(m, d)``, the simulator, the running ones among
#: them ``(m,)``, each scene's index into the seeds played ``(m,)``) -> actions ``(m,)``.
SceneAct = Callable[[np.ndarray, BatchedCrossing, np.ndarray, np.ndarray], np.ndarray]


@dataclass
class SceneStep:
    """One step of ``step_batched``: the simulator after it (before any cut-down), the original
    index of each of its scenes, which were running into the step and which ended in it, the
    step's output, and ``probe(sim)`` taken just before it."""

    sim: BatchedCrossing
    rows: np.ndarray
    active: np.ndarray
    ended: np.ndarray
    out: dict[str, np.ndarray]
    before: object


def step_batched(
    scenario: Scenario,
    seeds: list[int],
    act: SceneAct,
    compact_below: float = 0.5,
    probe: Callable[[BatchedCrossing], object] | None = None,
):
    """Play one episode per seed, all in one ``BatchedCrossing``, stepping the scenes still
    running together, and yield a ``SceneStep`` after every step. ``act(obs, sim, active,
    rows)`` gives the actions of the simulator's scenes (those of ended scenes are ignored).
    Once fewer than ``compact_below`` of its scenes are running, the simulator is cut down to
    those (``BatchedCrossing.take``, which changes no episode; 0 never cuts), so that a few long
    episodes do not cost the whole batch."""
    n = len(seeds)
    sim = BatchedCrossing(scenario, n)
    for i, s in enumerate(seeds):
        sim.reset_scene(i, int(s))
    obs, active, rows = sim.observe(), np.ones(n, bool), np.arange(n)
    while active.any():
        before = probe(sim) if probe is not None else None
        out = sim.step(np.where(active, act(obs, sim, active, rows), 0), active)
        ended = active & out["terminated"]
        yield SceneStep(sim, rows, active.copy(), ended, out, before)
        active &= ~ended
        obs = out["obs"]
        if active.any() and active.mean() < compact_below:
            keep = np.flatnonzero(active)
            sim, rows, obs, active = sim.take(keep), rows[keep], obs[keep], active[keep]


def play_batched(
    scenario: Scenario, seeds: list[int], act: SceneAct, compact_below: float = 0.5
) -> Episodes:
    """One episode per seed (``step_batched``): each one's outcome, return, length, rejected
    gaps and wait."""
    n = len(seeds)
    returns, lengths = np.zeros(n), np.zeros(n, np.int64)
    outcome, rejected, waits = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n)
    for st in step_batched(scenario, seeds, act, compact_below):
        rows, active, ended, out = st.rows, st.active, st.ended, st.out
        returns[rows[active]] += out["reward"][active]
        lengths[rows[active]] += 1
        outcome[rows[ended]] = out["outcome"][ended]
        rejected[rows[ended]] = out["rejected_gaps"][ended]
        waits[rows[ended]] = out["wait_s"][ended]
    return Episodes([OUTCOMES[k] for k in outcome], returns, lengths, rejected, waits)


def expert_waits(scenario: Scenario, seeds: list[int]) -> np.ndarray:
    """See ``_expert_waits`` (cached: every run of a process shares its reference)."""
    return _expert_waits(scenario, tuple(seeds)).copy()


@functools.lru_cache(maxsize=16)
def _expert_waits(scenario: Scenario, seeds: tuple[int, ...]) -> np.ndarray:
    """The rule's own true-state expert's wait at the line on each seed [s], ``(e,)``: the
    reference of ``median_delay_s``. The ado traffic never reacts to a waiting ego (cars
    follow only each other), so an episode's traffic up to the moment the ego goes is the same
    under every policy, and the two waits are measured on the same gaps."""
    gap = scenario.rule.gap_px
    return play_batched(
        scenario, list(seeds), lambda obs, sim, active, rows: sim.expert_actions(gap)
    ).wait_s


def evaluate_batched(
    policy: BatchPolicy,
    scenario: Scenario,
    seeds: list[int],
    reference_wait_s: np.ndarray | None = None,
) -> EvalResult:
    """One episode per seed (``play_batched``): the same episodes as ``evaluate`` on the
    highway-env env with those seeds; the policy sees the running scenes only."""

    def act(obs: np.ndarray, sim: BatchedCrossing, active: np.ndarray, rows) -> np.ndarray:
        actions = np.zeros(len(obs), np.int64)
        actions[active] = policy(obs[active], sim, active)
        return actions

    return tally(play_batched(scenario, seeds, act), reference_wait_s)


def model_evaluator(
    scenario: Scenario, seeds: list[int], sim: str | None = None, delay: bool = False
):
    """``model -> EvalResult`` of the greedy policy on ``seeds``, on the scenario's simulator
    (``sim.backend``, or ``sim``): batched, or the highway-env env. ``delay``: measure the
    delay behind the rule's expert (one expert play of ``seeds``, on the batched simulator,
    which equals the highway-env scene)."""
    reference = expert_waits(scenario, seeds) if delay else None
    if (sim or scenario.sim.backend) == Backend.HIGHWAY:
        env = make_env(scenario)
        return lambda model: evaluate(greedy(model), env, seeds, reference)
    return lambda model: evaluate_batched(greedy_batch(model), scenario, seeds, reference)


def evaluate_policy(request: EvalRequest) -> EvalResult:
    """Evaluate ``request.policy`` on its evaluation block, with the delay behind the rule's
    expert."""
    env = make_env(request.scenario)
    policy = make_policy(request.policy, env, request.expert_gap_px, seed=request.block)
    ev = request.scenario.evaluation
    seeds = eval_seeds(ev.seed_offset, request.block, request.episodes)
    return evaluate(policy, env, seeds, expert_waits(request.scenario, seeds))
