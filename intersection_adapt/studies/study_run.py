"""A study as the command asked for it (``StudyRun``: its design, seeds, folder, scenarios and
executor), the designs and executors it may name, and the scenarios each design runs by
default."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from intersection_adapt.config import load_scenario
from intersection_adapt.studies.tasks import (
    Task,
)
from intersection_adapt.vocab import Backend, FlagMode

Phases = list[list[Task]]


class Design(StrEnum):
    REPRODUCTION = "reproduction"
    TRANSFER = "transfer"
    DOSE = "dose"
    BASES = "bases"
    PILOT = "pilot"
    POWER = "power"
    INTERVENTIONS = "interventions"
    LEARNABILITY = "learnability"


class Executor(StrEnum):
    LOCAL = "local"  # a process pool on this machine
    RAY = "ray"  # Ray tasks (a local cluster, or one joined by ``address``)


#: The scenario each design reads when none is given.
DEFAULT_SCENARIOS = {
    Design.REPRODUCTION: "gap80",
    Design.TRANSFER: "family",
    Design.DOSE: "family-dose",
    Design.BASES: "family",
    Design.PILOT: "family",
    Design.POWER: "family",
    Design.INTERVENTIONS: "family-interventions",
    Design.LEARNABILITY: "family-learn",
}


@dataclass(frozen=True)
class StudyRun:
    """A whole study: its seeds, folder, scenarios, executor and ensemble size."""

    seeds: list[int]
    out: Path
    scenario: str = "gap80"
    target_scenario: str = "gap120"
    executor: Executor = Executor.LOCAL
    workers: int = 1
    address: str | None = None
    command: str = ""
    sim: Backend | None = None
    flags: FlagMode | None = None
    design: Design = Design.REPRODUCTION
    ensemble: int | None = None  # members per ensemble (None: the scenario's sim.ensemble_size)

    def ensemble_size(self) -> int:
        """Members per ensemble: the study's, or its scenario's ``[sim] ensemble_size``."""
        if self.ensemble is not None:
            return self.ensemble
        return load_scenario(self.scenario).sim.ensemble_size

    def common(self) -> dict[str, object]:
        """The fields every task of this study shares, but its folder."""
        return {
            "scenario": self.scenario,
            "command": self.command,
            "sim": self.sim,
            "flags": self.flags,
        }
