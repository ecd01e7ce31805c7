"""The argparse pieces every command shares, the grid's included: a parser whose errors are
one line with exit status 2, and the number types (one clear line for a bad value)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block) with exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _whole_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    value = _whole_number(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """A count that may be 0 (``--patience``)."""
    value = _whole_number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {value}")
    return value


def seed_below(limit: int) -> Callable[[str], int]:
    """The argparse type of a seed: a whole number in ``[0, limit)``."""

    def seed(text: str) -> int:
        value = _whole_number(text)
        if not 0 <= value < limit:
            raise argparse.ArgumentTypeError(f"expected a seed in [0, {limit - 1}], got {value}")
        return value

    return seed


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def checkout_dir(text: str) -> Path:
    """A folder holding a checkout of this project (its ``intersection_adapt`` package)."""
    path = Path(text)
    if not (path / "intersection_adapt" / "__init__.py").is_file():
        raise argparse.ArgumentTypeError(f"'{text}' is not a checkout of this project")
    return path
