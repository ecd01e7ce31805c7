"""The dose studies' results read from their folders: the grid's bases and runs, the crossing's Q
errors and costs per direction, the Q-error measures each cell reads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from intersection_adapt.records.summaries import read_record


def load_grid_dose(folder) -> dict[str, dict[str, np.ndarray]]:
    """``python -m grid --dose``'s folder as arrays per retraining regime: ``kind``, ``mse_q``,
    ``mse_star`` per base and ``cost`` (mean episodes to settle, never-settled runs counted as
    the whole budget) and ``auc`` (mean) over the base's retraining seeds."""
    import csv

    folder = Path(folder)
    with open(folder / "bases.csv") as f:
        bases = list(csv.DictReader(f))
    with open(folder / "runs.csv") as f:
        runs = list(csv.DictReader(f))
    by_cell: dict[tuple[str, str], list[dict[str, str]]] = {}
    for r in runs:
        by_cell.setdefault((r["regime"], r["base"]), []).append(r)
    out: dict[str, dict[str, np.ndarray]] = {}
    for regime in dict.fromkeys(r["regime"] for r in runs):
        mine = [by_cell[(regime, b["base"])] for b in bases]
        cost = [np.mean([float(r["epi_censored"]) for r in rs]) for rs in mine]
        auc = [np.mean([float(r["auc"]) for r in rs]) for rs in mine]
        out[regime] = {
            "kind": np.array([b["kind"] for b in bases]),
            "mse_q": np.array([float(b["mse_q"]) for b in bases]),
            "mse_star": np.array([float(b["mse_star"]) for b in bases]),
            "cost": np.array(cost),
            "auc": np.array(auc),
        }
    return out


#: The crossing's Q-error measures (``studies/ground_truth.q_errors`` under the source rule):
#: over both actions (like the grid's MSEq) and on the source expert's action (like MSE*).
CROSSING_MEASURES = {"mse_q": "mse_r{src}", "mse_expert": "mse_expert_r{src}"}


#: The split of the Q error (issue 23; ``ground_truth.decompose``), cells of every study whose
#: ``q_errors.csv`` has it: the value part, the advantage part and the greedy disagreement
#: (1 - agreement on the states with a clear true action gap), each an error (more: worse).
DECOMPOSED_MEASURES = {
    "value": "value_r{src}",
    "advantage": "advantage_r{src}",
    "disagreement": "agreement_r{src}",
}


def _or(value, default):
    return default if value is None else value


def load_crossing_dose(folder) -> dict[str, np.ndarray]:
    """``study --design dose``'s folder as arrays per base: ``base``, ``kind``, the Q-error
    measures of ``CROSSING_MEASURES`` (and ``mse_target``, the same over both actions under
    the target rule), ``cost`` (1 - the mean normalised AUC of the base's adaptations),
    ``reach`` (mean env steps to reach the target accuracy, a run that never does counted as
    its budget) and ``seeds`` (adaptations per base).

    Raises:
        ValueError: a base without adaptations, or with a missing summary.
    """
    import csv

    folder = Path(folder)
    src, target = _rules(folder)
    with open(folder / "q-errors" / "q_errors.csv") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    measures = crossing_measures(reader.fieldnames, src)
    out: dict[str, list] = {k: [] for k in ("base", "kind", *measures, "mse_target")}
    out |= {"cost": [], "auc_sd": [], "reach": [], "seeds": []}
    for r in rows:
        runs = sorted((folder / "adapt" / r["base"]).glob("seed*/summary.json"))
        if not runs:
            raise ValueError(f"{folder}: base {r['base']} has no adaptation runs")
        transfer = [read_record(p)["transfer"] for p in runs]
        auc = np.array([t["auc"] for t in transfer])
        reach = [_or(t["steps_to_reach"], t["adapt_env_steps"]) for t in transfer]
        out["base"].append(r["base"])
        out["kind"].append(r["kind"])
        for name, column in measures.items():
            value = float(r[column])
            out[name].append(1.0 - value if name == "disagreement" else value)
        out["mse_target"].append(float(r[f"mse_r{target}"]))
        out["cost"].append(1.0 - float(auc.mean()))
        out["auc_sd"].append(float(auc.std(ddof=1)) if len(auc) > 1 else np.nan)  # no warning
        out["reach"].append(float(np.mean(reach)))
        out["seeds"].append(len(runs))
    return {k: np.array(v) for k, v in out.items()}


def crossing_measures(columns, src: str) -> dict[str, str]:
    """The measures of a ``q_errors.csv`` with ``columns`` -> their columns:
    ``CROSSING_MEASURES``, and ``DECOMPOSED_MEASURES`` when the table has the split (studies
    before issue 23 do not)."""
    out = {m: c.format(src=src) for m, c in CROSSING_MEASURES.items()}
    split = {m: c.format(src=src) for m, c in DECOMPOSED_MEASURES.items()}
    return out | split if all(c in columns for c in split.values()) else out


def _rules(study: Path) -> tuple[str, str]:
    """A dose study's (source, target) rules from its ground truth's record, as ``80``."""
    gt = json.loads((study / "ground-truth" / "summary.json").read_text())
    src, target = (f"{g:g}" for g in gt["rules_px"])
    return src, target


def crossing_folders(folder) -> list[Path]:
    """The dose studies of ``folder``: itself, or else each subfolder that is one (one per
    direction: ``80-160/``, ``160-80/``), sorted.

    Raises:
        ValueError: neither holds a dose study's ground truth.
    """
    folder = Path(folder)
    marker = Path("ground-truth") / "summary.json"
    if (folder / marker).is_file():
        return [folder]
    found = sorted(p for p in folder.iterdir() if (p / marker).is_file()) if folder.is_dir() else []
    if not found:
        raise ValueError("no ground-truth/summary.json (run study --design dose)")
    return found
