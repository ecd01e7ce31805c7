"""The observation's layout, its size and its table of flag modes: the one place both simulators
take them from.

An observation is, in ``[-1, 1]``: the ``observed_ado`` ado positions nearest the crossing
(``y`` / ``observation_range_m``, ascending; 1 where there is no car), then the ego features
(``EGO_FEATURES``: x, y, the distance left to the far side, in the crossing), then one
threshold input per ``flag_gaps_px`` gap, which says what the mode's row of ``FLAG_INPUTS``
says (none in ``none`` mode). The ``gaps`` mode gives, instead of any rule's threshold, the gap
sizes (``gap_inputs``): the ``observed_ado - 1`` headways between adjacent observed cars (half
the difference of their positions), the gap at the ego's path now (over ``2 *
observation_range_m``, 1 where a side has no car) and the positions of the two cars either side
of the path (the nearest one past it, 1 if none; the next one to arrive, -1 if none). Both
simulators compute them from the same columns by ``write_flags``, in float32.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from typing import Any

import numpy as np

from intersection_adapt.config import SCENARIO_DIR, Scenario
from intersection_adapt.errors import ScenarioError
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
    FlagMode.GAPS: "(no threshold inputs: the gap sizes, for every rule alike)",
}


def gap_inputs(scenario: Scenario) -> int:
    """The ``gaps`` mode's inputs: adjacent headways, the gap at the path, the cars either side."""
    return scenario.scene.observed_ado - 1 + 1 + 2


def flag_count(scenario: Scenario) -> int:
    """Inputs after the ego features: one per ``flag_gaps_px`` gap, none in ``none``, the gap
    sizes in ``gaps`` (``gap_inputs``)."""
    mode = scenario.observation.flags
    if mode == FlagMode.GAPS:
        return gap_inputs(scenario)
    return 0 if mode == FlagMode.NONE else len(scenario.flag_gaps_px)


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
    if mode == FlagMode.GAPS:
        _write_gaps(out, scenario, gap_now_px())
        return
    if mode == FlagMode.ORACLE:
        is_open = oracle()
        values = [is_open(g) for g in scenario.flag_gaps_px]
    else:
        now = gap_now_px()
        values = [now >= g for g in scenario.flag_gaps_px]
    for i, value in enumerate(values):
        out[..., flag_column(scenario, i)] = value


def _write_gaps(out: Any, scenario: Scenario, gap_now_px: Any) -> None:
    """The ``gaps`` inputs of ``out`` (one scene or ``(n, size)``) from its position columns."""
    scene = scenario.scene
    k = scene.observed_ado
    pos = np.asarray(out[..., :k], dtype=np.float32)  # ascending, 1 where no car
    first = flag_column(scenario, 0)
    out[..., first : first + k - 1] = (pos[..., 1:] - pos[..., :-1]) / np.float32(2.0)
    span = np.float32(2.0 * scene.observation_range_m * scene.px_per_m)
    now = np.asarray(gap_now_px, dtype=np.float64)
    out[..., first + k - 1] = np.minimum(np.where(np.isfinite(now), now, span) / span, 1.0)
    present = pos < np.float32(1.0)
    past = np.where(present & (pos >= 0), pos, np.float32(1.0)).min(axis=-1)
    coming = np.where(present & (pos < 0), pos, np.float32(-1.0)).max(axis=-1)
    out[..., first + k] = past
    out[..., first + k + 1] = coming


#: the smallest scale of a standardised input: a near-constant input is magnified at most 20x
MIN_SCALE = 0.05


def stats_of(states: np.ndarray) -> dict[str, list[float]]:
    """The offset (mean) and scale (deviation, at least ``MIN_SCALE``) of every input over
    ``states`` ``(n, size)``: one mode's entry of a ``standardise`` file."""
    x = np.asarray(states, dtype=np.float64)
    scale = np.maximum(x.std(axis=0), MIN_SCALE)
    return {"offset": x.mean(axis=0).tolist(), "scale": scale.tolist()}


@functools.lru_cache(maxsize=64)
def _stats(name: str, mode: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    path = f"scenarios/{name}"  # as messages name it
    try:
        entry = json.loads((SCENARIO_DIR / name).read_text())[mode]
        offset = np.asarray(entry["offset"], dtype=np.float32)
        scale = np.asarray(entry["scale"], dtype=np.float32)
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ScenarioError(f"{path}: no input statistics for mode {mode} ({err})") from None
    if offset.shape != (n,) or scale.shape != (n,) or not (scale > 0).all():
        raise ScenarioError(f"{path}: mode {mode} needs {n} offsets and {n} positive scales")
    return offset, scale


def input_stats(scenario: Scenario) -> tuple[np.ndarray, np.ndarray] | None:
    """The scenario's fixed offset and scale per input ``(size,)`` float32 (None: raw inputs).

    Raises:
        ScenarioError: the file lacks the mode, or its lengths are not the observation's.
    """
    name = scenario.observation.standardise
    if not name:
        return None
    return _stats(name, str(scenario.observation.flags), size(scenario))


def standardise(out: np.ndarray, scenario: Scenario) -> np.ndarray:
    """``out`` (float32, one scene or ``(n, size)``) as the model sees it: ``(x - offset) /
    scale`` with the scenario's statistics, or unchanged."""
    stats = input_stats(scenario)
    if stats is None:
        return out
    offset, scale = stats
    return ((out - offset) / scale).astype(np.float32)


def bounds(scenario: Scenario) -> tuple[float, float]:
    """The observation space's bounds: ``[-1, 1]``, or unbounded once standardised."""
    return (-1.0, 1.0) if not scenario.observation.standardise else (-np.inf, np.inf)
