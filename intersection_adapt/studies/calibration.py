"""Calibration of a task family: is every rule meaningful, and does none leak its answer?

For a scenario and a list of rules (gap thresholds in px), on evaluation episodes of the
batched simulator:

- ``expert``: the true-state expert of each rule, judged by that rule (it should be ~1);
- ``expertG``: the G-px expert judged by every rule (wider rules should fail a bold expert;
  with patience, laxer rules should fail a cautious one);
- ``observedG``: the G-px rule computed from the observation alone (``observation_expert``),
  judged by every rule: the observation carries a rule when it meets it;
- ``random``: uniform stop/go actions, judged by every rule;
- ``paper120``: under ``paper`` flags, "go iff the 120-px input", judged by every rule;
- ``single_input``: per observation mode and rule, the best policy "before the ego has moved,
  go iff input ``k`` is above ``t``", chosen over every input and a grid of thresholds on
  ``search_episodes`` of one block and scored on ``episodes`` of another.

The threshold policies keep going once the ego has moved (as the expert does), which only
makes them stronger than the literal "go iff input k > t" (that one stops inside the ado lane
whenever the input drops, and is hit). A policy's episodes do not depend on the rule, only
their judgement does: each policy is simulated once, without patience, counting every rule's
acceptable gaps let pass, and judged under every rule from the gap it crossed through and, with
the scenario's patience k, the gaps it let pass (``Played.judge``: patience only ends an episode
early, at the k-th rejection). Beside each accuracy the table keeps the frozen share, the mean
rejected gaps and the median delay behind the rule's own expert on the same traffic.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from intersection_adapt.config import Scenario, ScenarioError, check_gap
from intersection_adapt.run.evaluate import step_batched
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.studies.calibration_table import Bounds, checks
from intersection_adapt.vocab import FlagMode
from intersection_adapt.world.batched import BatchedCrossing
from intersection_adapt.world.env import FIRST_FLAG, GO
from intersection_adapt.world.gaps import Geometry
from intersection_adapt.world.kinematics import predict_go_batch
from intersection_adapt.world.observation import EGO_X, IN_CROSSING, ego_column

SimPolicy = Callable[[np.ndarray, BatchedCrossing, int], np.ndarray]


#: The policy of the scenes ``rows`` (indices into the seeds played): rebuilt when ``play``
#: cuts its simulator down to the scenes still running.
PolicyFactory = Callable[[np.ndarray], SimPolicy]


CALIBRATION_BLOCK = 3  # held-out episodes (evaluation block; see intersection_adapt.seeds)


SEARCH_BLOCK = 4  # episodes on which the best single-input policy is chosen


THRESHOLDS = tuple(np.round(np.linspace(-0.9, 0.9, 19), 2))  # position inputs (fractions of range)


@dataclass(frozen=True)
class Played:
    """One row per episode of ``play``, judged afterwards under any of its rules.

    Attributes:
        rules_px: the rules whose acceptable gaps were counted.
        crossed: crossed without a collision ``(n,)`` bool.
        gap: the gap crossed through [px] ``(n,)``, NaN where the ego did not cross.
        timed_out: ran out the time limit ``(n,)`` bool.
        rejected: acceptable gaps of each rule let pass before the ego went ``(n, m)``.
        wait_s: time waited at the line [s] ``(n,)``.
    """

    rules_px: tuple[float, ...]
    crossed: np.ndarray
    gap: np.ndarray
    timed_out: np.ndarray
    rejected: np.ndarray
    wait_s: np.ndarray

    def judge(self, rule_px: float, patience_gaps: int) -> tuple[np.ndarray, np.ndarray]:
        """(safe ``(n,)``, frozen ``(n,)``) under ``rule_px`` with that patience: exactly the
        episodes the rule would have played, since the policy sees nothing of the rule, and
        patience only ends an episode at its k-th rejection, before the ego went."""
        j = self.rules_px.index(rule_px)
        impatient = (
            self.rejected[:, j] >= patience_gaps
            if patience_gaps > 0
            else np.zeros_like(self.crossed)
        )
        safe = self.crossed & (np.nan_to_num(self.gap, nan=-1.0) >= rule_px) & ~impatient
        return safe, self.timed_out | impatient

    def outcomes(
        self, rule_px: float, patience_gaps: int, reference_wait_s: np.ndarray
    ) -> dict[str, float | None]:
        """Accuracy, frozen share, mean rejected gaps (at most k) and the median delay behind
        the rule's expert (``reference_wait_s``) over the crossings, under ``rule_px``."""
        safe, frozen = self.judge(rule_px, patience_gaps)
        rejected = self.rejected[:, self.rules_px.index(rule_px)]
        if patience_gaps > 0:
            rejected = np.minimum(rejected, patience_gaps)
        crossed = self.crossed & ~frozen
        delay = (self.wait_s - reference_wait_s)[crossed]
        return {
            "accuracy": float(safe.mean()),
            "frozen_share": float(frozen.mean()),
            "rejected_gaps_mean": float(rejected.mean()),
            "median_delay_s": float(np.median(delay)) if delay.size else None,
        }


