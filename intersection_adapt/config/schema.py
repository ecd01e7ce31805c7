"""The scenario: one frozen dataclass of the world's, the learners' and the studies' tables
(``world.py``, ``learners.py``, ``studies.py``), with units in names, and how a scenario is
loaded by name or path.

A scenario is a TOML file in ``scenarios/``, read by ``config.loader`` and merged *deeply* over
these defaults (a nested table replaces only the keys it names); ``extends = "NAME"`` merges
the file over another scenario first (beside the file, else a shipped one). Each field
declares its checks (``checked``); cross-field checks stay in ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intersection_adapt.config import learners, studies, world
from intersection_adapt.config.fields import (
    SCENARIO_DIR,
    Checked,
    folder_name,
    valid_gap,
)
from intersection_adapt.config.loader import (
    build,
    checked,
    each,
    read,
    shown,
)
from intersection_adapt.errors import ScenarioError
from intersection_adapt.vocab import Backend, FlagMode


@dataclass(frozen=True)
class Scenario(Checked):
    """Everything one run needs to know about its world and rule."""

    name: str = "default"
    description: str = ""
    scene: world.SceneConfig = field(default_factory=world.SceneConfig)
    rule: world.RuleConfig = field(default_factory=world.RuleConfig)
    rewards: world.RewardConfig = field(default_factory=world.RewardConfig)
    expert: world.ExpertConfig = field(default_factory=world.ExpertConfig)
    render: world.RenderConfig = field(default_factory=world.RenderConfig)
    evaluation: learners.EvalConfig = field(default_factory=learners.EvalConfig)
    dqn: learners.DQNConfig = field(default_factory=learners.DQNConfig)
    train: learners.TrainConfig = field(default_factory=learners.TrainConfig)
    bc: learners.BCConfig = field(default_factory=learners.BCConfig)
    adapt: learners.AdaptConfig = field(default_factory=learners.AdaptConfig)
    monte_carlo_q: studies.MonteCarloQConfig = field(default_factory=studies.MonteCarloQConfig)
    transfer_study: studies.TransferStudyConfig = field(default_factory=studies.TransferStudyConfig)
    base_study: studies.BaseStudyConfig = field(default_factory=studies.BaseStudyConfig)
    power_study: studies.PowerStudyConfig = field(default_factory=studies.PowerStudyConfig)
    intervention_study: studies.InterventionStudyConfig = field(
        default_factory=studies.InterventionStudyConfig
    )
    dose_study: studies.DoseStudyConfig = field(default_factory=studies.DoseStudyConfig)
    learnability_study: studies.LearnabilityStudyConfig = field(
        default_factory=studies.LearnabilityStudyConfig
    )
    sim: world.SimConfig = field(default_factory=world.SimConfig)
    observation: world.ObservationConfig = field(default_factory=world.ObservationConfig)
    # the observation's "gap of at least" flags
    flag_gaps_px: tuple[float, ...] = checked((80.0, 120.0), each(valid_gap))
    # the shipped bases of this world: checkpoints/<bases_folder>/
    bases_folder: str = checked("", folder_name)

    def check(self) -> None:
        n, d = self.sim.n_envs, self.dqn
        if self.sim.backend == Backend.BATCHED and (n * d.gradient_steps) % d.train_freq:
            raise ValueError(
                f"sim.n_envs ({n}) x dqn.gradient_steps ({d.gradient_steps}) must be a multiple "
                f"of dqn.train_freq ({d.train_freq}) to keep the gradient steps per transition"
            )

    def with_gap(self, gap_px: float) -> Scenario:
        """The same scenario under another gap rule.

        Raises:
            ScenarioError: ``gap_px`` is not positive, or wider than any gap the ado stream
                spawns (``scene.largest_gap_px``), so that no crossing could succeed.
        """
        check_gap(self, gap_px)
        return dataclasses.replace(self, rule=dataclasses.replace(self.rule, gap_px=float(gap_px)))

    def with_patience(self, patience_gaps: int) -> Scenario:
        """The same scenario with another patience (``world.RuleConfig.patience_gaps``; 0: off).

        Raises:
            ScenarioError: not an integer >= 0.
        """
        if isinstance(patience_gaps, bool) or not isinstance(patience_gaps, int):
            raise ScenarioError(f"patience_gaps must be an integer >= 0, not {patience_gaps!r}")
        try:
            rule = dataclasses.replace(self.rule, patience_gaps=patience_gaps)
        except ValueError as err:
            raise ScenarioError(str(err)) from None
        return dataclasses.replace(self, rule=rule)

    def with_raw_inputs(self) -> Scenario:
        """The same scenario with the observation as built, not standardised (the world's
        references read raw inputs: the calibration's observation expert, the ceiling)."""
        observation = dataclasses.replace(self.observation, standardise="")
        return dataclasses.replace(self, observation=observation)

    def with_flags(self, mode: str | None) -> Scenario:
        """The same scenario with another observation mode (None: unchanged).

        Raises:
            ScenarioError: an unknown mode.
        """
        if mode is None:
            return self
        try:
            observation = dataclasses.replace(self.observation, flags=FlagMode(mode))
            return dataclasses.replace(self, observation=observation)
        except ValueError as err:
            raise ScenarioError(str(err)) from None

    def with_sim(self, backend: str | None) -> Scenario:
        """The same scenario on another simulator (``batched`` or ``highway``; None: unchanged).

        Raises:
            ScenarioError: an unknown backend, or scenes that break the gradient-step ratio.
        """
        if backend is None:
            return self
        try:
            return dataclasses.replace(self, sim=dataclasses.replace(self.sim, backend=backend))
        except ValueError as err:
            raise ScenarioError(str(err)) from None


def check_gap(scenario: Scenario, gap_px: float, what: str = "gap") -> float:
    """``gap_px`` if a rule (or an expert) at this threshold can be met in ``scenario``.

    Raises:
        ScenarioError: not a positive finite number, or above ``scene.largest_gap_px``.
    """
    gap = float(gap_px)
    if not (math.isfinite(gap) and gap > 0):
        raise ScenarioError(f"the {what} must be a positive number of pixels, not {gap_px!r}")
    largest = scenario.scene.largest_gap_px
    if gap > largest:
        raise ScenarioError(
            f"the {what} of {gap:g} px is wider than any gap scenario '{scenario.name}' spawns: "
            f"the largest reachable gap is {largest:g} px (largest headway "
            f"{scenario.scene.largest_headway_m:g} m x {scenario.scene.px_per_m:g} px/m)"
        )
    return gap


def scenario_path(name_or_path: str | Path) -> Path:
    """``scenarios/NAME.toml`` for a bare name, else the path as given."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text:
        return Path(text)
    return SCENARIO_DIR / f"{text}.toml"


def _parents(name: str, child: Path) -> list[Path]:
    """Where ``extends = NAME`` is looked for: a path as given; else beside the child, then
    among the shipped scenarios (so a user's file anywhere can extend ``family``)."""
    if "/" in name or name.endswith(".toml"):
        return [scenario_path(name)]
    return [child.parent / f"{name}.toml", SCENARIO_DIR / f"{name}.toml"]


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (``"gap80"``) or path.

    Raises:
        ScenarioError: the file is missing, not TOML, or has an unknown key or a wrong type.
    """
    path = scenario_path(name_or_path)
    data = read(path, _parents)
    data.setdefault("name", path.stem)
    return build(Scenario, data, shown(path))


def as_dict(obj: Any) -> dict[str, Any]:
    """A dataclass (scenario, config) as plain data, for run records."""
    return dataclasses.asdict(obj)
