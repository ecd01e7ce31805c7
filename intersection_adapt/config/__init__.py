"""Scenario files -> frozen dataclasses: the one path by which settings enter the study.

``loader`` is the generic part (TOML, ``extends``, deep merge, types, the field checks);
``schema`` is the study's settings. Import either from here.
"""

from intersection_adapt.config.loader import deep_merge
from intersection_adapt.config.schema import (
    SCENARIO_DIR,
    AdaptConfig,
    BaseStudyConfig,
    BCConfig,
    DoseStudyConfig,
    DQNConfig,
    EvalConfig,
    ExpertConfig,
    InterventionStudyConfig,
    LearnabilityStudyConfig,
    ObservationConfig,
    PowerStudyConfig,
    RenderConfig,
    RewardConfig,
    RuleConfig,
    Scenario,
    SceneConfig,
    SimConfig,
    StudyConfig,
    TrainConfig,
    TransferStudyConfig,
    as_dict,
    check_gap,
    direction,
    load_scenario,
    scenario_path,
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
    "ObservationConfig",
    "PowerStudyConfig",
    "RenderConfig",
    "RewardConfig",
    "RuleConfig",
    "Scenario",
    "ScenarioError",
    "SceneConfig",
    "SimConfig",
    "StudyConfig",
    "TrainConfig",
    "TransferStudyConfig",
    "as_dict",
    "check_gap",
    "deep_merge",
    "direction",
    "load_scenario",
    "scenario_path",
]
