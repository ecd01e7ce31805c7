"""Which commit a result came from, what made it, and refusing to combine results from
different commits.

``run_record`` is the header of every run record: the command as typed (``command_line``), the
resolved settings, the package versions and numeric code paths (``versions``) and the commit.

``pin_numeric_paths`` (run when the package is imported) fixes the instruction set of MKL's
kernels, of ATen's vectorised CPU kernels and of the compiled update's (OpenBLAS, numba), which
otherwise follow the host's CPU: the same
task, seed and commit gave other numbers on another host (docs/reliability.md).

Every run record (``summary.json``, ``run.json``) carries ``commit`` (a SHA) and ``dirty``
(tracked files differed from it). Records written before this layout carried ``commit`` as
``SHA`` or ``SHA-dirty`` and no ``dirty`` key; a record with no commit reads as ``unknown``.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
from collections import Counter
from importlib import metadata
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


#: the checkout when this process started its work (``remember_start``): the code it runs
_START: dict[str, Any] | None = None


def remember_start() -> None:
    """Note the checkout as this process starts its work, once: every command does through
    ``cli.run_cli``, and a study's worker as it starts a unit (``studies.executors``)."""
    global _START
    if _START is None:
        _START = _checkout()


def provenance() -> dict[str, Any]:
    """``{"commit": SHA or "unknown", "dirty": bool}`` of the code this process runs: the
    checkout when it started its work (``remember_start``; the checkout now if it never noted
    one).

    Dirty means tracked files differ from the commit (the shipped checkpoints and results are
    outputs, not code, and are ignored), then or now; a checkout that has moved to another
    commit since the process started is dirty too: a long run in a working tree whose HEAD
    moved ran code that is no one commit's.
    """
    now = _checkout()
    start = _START or now
    moved = start["commit"] != now["commit"]
    return {"commit": start["commit"], "dirty": start["dirty"] or now["dirty"] or moved}


def _checkout() -> dict[str, Any]:
    """``{"commit", "dirty"}`` of the repository as it is now."""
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


def command_line(module: str, argv: list[str] | None) -> str:
    """The command as a user types it: ``python -m MODULE ARGS`` (no interpreter path)."""
    args = sys.argv[1:] if argv is None else argv
    return shlex.join(["python", "-m", module, *args])


#: The numeric code paths every process of the package runs on, set as environment defaults
#: before the first tensor operation: MKL's conditional-numerical-reproducibility branch and
#: ATen's CPU capability, both AVX2, which every x86-64 host of this study has; and for the
#: ensemble's compiled update (``agents/kernel.py``) OpenBLAS's kernels (scipy's, which numba's
#: ``np.dot`` calls) and the CPU numba compiles for, Haswell's AVX2 both. A user's own value of
#: any of them wins.
NUMERIC_PATHS = {
    "MKL_CBWR": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NUMBA_CPU_NAME": "haswell",
}
#: the CPU flags a record names (the instruction sets MKL and ATen dispatch on)
ISA_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile")


def pin_numeric_paths() -> None:
    """Set ``NUMERIC_PATHS`` as environment defaults (read by MKL and ATen at first use)."""
    for key, value in NUMERIC_PATHS.items():
        os.environ.setdefault(key, value)


def cpu() -> str:
    """The host's CPU model and its ``ISA_FLAGS`` (Linux ``/proc/cpuinfo``; else the platform's
    processor string)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown"
    fields = dict(
        (k.strip(), v.strip()) for k, _, v in (line.partition(":") for line in text.splitlines())
    )
    flags = set(fields.get("flags", "").split())
    return f"{fields.get('model name', 'unknown')} ({' '.join(f for f in ISA_FLAGS if f in flags)})"


#: the packages whose versions shape the crossing's results (the grid names its own)
PACKAGES = ("highway-env", "gymnasium", "stable-baselines3", "torch", "numpy", "numba", "scipy")


def versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Versions of Python and ``packages`` (those that shape results), and the numeric code
    paths: each ``NUMERIC_PATHS`` variable as set, ATen's CPU capability in use (if torch is
    loaded: recording it never imports torch) and the host's CPU."""
    out = {"python": platform.python_version()}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    for key in NUMERIC_PATHS:
        out[key] = os.environ.get(key, "unset")
    torch = sys.modules.get("torch")  # a process that never loaded torch ran none of its kernels
    out["torch cpu capability"] = (
        "not loaded" if torch is None else torch.backends.cpu.get_cpu_capability()
    )
    out["cpu"] = cpu()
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