def play(
    scenario: Scenario,
    policy: PolicyFactory,
    seeds: list[int],
    rules_px: tuple[float, ...] = (),
    compact_below: float = 0.5,
) -> Played:
    """One episode per seed, all in one simulator, without patience (``Played.judge`` applies
    it afterwards); the acceptable gaps of each rule ``rules_px`` are counted as ``GapRule``
    counts its own. Once fewer than ``compact_below`` of its scenes are still running, the
    simulator is cut down to those (``BatchedCrossing.take``; 0 never cuts), so that a few
    long episodes do not cost the whole batch.

    Args:
        policy: ``rows -> SimPolicy`` for the scenes ``rows`` (indices into ``seeds``).
    """
    n, rules_px = len(seeds), tuple(float(r) for r in rules_px)
    crossed, gap = np.zeros(n, bool), np.full(n, np.nan)
    timed_out, wait = np.zeros(n, bool), np.zeros(n)
    rejected = np.zeros((n, len(rules_px)), np.int64)
    current = {"rows": None, "policy": None, "step": 0}  # the scenes' policy, the step index

    def act(
        obs: np.ndarray, sim: BatchedCrossing, active: np.ndarray, rows: np.ndarray
    ) -> np.ndarray:
        if rows is not current["rows"]:  # the first step, or the simulator was cut down
            current["rows"], current["policy"] = rows, policy(rows)
        step, current["step"] = current["step"], current["step"] + 1
        return current["policy"](obs, sim, step)

    windows = functools.partial(_windows, rules_px=rules_px)
    scenes = step_batched(scenario.with_patience(0), seeds, act, compact_below, probe=windows)
    for st in scenes:
        rows, active, ended, out, sim = st.rows, st.active, st.ended, st.out, st.sim
        closed = st.before & ~windows(sim) & sim.waiting()[:, None]
        rejected[rows] += closed & active[:, None]
        crossed[rows[ended]] = (out["crossed"] & ~out["crashed"])[ended]
        gap[rows[ended]] = out["gap_px"][ended]
        timed_out[rows[ended]] = out["frozen"][ended]
        wait[rows[ended]] = out["wait_s"][ended]
    return Played(rules_px, crossed, np.where(crossed, gap, np.nan), timed_out, rejected, wait)


def _windows(sim: BatchedCrossing, rules_px: tuple[float, ...]) -> np.ndarray:
    """Per scene and rule: the ego waits and the rule's expert would go, ``(n, m)`` bool."""
    waiting = sim.waiting()
    return np.stack([waiting & sim.gap_open(r) for r in rules_px], axis=1).reshape(sim.n, -1)


def accuracy(played: Played, rule_px: float, patience_gaps: int = 0) -> float:
    """The fraction of episodes crossing safely under the rule ``rule_px``."""
    return float(played.judge(rule_px, patience_gaps)[0].mean())


def expert_policy(gap_px: float) -> PolicyFactory:
    return lambda rows: lambda obs, sim, step: sim.expert_actions(gap_px)


def observation_expert(scenario: Scenario, gap_px: float) -> PolicyFactory:
    """The rule's expert computed from the observation alone: the ``observed_ado`` nearest ado
    positions and the ego's (a clipped or absent entry is no car), every ado car assumed at
    the scene's ado speed without acceleration, since the observation has no speeds. Goes once
    the observed ego has moved, as the expert does. What it scores under a rule is a lower
    bound on what a learner of this observation can score there."""
    scene, g = scenario.scene, Geometry.from_scene(scenario.scene)
    k, r = scene.observed_ado, scene.observation_range_m
    x_col, in_col = ego_column(scenario, EGO_X), ego_column(scenario, IN_CROSSING)

    def act(obs: np.ndarray, sim: BatchedCrossing, step: int) -> np.ndarray:
        ado = obs[:, :k].astype(float)
        alive = np.abs(ado) < 1.0
        y = np.where(alive, ado * r, 0.0)
        ego_x = obs[:, x_col].astype(float) * r
        speed = np.full_like(y, scene.ado_speed_mps)
        gap, fits = predict_go_batch(ego_x, y, speed, np.zeros_like(y), alive, scenario, g)
        moved = ego_x > g.ego_start_x_m + 1e-4
        go = moved | (obs[:, in_col] > 0.5) | (fits & (gap * scene.px_per_m >= gap_px))
        return go.astype(np.int64) * GO

    return lambda rows: act


