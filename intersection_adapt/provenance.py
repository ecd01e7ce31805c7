"""Which commit a result came from, and refusing to combine results from different ones.

Every run record (``summary.json``, ``run.json``) carries ``commit`` (a SHA) and ``dirty``
(tracked files differed from it). Records written before this layout carried ``commit`` as
``SHA`` or ``SHA-dirty`` and no ``dirty`` key; a record with no commit reads as ``unknown``.
"""

from __future__ import annotations

import json
import subprocess
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def provenance() -> dict[str, Any]:
    """``{"commit": SHA or "unknown", "dirty": bool}`` of the checkout the code runs from.

    Dirty means tracked files differ from the commit; the shipped checkpoints and results are
    outputs, not code, and are ignored.
    """
    git = ["git", "-c", "safe.directory=*"]
    try:
        sha = subprocess.run(
            [*git, "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        changes = subprocess.run(
            [
                *git,
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                ".",
                ":!checkpoints",
                ":!results",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return {"commit": "unknown", "dirty": True}
    return {"commit": sha, "dirty": bool(changes)}


def of_record(record: dict[str, Any]) -> str:
    """A record's provenance as one label: ``SHA``, ``SHA-dirty`` or ``unknown``."""
    commit = str(record.get("commit") or "unknown")
    if record.get("dirty") and not commit.endswith("-dirty"):
        commit += "-dirty"
    return commit


def of_file(path: Path) -> str:
    """``of_record`` of a JSON record file (``unknown`` if it cannot be read)."""
    try:
        return of_record(json.loads(Path(path).read_text()))
    except (OSError, ValueError, AttributeError):
        return "unknown"


def is_clean(label: str) -> bool:
    return label != "unknown" and not label.endswith("-dirty")


def _short(label: str) -> str:
    sha, dirty = label.removesuffix("-dirty"), label.endswith("-dirty")
    return sha if sha == "unknown" else sha[:12] + ("-dirty" if dirty else "")


def mixture(labels: list[str]) -> str | None:
    """Why these provenance labels cannot be combined (several commits, a dirty tree or an
    unknown commit), or None if they all name one clean commit."""
    counts = Counter(labels)
    if len(counts) == 1 and is_clean(next(iter(counts))):
        return None
    parts = ", ".join(f"{_short(label)} x{n}" for label, n in counts.most_common())
    return f"results from {len(counts)} provenance(s): {parts}"
