"""Shared command-line plumbing: argument types, one-line errors, atomic writes, run records.

Exit statuses: 0 done; 2 bad input (a flag, a scenario value, a checkpoint, an output path),
found before any work starts; 1 an OS error while working (disk full, a folder removed under
the run), after which nothing is left half-written; 130 interrupted (resumable where the
command says so). Every error is one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import tempfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from intersection_adapt.config import ScenarioError
from intersection_adapt.provenance import provenance
from intersection_adapt.seeds import MAX_SEED, SEEDS_PER_BLOCK


class UsageError(Exception):
    """Bad input: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block) with exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {value}")
    return value


def seed_int(text: str) -> int:
    """A run seed: a whole number in ``[0, MAX_SEED)`` (``intersection_adapt.seeds``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 0 <= value < MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed in [0, {MAX_SEED - 1}], got {value}")
    return value


def block_episodes(text: str) -> int:
    """A number of evaluation episodes: ``1..10_000`` (one evaluation block)."""
    value = positive_int(text)
    if value > SEEDS_PER_BLOCK:
        raise argparse.ArgumentTypeError(
            f"expected at most {SEEDS_PER_BLOCK} episodes (one evaluation block), got {value}"
        )
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def run_cli(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """Run a ``main`` so that bad input is one line on stderr and exit status 2."""
    prog = Path(sys.argv[0]).stem if argv is None else "command"
    try:
        return main(argv)
    except (UsageError, ScenarioError) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except OSError as err:  # at write time: disk full, permissions, a path that went away
        where = f" ({err.filename})" if err.filename else ""
        print(f"{prog}: error: {err.strerror or err}{where}", file=sys.stderr)
        return 1


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write a file through a temporary sibling and a rename: never half-written, and the
    temporary file is removed if the write fails."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def writable_dir(path: Path, what: str = "output folder") -> Path:
    """Create ``path`` (and its parents) if needed and check a file can be written in it.

    Raises:
        UsageError: it cannot be created, is not a folder, or is not writable.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{what} {path} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as err:
        raise UsageError(f"{what} {path} cannot be used ({err.strerror or err})") from None
    return path


def command_line(module: str, argv: list[str] | None) -> str:
    """The command as a user types it: ``python -m MODULE ARGS`` (no interpreter path)."""
    args = sys.argv[1:] if argv is None else argv
    return shlex.join(["python", "-m", module, *args])


def versions() -> dict[str, str]:
    """Versions of Python and the packages that shape results."""
    out = {"python": platform.python_version()}
    for pkg in ("highway-env", "gymnasium", "stable-baselines3", "torch", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def run_record(command: str, settings: dict[str, Any], **extra: Any) -> str:
    """JSON text of a run's command (as typed), resolved settings, versions and provenance."""
    record = {
        "command": command,
        "settings": settings,
        "versions": versions(),
        **provenance(),
        **extra,
    }
    return json.dumps(record, indent=2, default=str) + "\n"
