"""Calibration of a task family: is every rule meaningful, and does none leak its answer?

For a scenario and a list of rules (gap thresholds in px), on evaluation episodes of the
batched simulator:

- ``expert``: the true-state expert of each rule, judged by that rule (it should be ~1);
- ``expert80``: the source rule's expert judged by every rule (wider rules should fail it);
- ``random``: uniform stop/go actions, judged by every rule;
- ``paper120``: under ``paper`` flags, "go iff the 120-px input", judged by every rule;
- ``single_input``: per observation mode and rule, the best policy "before the ego has moved,
  go iff input ``k`` is above ``t``", chosen over every input and a grid of thresholds on
  ``search_episodes`` of one block and scored on ``episodes`` of another.

The threshold policies keep going once the ego has moved (as the expert does), which only
makes them stronger than the literal "go iff input k > t" (that one stops inside the ado lane
whenever the input drops, and is hit). A policy's episodes do not depend on the rule, only
their judgement does: each policy is simulated once and judged under every rule from the gap
it crossed through.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from intersection_adapt.config import Scenario, check_gap
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.vocab import FlagMode
from intersection_adapt.world.batched import BatchedCrossing
from intersection_adapt.world.env import FIRST_FLAG, GO

#: (observations ``(n, d)``, the simulator, step index) -> actions ``(n,)``.
SimPolicy = Callable[[np.ndarray, BatchedCrossing, int], np.ndarray]
#: The policy of the scenes ``rows`` (indices into the seeds played): rebuilt when ``play``
#: cuts its simulator down to the scenes still running.
PolicyFactory = Callable[[np.ndarray], SimPolicy]

CALIBRATION_BLOCK = 3  # held-out episodes (evaluation block; see intersection_adapt.seeds)
SEARCH_BLOCK = 4  # episodes on which the best single-input policy is chosen
THRESHOLDS = tuple(np.round(np.linspace(-0.9, 0.9, 19), 2))  # position inputs (fractions of range)


@dataclass(frozen=True)
class Bounds:
    """What a calibrated family must show (issue 11's four bounds, and the single-input one)."""

    expert_min: float = 0.99  # each rule's expert under its own rule
    source_expert_max: float = 0.60  # the source expert under the wider target rules
    random_max: float = 0.20  # a uniformly random policy under every rule
    rewired_max: float = 0.60  # "go iff the 120-px paper input" under the widest rule
    single_input_max: float = 0.60  # the best single-input paper policy under the widest rule


def play(
    scenario: Scenario, policy: PolicyFactory, seeds: list[int], compact_below: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """One episode per seed, all in one simulator; once fewer than ``compact_below`` of its
    scenes are still running, the simulator is cut down to those (``BatchedCrossing.take``;
    0 never cuts), so that a few long episodes do not cost the whole batch.

    Args:
        policy: ``rows -> SimPolicy`` for the scenes ``rows`` (indices into ``seeds``).

    Returns:
        (crossed without a collision ``(n,)`` bool, the gap crossed through [px] ``(n,)``, NaN
        where the ego did not cross).
    """
    n = len(seeds)
    sim = BatchedCrossing(scenario, n)
    for i, s in enumerate(seeds):
        sim.reset_scene(i, int(s))
    rows = np.arange(n)  # the original index of each scene of ``sim``
    act = policy(rows)
    obs, active = sim.observe(), np.ones(n, bool)
    crossed, gap = np.zeros(n, bool), np.full(n, np.nan)
    step = 0
    while active.any():
        actions = np.where(active, act(obs, sim, step), 0)
        out = sim.step(actions, active)
        ended = active & out["terminated"]
        crossed[rows[ended]] = (out["crossed"] & ~out["crashed"])[ended]
        gap[rows[ended]] = out["gap_px"][ended]
        active &= ~ended
        obs, step = out["obs"], step + 1
        if active.any() and active.mean() < compact_below:
            keep = np.flatnonzero(active)
            sim, rows, obs, active = sim.take(keep), rows[keep], obs[keep], active[keep]
            act = policy(rows)
    return crossed, np.where(crossed, gap, np.nan)


def accuracy(crossed: np.ndarray, gap: np.ndarray, rule_px: float) -> float:
    """The fraction of episodes crossing safely under the rule ``rule_px``."""
    return float(np.mean(crossed & (np.nan_to_num(gap, nan=-1.0) >= rule_px)))


def expert_policy(gap_px: float) -> PolicyFactory:
    return lambda rows: lambda obs, sim, step: sim.expert_actions(gap_px)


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


def _play_candidates(scenario: Scenario, mode: str, cands, seeds):
    """Every candidate on every seed in one simulator; (crossed, gap) shaped ``(c, e)``."""
    e = len(seeds)
    inputs = np.repeat([i for i, _ in cands], e)
    thresholds = np.repeat([t for _, t in cands], e)
    crossed, gap = play(
        scenario.with_flags(mode), threshold_policy(inputs, thresholds), list(seeds) * len(cands)
    )
    return crossed.reshape(len(cands), e), gap.reshape(len(cands), e)


def best_single_input(
    scenario: Scenario, rules: list[float], search: list[int], held_out: list[int]
) -> dict[str, dict[str, dict[str, float]]]:
    """Per mode and rule: the best (input, threshold) on ``search``, scored on ``held_out``."""
    cands = _candidates(scenario)
    k = scenario.scene.observed_ado
    flag_cands = cands[FlagMode.PAPER][len(cands[FlagMode.NONE]) :]
    played = {"positions": _play_candidates(scenario, FlagMode.NONE, cands[FlagMode.NONE], search)}
    for mode in (FlagMode.PAPER, FlagMode.ORACLE):
        played[mode] = _play_candidates(scenario, mode, flag_cands, search)
    held: dict[tuple[str, int, float], tuple[np.ndarray, np.ndarray]] = {}

    def held_out_play(mode: str, i: int, t: float):
        """The held-out episodes of "go iff input i > t", played once: a position input's
        episodes are the same in every mode (only the flag inputs differ)."""
        key = ("positions" if i < k else mode, i, t)
        if key not in held:
            policy = threshold_policy(np.full(len(held_out), i), np.full(len(held_out), t))
            held[key] = play(scenario.with_flags(mode), policy, held_out)
        return held[key]

    out: dict[str, dict[str, dict[str, float]]] = {}
    for mode in FlagMode:
        crossed, gap = played["positions"]
        if mode != FlagMode.NONE:
            crossed = np.concatenate([crossed, played[mode][0]])
            gap = np.concatenate([gap, played[mode][1]])
        out[mode] = {}
        for rule in rules:
            scores = np.mean(crossed & (np.nan_to_num(gap, nan=-1.0) >= rule), axis=1)
            best = int(np.argmax(scores))
            i, t = cands[mode][best]
            c, g = held_out_play(mode, i, t)
            out[mode][f"{rule:g}"] = {
                "input": int(i),
                "input_name": input_name(i, k, scenario.flag_gaps_px),
                "threshold": float(t),
                "search_accuracy": float(scores[best]),
                "accuracy": accuracy(c, g, rule),
            }
    return out


def input_name(i: int, observed_ado: int, flag_gaps_px) -> str:
    """A readable name of observation input ``i``."""
    if i < observed_ado:
        return f"ado y #{i}"
    names = ["ego x", "ego y", "to far side", "in crossing"]
    names += [f"flag {g:g} px" for g in flag_gaps_px]
    return names[i - observed_ado]


def calibrate(
    scenario: Scenario,
    rules: list[float],
    episodes: int = 500,
    search_episodes: int = 200,
    source_px: float = 80.0,
    rewired_input_px: float = 120.0,
) -> dict[str, object]:
    """The calibration table of ``scenario`` under ``rules`` (see the module docstring).

    Raises:
        ScenarioError: a rule wider than any gap the scenario spawns.
    """
    for rule in rules:
        check_gap(scenario, rule, "rule")
    ev = scenario.evaluation
    held_out = eval_seeds(ev.seed_offset, CALIBRATION_BLOCK, episodes)
    search = eval_seeds(ev.seed_offset, SEARCH_BLOCK, search_episodes)
    rows: dict[str, dict[str, float]] = {"expert": {}}
    for rule in rules:
        crossed, gap = play(scenario, expert_policy(rule), held_out)
        rows["expert"][f"{rule:g}"] = accuracy(crossed, gap, rule)
    flag = (
        scenario.flag_gaps_px.index(rewired_input_px)
        if rewired_input_px in scenario.flag_gaps_px
        else None
    )
    policies: dict[str, tuple[Scenario, PolicyFactory]] = {
        f"expert{source_px:g}": (scenario, expert_policy(source_px)),
        "random": (scenario, random_policy(CALIBRATION_BLOCK, episodes, max_steps(scenario))),
    }
    if flag is not None:
        k = scenario.scene.observed_ado + FIRST_FLAG + flag
        policies[f"{FlagMode.PAPER}{rewired_input_px:g}"] = (
            scenario.with_flags(FlagMode.PAPER),
            threshold_policy(np.full(episodes, k), np.full(episodes, 0.5)),
        )
    for name, (sc, policy) in policies.items():
        crossed, gap = play(sc, policy, held_out)
        rows[name] = {f"{rule:g}": accuracy(crossed, gap, rule) for rule in rules}
    single = best_single_input(scenario, rules, search, held_out)
    return {
        "scenario": scenario.name,
        "rules_px": [float(r) for r in rules],
        "episodes": episodes,
        "search_episodes": search_episodes,
        "blocks": {"held_out": CALIBRATION_BLOCK, "search": SEARCH_BLOCK},
        "thresholds": [float(t) for t in THRESHOLDS],
        "rows": rows,
        "single_input": single,
        "checks": checks(rows, single, rules, source_px, rewired_input_px, Bounds()),
    }


def checks(rows, single, rules, source_px, rewired_px, bounds: Bounds) -> list[dict[str, object]]:
    """Each bound, its measured value and whether it is met."""
    widest = f"{max(rules):g}"
    wider = [f"{r:g}" for r in rules if r > rewired_px - 1e-9]
    out = []

    def check(what: str, value: float, limit: float, at_least: bool) -> None:
        ok = value >= limit if at_least else value <= limit
        sign = ">=" if at_least else "<="
        out.append({"check": what, "value": value, "bound": f"{sign} {limit:g}", "met": bool(ok)})

    for rule, acc in rows["expert"].items():
        check(f"expert {rule} under rule {rule}", acc, bounds.expert_min, True)
    for rule in wider:
        acc = rows[f"expert{source_px:g}"][rule]
        check(f"expert {source_px:g} under rule {rule}", acc, bounds.source_expert_max, False)
    for rule, acc in rows["random"].items():
        check(f"random under rule {rule}", acc, bounds.random_max, False)
    if f"{FlagMode.PAPER}{rewired_px:g}" in rows:
        acc = rows[f"{FlagMode.PAPER}{rewired_px:g}"][widest]
        check(
            f"paper: go iff the {rewired_px:g}-px input, rule {widest}",
            acc,
            bounds.rewired_max,
            False,
        )
    acc = single[FlagMode.PAPER][widest]["accuracy"]
    check(f"paper: best single-input policy, rule {widest}", acc, bounds.single_input_max, False)
    return out


def to_markdown(table: dict[str, object]) -> str:
    """The calibration as Markdown tables."""
    rules = [f"{r:g}" for r in table["rules_px"]]
    head = "| policy | " + " | ".join(f"rule {r} px" for r in rules) + " |\n"
    head += "|---|" + "---:|" * len(rules) + "\n"
    lines = [
        f"Calibration of scenario `{table['scenario']}`: {table['episodes']} held-out episodes "
        f"per cell (evaluation block {table['blocks']['held_out']}); single-input policies "
        f"chosen on {table['search_episodes']} episodes of block {table['blocks']['search']}.",
        "",
        head.rstrip("\n"),
    ]
    names = {"expert": "the rule's own expert"}
    for name, row in table["rows"].items():
        cells = " | ".join(f"{row[r]:.3f}" for r in rules)
        lines.append(f"| {names.get(name, name)} | {cells} |")
    for mode, by_rule in table["single_input"].items():
        cells = " | ".join(
            f"{c['accuracy']:.3f} ({c['input_name']} > {c['threshold']:g})"
            for c in (by_rule[r] for r in rules)
        )
        lines.append(f"| best single input, {mode} | {cells} |")
    lines += ["", "| check | value | bound | met |", "|---|---:|---|---|"]
    for c in table["checks"]:
        lines.append(
            f"| {c['check']} | {c['value']:.3f} | {c['bound']} | {'yes' if c['met'] else 'NO'} |"
        )
    return "\n".join(lines) + "\n"
