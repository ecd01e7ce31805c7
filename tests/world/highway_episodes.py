"""Recorded highway-env episodes, the reference the batched simulator's fast tests replay.

Every case plays whole episodes of the highway-env scene (``world/env.make_env``) and keeps, per
scene and step, the action taken, what the scene returned (observation, unscaled reward,
termination, outcome, gap, rejected gaps, waiting time) and what each expert of the case would
have done. ``tests/world/test_batched.py`` replays the actions on ``BatchedCrossing`` and
requires the same at every step, in milliseconds and with no highway-env in the loop, so that a
mutation run can afford it; its ``whole`` test plays every case again on highway-env and
requires this file, so the file cannot drift from the scene it stands for. Re-record after a
change of the scene with ``python -m tests.world.highway_episodes``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from intersection_adapt.config import Scenario, load_scenario
from intersection_adapt.vocab import FlagMode
from intersection_adapt.world.batched import OUTCOMES
from intersection_adapt.world.env import make_env
from intersection_adapt.world.expert import GapExpert

FILE = Path(__file__).with_name("highway_episodes.npz")
POLICIES = ("expert", "random", "go", "stop")  # safe crossings, mixed, collisions, frozen
PATIENCE_RULES = (80.0, 120.0, 160.0)
#: the modes of every policy and rule case (the paper's and ours); ``gaps`` has cases of its own
MODES = [FlagMode.ORACLE, FlagMode.PAPER, FlagMode.NONE]


@dataclasses.dataclass(frozen=True)
class Case:
    """One recorded set of episodes: ``seeds`` scenes of ``scenario`` (a name) under ``gap``,
    played by ``policy``; ``patience`` is the rule's ``patience_gaps`` (None: the scenario's).
    The inputs are compared as built (a scenario's ``standardise`` is set aside)."""

    scenario: str
    gap: float
    flags: FlagMode
    policy: str
    seeds: tuple[int, ...]
    patience: int | None = None

    @property
    def name(self) -> str:
        k = "" if self.patience is None else f"-k{self.patience}"
        return f"{self.scenario}-{self.gap:g}-{self.flags}-{self.policy}{k}"

    @property
    def expert_gaps(self) -> tuple[float, ...]:
        """The experts whose actions are kept at every step (px)."""
        return (160.0, self.gap, 80.0) if self.policy == "patience" else (self.gap,)

    def build(self) -> Scenario:
        raw = load_scenario(self.scenario).with_raw_inputs()
        base = raw.with_gap(self.gap).with_flags(self.flags)
        if self.patience is None:
            return base
        return dataclasses.replace(
            base, rule=dataclasses.replace(base.rule, patience_gaps=self.patience)
        )


def cases() -> list[Case]:
    """The episodes the batched simulator must reproduce: every policy, rule and mode of the
    original scene; the family's mixed headways; patience as a Latin square of k x rule x mode
    (every pair of the three appears, in 9 cases)."""
    out = [
        Case("smoke" if policy == "stop" else "gap80", gap, flags, policy, tuple(range(8)))
        for policy in POLICIES
        for gap in (80.0, 100.0, 120.0)
        for flags in MODES
    ]
    out += [
        Case("family", gap, flags, "expert", tuple(range(4)))
        for gap in (100.0, 160.0)
        for flags in MODES
    ]
    out += [
        Case("family", rule, MODES[(k + j) % len(MODES)], "patience", tuple(range(6)), k)
        for k in (1, 2, 3)
        for j, rule in enumerate(PATIENCE_RULES)
    ]
    out += [  # the gap sizes: every policy on the original scene, the family's expert
        Case(
            "smoke" if policy == "stop" else "gap80", 120.0, FlagMode.GAPS, policy, tuple(range(8))
        )
        for policy in POLICIES
    ]
    out += [Case("family", 160.0, FlagMode.GAPS, "expert", tuple(range(4)))]
    return out


def _actions(case: Case, experts: np.ndarray, rejected: np.ndarray, rng) -> np.ndarray:
    """The case's actions for every scene, from the experts' ``(n, len(expert_gaps))`` actions.

    ``patience``: scene 0 the 160-px expert (over-cautious under laxer rules), 1 the rule's own
    expert, 2 the 80-px expert, and scene 2 + m (m = 1, 2, ...) the rule's expert once it has let
    m acceptable gaps pass.
    """
    n = len(experts)
    if case.policy == "expert":
        return experts[:, 0].copy()
    if case.policy == "random":
        return (rng.random(n) < 0.15).astype(np.int64)
    if case.policy in ("go", "stop"):
        return np.full(n, 1 if case.policy == "go" else 0)
    actions = experts[:, 1].copy()
    actions[:3] = experts[np.arange(3), np.arange(3)]
    m = np.arange(n) - 2
    actions[(m > 0) & (rejected < m)] = 0
    return actions


def record(case: Case, max_steps: int = 400) -> dict[str, np.ndarray]:
    """Play the case on highway-env. Arrays over (scene, step), padded after the end: ``actions``
    (-1), ``experts`` (scene, step, expert; -1), ``obs`` (scene, step + 1, 16; NaN),
    ``reward``, ``gap_px`` (NaN before the ego enters the lane), ``wait_s`` (NaN), ``terminated``
    (False), ``outcome`` (index into ``OUTCOMES``; -1) and ``rejected_gaps`` (-1)."""
    scenario = case.build()
    envs = [make_env(scenario) for _ in case.seeds]
    first = [env.reset(seed=seed)[0] for env, seed in zip(envs, case.seeds, strict=True)]
    n, rng = len(envs), np.random.default_rng(7)
    steps: list[dict[str, np.ndarray]] = []
    done, rejected = np.zeros(n, bool), np.zeros(n, np.int64)
    while not done.all():
        if len(steps) == max_steps:
            raise RuntimeError(f"{case.name}: an episode ran past {max_steps} steps")
        experts = np.full((n, len(case.expert_gaps)), -1, np.int64)
        for i in np.flatnonzero(~done):
            experts[i] = [GapExpert(g).act(envs[i]) for g in case.expert_gaps]
        actions = _actions(case, experts, rejected, rng)
        row = blank(n, len(case.expert_gaps), len(first[0]))
        for i in np.flatnonzero(~done):
            obs, _, terminated, _, info = envs[i].step(int(actions[i]))
            row["actions"][i], row["experts"][i], row["obs"][i] = actions[i], experts[i], obs
            row["reward"][i], row["terminated"][i] = info["reward_unscaled"], terminated
            row["outcome"][i] = OUTCOMES.index(info["outcome"])
            row["gap_px"][i] = np.nan if info["gap_px"] is None else info["gap_px"]
            row["rejected_gaps"][i] = rejected[i] = info["rejected_gaps"]
            row["wait_s"][i] = info["wait_s"]
            done[i] = terminated
        steps.append(row)
    out = {key: np.stack([r[key] for r in steps], axis=1) for key in steps[0]}
    out["obs"] = np.concatenate([np.array(first)[:, None], out["obs"]], axis=1)
    return out


def blank(n: int, experts: int, obs: int) -> dict[str, np.ndarray]:
    """One step's padded arrays for ``n`` scenes (the padding of ``record``)."""
    return {
        "actions": np.full(n, -1, np.int64),
        "experts": np.full((n, experts), -1, np.int64),
        "obs": np.full((n, obs), np.nan),
        "reward": np.full(n, np.nan),
        "terminated": np.zeros(n, bool),
        "outcome": np.full(n, -1, np.int64),
        "gap_px": np.full(n, np.nan),
        "rejected_gaps": np.full(n, -1, np.int64),
        "wait_s": np.full(n, np.nan),
    }


def load() -> dict[str, dict[str, np.ndarray]]:
    """The recorded cases by name, each as ``record`` returned it."""
    with np.load(FILE) as data:
        out: dict[str, dict[str, np.ndarray]] = {}
        for key in data.files:
            name, field = key.split("/")
            out.setdefault(name, {})[field] = data[key]
    return out


def main(missing_only: bool = False) -> None:
    """Record every case into ``FILE`` (``--missing``: only the cases it lacks, the others
    kept as stored)."""
    kept = {}
    if missing_only and FILE.is_file():
        with np.load(FILE) as data:
            kept = {k: data[k] for k in data.files}
    names = {k.split("/")[0] for k in kept}
    fresh = {
        f"{c.name}/{k}": v for c in cases() if c.name not in names for k, v in record(c).items()
    }
    arrays = kept | fresh
    np.savez_compressed(FILE, **arrays)
    print(f"{len(cases())} cases, {FILE.stat().st_size / 1e6:.1f} MB: {FILE.name}")


if __name__ == "__main__":
    import sys

    main(missing_only="--missing" in sys.argv[1:])
