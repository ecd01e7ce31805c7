"""Scenario files -> frozen dataclasses: the one path by which settings enter the study.

``loader`` is the generic part (TOML, ``extends``, deep merge, types, the field checks);
``fields`` the checks the tables share; ``world``, ``learners`` and ``studies`` the tables by
concern; ``schema`` the one frozen ``Scenario`` that holds them. Import any from here.
"""

from intersection_adapt.config.fields import SCENARIO_DIR
from intersection_adapt.config.learners import (
    AdaptConfig,
    BCConfig,
    DQNConfig,
    EvalConfig,
    TrainConfig,
)
from intersection_adapt.config.loader import deep_merge
from intersection_adapt.config.schema import (
    Scenario,
    as_dict,
    check_gap,
    load_scenario,
    scenario_path,
)
from intersection_adapt.config.studies import (
    BaseStudyConfig,
    DoseStudyConfig,
    InterventionStudyConfig,
    LearnabilityStudyConfig,
    MonteCarloQConfig,
    PowerStudyConfig,
    TransferStudyConfig,
    direction,
)
from intersection_adapt.config.world import (
    ExpertConfig,
    ObservationConfig,
    RenderConfig,
    RewardConfig,
    RuleConfig,
    SceneConfig,
    SimConfig,
)
from intersection_adapt.errors import ScenarioError

__all__ = [
    "SCENARIO_DIR",
    "AdaptConfig",
    "BCConfig",
    "BaseStudyConfig",
    "DQNConfig",
    "DoseStudyConfig",
    "EvalConfig",
    "ExpertConfig",
    "InterventionStudyConfig",
    "LearnabilityStudyConfig",
    "MonteCarloQConfig",
    "ObservationConfig",
    "PowerStudyConfig",
    "RenderConfig",
    "RewardConfig",
    "RuleConfig",
    "Scenario",
    "ScenarioError",
    "SceneConfig",
    "SimConfig",
    "TrainConfig",
    "TransferStudyConfig",
    "as_dict",
    "check_gap",
    "deep_merge",
    "direction",
    "load_scenario",
    "scenario_path",
]