def random_policy(seed: int, n: int, max_steps: int) -> PolicyFactory:
    """Uniform stop/go: scene ``j``'s action at step ``t`` is entry ``(j, t)`` of one table
    drawn up front from ``seed``, so a scene's actions never depend on the others."""
    table = np.random.default_rng(seed).integers(0, 2, (n, max_steps)) * GO
    return lambda rows: lambda obs, sim, step: table[rows, step]


def max_steps(scenario: Scenario) -> int:
    """The policy steps of the longest episode (one that ends frozen)."""
    return int(np.ceil(scenario.scene.max_duration_s * scenario.scene.policy_hz)) + 1


def threshold_policy(inputs: np.ndarray, thresholds: np.ndarray) -> PolicyFactory:
    """Scene ``j`` goes iff ``obs[j, inputs[j]] > thresholds[j]``, or once its ego has moved."""

    def factory(rows: np.ndarray) -> SimPolicy:
        k, t, idx = inputs[rows], thresholds[rows], np.arange(len(rows))

        def act(obs: np.ndarray, sim: BatchedCrossing, step: int) -> np.ndarray:
            moved = sim.ego_x > sim.g.ego_start_x_m + 1e-6
            return ((obs[idx, k] > t) | moved).astype(np.int64) * GO

        return act

    return factory


def _candidates(scenario: Scenario) -> dict[str, list[tuple[int, float]]]:
    """Every (input, threshold) per observation mode: the ado positions on ``THRESHOLDS`` (the
    same in every mode), each mode's flag inputs at 0.5. The four ego inputs are left out: they
    are constant until the ego moves, so they only give "always go" or "never go", which the
    ado inputs' extreme thresholds already give."""
    k = scenario.scene.observed_ado
    positions = [(i, t) for i in range(k) for t in THRESHOLDS]
    flags = [(k + FIRST_FLAG + j, 0.5) for j in range(len(scenario.flag_gaps_px))]
    return {
        FlagMode.NONE: positions,
        FlagMode.PAPER: positions + flags,
        FlagMode.ORACLE: positions + flags,
    }


def _play_candidates(scenario: Scenario, mode: str, cands, seeds, rules) -> Played:
    """Every candidate on every seed in one simulator, candidate-major (``c * e`` rows)."""
    e = len(seeds)
    inputs = np.repeat([i for i, _ in cands], e)
    thresholds = np.repeat([t for _, t in cands], e)
    return play(
        scenario.with_flags(mode),
        threshold_policy(inputs, thresholds),
        list(seeds) * len(cands),
        rules,
    )


def best_single_input(
    scenario: Scenario, rules: list[float], search: list[int], held_out: list[int]
) -> dict[str, dict[str, dict[str, float]]]:
    """Per mode and rule: the best (input, threshold) on ``search``, scored on ``held_out``,
    both judged with the scenario's patience."""
    cands = _candidates(scenario)
    k, patience, e = scenario.scene.observed_ado, scenario.rule.patience_gaps, len(search)
    flag_cands = cands[FlagMode.PAPER][len(cands[FlagMode.NONE]) :]
    played = {
        "positions": _play_candidates(scenario, FlagMode.NONE, cands[FlagMode.NONE], search, rules)
    }
    for mode in (FlagMode.PAPER, FlagMode.ORACLE):
        played[mode] = _play_candidates(scenario, mode, flag_cands, search, rules)
    held: dict[tuple[str, int, float], Played] = {}

    def held_out_play(mode: str, i: int, t: float) -> Played:
        """The held-out episodes of "go iff input i > t", played once: a position input's
        episodes are the same in every mode (only the flag inputs differ)."""
        key = ("positions" if i < k else mode, i, t)
        if key not in held:
            policy = threshold_policy(np.full(len(held_out), i), np.full(len(held_out), t))
            held[key] = play(scenario.with_flags(mode), policy, held_out, rules)
        return held[key]

    def scores(p: Played, rule: float) -> np.ndarray:
        return p.judge(rule, patience)[0].reshape(-1, e).mean(axis=1)

    out: dict[str, dict[str, dict[str, float]]] = {}
    for mode in (FlagMode.ORACLE, FlagMode.PAPER, FlagMode.NONE):  # the threshold modes
        out[mode] = {}
        for rule in rules:
            score = scores(played["positions"], rule)
            if mode != FlagMode.NONE:
                score = np.concatenate([score, scores(played[mode], rule)])
            best = int(np.argmax(score))
            i, t = cands[mode][best]
            out[mode][f"{rule:g}"] = {
                "input": int(i),
                "input_name": input_name(i, k, scenario.flag_gaps_px),
                "threshold": float(t),
                "search_accuracy": float(score[best]),
                "accuracy": accuracy(held_out_play(mode, i, t), rule, patience),
            }
    return out


