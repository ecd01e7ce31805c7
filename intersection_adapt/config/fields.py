"""The field checks every settings table shares, and ``Checked``, the base of every table:
it runs the declared checks, then the table's own cross-field ``check``."""

from __future__ import annotations

import functools
import json
import math
import re
from typing import Any

from intersection_adapt import seeds
from intersection_adapt.config.loader import (
    run_checks,
)
from intersection_adapt.provenance import ROOT
from intersection_adapt.vocab import parse_regime

SCENARIO_DIR = ROOT / "scenarios"


def _stats_file(name: str, value: Any) -> None:
    """An input-statistics file under ``scenarios/`` (or empty)."""
    if not isinstance(value, str):
        raise ValueError(f"{name} must be a file name under scenarios/, not {value!r}")
    if value and not (SCENARIO_DIR / value).is_file():
        raise ValueError(f"{name}: no file scenarios/{value}")


@functools.lru_cache(maxsize=16)
def stats_modes(value: str) -> tuple[str, ...]:
    """The observation modes an input-statistics file under ``scenarios/`` holds: its entries
    with an ``offset`` (none: the file is not a JSON object)."""
    try:
        data = json.loads((SCENARIO_DIR / value).read_text())
    except (OSError, ValueError):
        return ()
    if not isinstance(data, dict):
        return ()
    return tuple(sorted(k for k, v in data.items() if isinstance(v, dict) and "offset" in v))


def valid_regime(name: str, value: Any) -> None:
    """A behaviour regime name (``policy+expert``)."""
    parse_regime(value)


def valid_seed(name: str, value: Any) -> None:
    """A seed or block index in the seed layout (``intersection_adapt.seeds``)."""
    seeds.check_seed(value, f"'{name}'")


def block_size(name: str, value: Any) -> None:
    """A number of episodes that fits one evaluation block."""
    if not 1 <= value <= seeds.SEEDS_PER_BLOCK:
        raise ValueError(f"'{name}' must be in [1, {seeds.SEEDS_PER_BLOCK}], not {value}")


def valid_offset(name: str, value: Any) -> None:
    """Evaluation seeds start here: every block's seeds (``seeds.eval_interval``) stay below
    every training stream's (``seeds.stream_interval``)."""
    lowest_stream = min(seeds.stream_interval(s)[0] for s in seeds.STREAMS)
    low, high = 0, lowest_stream - seeds.eval_interval(0)[1]
    if not low <= value <= high:
        raise ValueError(
            f"'{name}' must be in [{low}, {high}] (below every training stream), not {value}"
        )


def valid_gap(name: str, value: Any) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"'{name}' must be positive numbers of pixels, not {value!r}")


def folder_name(name: str, value: Any) -> None:
    if value and not re.fullmatch(r"[A-Za-z0-9_-]+", value):
        raise ValueError(
            f"'{name}' must be a folder name of letters, digits, '-' and '_', not {value!r}"
        )


class Checked:
    """Runs the declared field checks, then the class's own cross-field ``check``."""

    def __post_init__(self) -> None:
        run_checks(self)
        self.check()

    def check(self) -> None:
        """Cross-field checks (none by default)."""
