"""A run's output folder: refuse to overwrite a finished run, write atomically, record settings."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from intersection_adapt.atomic import atomic_path, write_atomic
from intersection_adapt.errors import UsageError, writable_dir

FINISHED = "summary.json"


class RunDir:
    """One run's folder. A run is finished once ``summary.json`` exists."""

    def __init__(self, path: Path):
        self.path = Path(path)

    @property
    def finished(self) -> bool:
        return (self.path / FINISHED).is_file()

    def prepare(self, force: bool = False) -> None:
        """Create the folder; refuse a finished run unless ``force``.

        Raises:
            UsageError: the path is a file, cannot be written, or holds a finished run and
                ``force`` is off.
        """
        if self.path.exists() and not self.path.is_dir():
            raise UsageError(f"output {self.path} exists and is not a folder")
        if self.finished and not force:
            raise UsageError(
                f"{self.path} already holds a finished run (use --force to overwrite, or --out)"
            )
        writable_dir(self.path, "output folder")
        if force and self.finished:
            (self.path / FINISHED).unlink()

    def file(self, name: str) -> Path:
        return self.path / name

    def write(self, name: str, text: str) -> Path:
        path = self.path / name
        write_atomic(path, text)
        return path

    def write_json(self, name: str, data: Any) -> Path:
        return self.write(name, json.dumps(data, indent=2, default=str) + "\n")

    def read_json(self, name: str) -> Any:
        return json.loads((self.path / name).read_text())


def save_model(model, path: Path) -> Path:
    """Save an SB3 model to ``path`` (a ``.zip``) atomically."""
    with atomic_path(path) as tmp:
        model.save(tmp)
    return Path(path)
