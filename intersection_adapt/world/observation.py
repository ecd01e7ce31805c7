"""The observation's layout, its size and its table of flag modes: the one place both simulators
take them from.

An observation is, in ``[-1, 1]``: the ``observed_ado`` ado positions nearest the crossing
(``y`` / ``observation_range_m``, ascending; 1 where there is no car), then the ego features
(``EGO_FEATURES``: x, y, the distance left to the far side, in the crossing), then one
threshold input per ``flag_gaps_px`` gap, which says what the mode's row of ``FLAG_INPUTS``
says (none in ``none`` mode).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from intersection_adapt.config import Scenario
from intersection_adapt.vocab import FlagMode

#: Index of each ego feature after the ado positions.
EGO_X, EGO_Y, TO_FAR_SIDE, IN_CROSSING = range(4)
EGO_FEATURES = 4
#: Index of the first threshold input after the ado positions.
FIRST_FLAG = EGO_FEATURES

#: What a threshold input at gap G says, per mode.
FLAG_INPUTS: dict[FlagMode, str] = {
    FlagMode.ORACLE: "going now enters a gap of at least G px and the crossing fits",
    FlagMode.PAPER: "the cars either side of the ego's path are at least G px apart now",
    FlagMode.NONE: "(no threshold inputs)",
}


def flag_count(scenario: Scenario) -> int:
    """Threshold inputs in the observation: one per ``flag_gaps_px`` gap, none in ``none``."""
    return 0 if scenario.observation.flags == FlagMode.NONE else len(scenario.flag_gaps_px)


def size(scenario: Scenario) -> int:
    """Observation length: the ado cars, the ego features, the threshold inputs."""
    return scenario.scene.observed_ado + EGO_FEATURES + flag_count(scenario)


def ego_column(scenario: Scenario, feature: int) -> int:
    """The column of an ego feature (``EGO_X`` .. ``IN_CROSSING``)."""
    return scenario.scene.observed_ado + feature


def flag_column(scenario: Scenario, i: int) -> int:
    """The column of the ``i``-th threshold input (the gap ``flag_gaps_px[i]``)."""
    return scenario.scene.observed_ado + FIRST_FLAG + i


def write_flags(
    out: Any,
    scenario: Scenario,
    oracle: Callable[[], Callable[[float], Any]],
    gap_now_px: Callable[[], Any],
) -> None:
    """Write the mode's threshold inputs into ``out[..., column]`` (one scene or ``(n, size)``).

    Args:
        out: the observation(s), written in place.
        scenario: the scenario (its mode and gaps).
        oracle: makes the ``oracle`` input: called once, it returns ``gap -> open`` (so that the
            ego's prediction is made once for every gap).
        gap_now_px: the ``paper`` input's gap at the ego's path now [px].
    """
    mode = scenario.observation.flags
    if mode == FlagMode.NONE:
        return
    if mode == FlagMode.ORACLE:
        is_open = oracle()
        values = [is_open(g) for g in scenario.flag_gaps_px]
    else:
        now = gap_now_px()
        values = [now >= g for g in scenario.flag_gaps_px]
    for i, value in enumerate(values):
        out[..., flag_column(scenario, i)] = value