def input_name(i: int, observed_ado: int, flag_gaps_px) -> str:
    """A readable name of observation input ``i``."""
    if i < observed_ado:
        return f"ado y #{i}"
    names = ["ego x", "ego y", "to far side", "in crossing"]
    names += [f"flag {g:g} px" for g in flag_gaps_px]
    return names[i - observed_ado]


def reference_policies(
    scenario: Scenario, rules: list[float], episodes: int, rewired_input_px: float
) -> dict[str, tuple[Scenario, PolicyFactory]]:
    """The calibration's policies, by row name: each rule's true-state expert and observation
    expert, a random policy, and the paper's rewired input read as a threshold."""
    policies: dict[str, tuple[Scenario, PolicyFactory]] = {
        f"expert{rule:g}": (scenario, expert_policy(rule)) for rule in rules
    }
    policies |= {f"observed{r:g}": (scenario, observation_expert(scenario, r)) for r in rules}
    policies["random"] = (scenario, random_policy(CALIBRATION_BLOCK, episodes, max_steps(scenario)))
    if rewired_input_px in scenario.flag_gaps_px:
        flag = scenario.flag_gaps_px.index(rewired_input_px)
        k = scenario.scene.observed_ado + FIRST_FLAG + flag
        policies[f"{FlagMode.PAPER}{rewired_input_px:g}"] = (
            scenario.with_flags(FlagMode.PAPER),
            threshold_policy(np.full(episodes, k), np.full(episodes, 0.5)),
        )
    return policies


def calibrate(
    scenario: Scenario,
    rules: list[float],
    episodes: int = 500,
    search_episodes: int = 200,
    source_px: float = 80.0,
    rewired_input_px: float = 120.0,
    bounds: Bounds | None = None,
) -> dict[str, object]:
    """The calibration table of ``scenario`` under ``rules`` (see the module docstring), every
    episode judged with the scenario's patience (``rule.patience_gaps``).

    Raises:
        ScenarioError: a rule wider than any gap the scenario spawns.
    """
    scenario = scenario.with_raw_inputs()  # the observation expert decodes raw inputs
    for rule in rules:
        check_gap(scenario, rule, "rule")
    rules = [float(r) for r in rules]
    if source_px not in rules:
        raise ScenarioError(f"the source rule {source_px:g} px must be one of the rules")
    bounds = bounds or Bounds()
    patience = scenario.rule.patience_gaps
    ev = scenario.evaluation
    held_out = eval_seeds(ev.seed_offset, CALIBRATION_BLOCK, episodes)
    search = eval_seeds(ev.seed_offset, SEARCH_BLOCK, search_episodes)
    policies = reference_policies(scenario, rules, episodes, rewired_input_px)
    played = {name: play(sc, policy, held_out, rules) for name, (sc, policy) in policies.items()}
    reference = {f"{r:g}": played[f"expert{r:g}"].wait_s for r in rules}
    outcomes = {
        name: {f"{r:g}": p.outcomes(r, patience, reference[f"{r:g}"]) for r in rules}
        for name, p in played.items()
    }
    rows = {"expert": {f"{r:g}": outcomes[f"expert{r:g}"][f"{r:g}"]["accuracy"] for r in rules}}
    for name, by_rule in outcomes.items():
        rows[name] = {rule: o["accuracy"] for rule, o in by_rule.items()}
    single = best_single_input(scenario, rules, search, held_out)
    return {
        "scenario": scenario.name,
        "rules_px": rules,
        "patience_gaps": patience,
        "episodes": episodes,
        "search_episodes": search_episodes,
        "blocks": {"held_out": CALIBRATION_BLOCK, "search": SEARCH_BLOCK},
        "thresholds": [float(t) for t in THRESHOLDS],
        "rows": rows,
        "outcomes": outcomes,
        "single_input": single,
        "checks": checks(rows, single, rules, source_px, rewired_input_px, bounds),
    }
