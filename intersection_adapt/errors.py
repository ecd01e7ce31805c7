"""The package's error types, and the checks of input that raise them.

``UsageError`` and ``ScenarioError`` are bad input: a command prints them as one line and exits
with status 2 (``intersection_adapt.cli.run_cli``), before any work starts. Every layer raises
them; only the commands catch them.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import tempfile
from pathlib import Path
from typing import Any


class UsageError(Exception):
    """Bad input: printed as one line, exit status 2."""


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the problem."""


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


def replaced(obj: Any, **changes: Any) -> Any:
    """``dataclasses.replace`` of a config, its checks failing as bad input (``UsageError``)."""
    try:
        return dataclasses.replace(obj, **changes)
    except ValueError as err:
        raise UsageError(str(err)) from None


def require_module(name: str, message: str) -> None:
    """Raise ``UsageError(message)`` unless ``name`` can be imported."""
    if importlib.util.find_spec(name) is None:
        raise UsageError(message)


def tensorboard_dir(path: Path | None) -> Path | None:
    """Check a ``--tensorboard`` folder: the package is installed and the folder writable."""
    if path is None:
        return None
    require_module(
        "tensorboard", "--tensorboard needs the [tensorboard] extra (pip install tensorboard)"
    )
    return writable_dir(path, "--tensorboard folder")
