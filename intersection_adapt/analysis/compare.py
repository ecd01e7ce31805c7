"""Two runs of the crossing study side by side: does one land within the other's CIs?

For each base and metric (steps and episodes to first reach 90% and to settle there, the final
evaluation's accuracy, normalised AUC) it gives the IQM and 95% bootstrap CI over seeds of
both studies, and whether the new IQM lies inside the reference CI. Used to check that a change
of simulator or of speed-ups leaves the learning curves where they were.

"Inside the CI" is a loose check: when both studies are samples of one process, a new IQM
lands in the reference's 95% CI only about 80% of the time at 10 seeds (the difference of
two estimates has twice one estimate's variance). Each row therefore also carries the
two-sample permutation test of the difference of means (``scipy.stats.permutation_test``),
and the table says whether any row is rejected at 5% after Holm's correction over its rows.

Either study may be the crossing study's layout (``seedS/adapt-BASE``) or one cell of the
family's studies (``seedS/BASE``, e.g. ``results/family-v1/paper/gap160/policy+expert``).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from intersection_adapt.analysis.claim_inputs import (
    CrossingResults,
    ReportConfig,
    ci_text,
    load_crossing,
)
from intersection_adapt.analysis.stats import bootstrap_ci, iqm
from intersection_adapt.errors import UsageError
from intersection_adapt.provenance import ROOT
from intersection_adapt.records.summaries import read_record
from intersection_adapt.vocab import BaseKind

METRICS = {
    "train": ("episodes_to_reach", "steps_to_reach", "final_evaluation"),
    "adapt": ("steps_to_reach", "steps_to_settle", "final_evaluation", "normalised_auc"),
}


@dataclass(frozen=True)
class Row:
    run: str
    metric: str
    reference: tuple[float, float, float]
    new: tuple[float, float, float]
    p_value: float = 1.0  # two-sample permutation test of the difference of means

    @property
    def within(self) -> bool:
        return bool(self.reference[1] <= self.new[0] <= self.reference[2])


def _values(c: CrossingResults, run: str, metric: str) -> np.ndarray:
    """Per seed; a curve that never reached (settled) counts as its run's env steps;
    ``final_evaluation`` is the accuracy on the final evaluation's episodes."""
    out = []
    for summary in c.runs.get(run, {}).values():
        if metric == "final_evaluation":
            out.append(float(summary["final_evaluation"]["accuracy"]))
            continue
        if metric not in summary["curve"]:  # an older record without it: no row
            continue
        value = summary["curve"][metric]
        if value is None:
            value = summary.get("env_steps") or summary.get("episodes")
        out.append(float(value))
    return np.array(out)


def load_study(root: Path) -> CrossingResults:
    """A crossing study (``seedS/adapt-BASE``, ``load_crossing``) or a family cell
    (``seedS/BASE/summary.json``, its runs named ``adapt-BASE``).

    Raises:
        UsageError: neither layout under ``root``.
    """
    root = Path(root)
    if any(root.glob("seed*/adapt-*/summary.json")):
        return load_crossing(root)
    runs: dict[str, dict[int, dict]] = {}
    for base in BaseKind:
        for summary in sorted(root.glob(f"seed*/{base}/summary.json")):
            seed = int(summary.parent.parent.name[4:])
            runs.setdefault(f"adapt-{base}", {})[seed] = read_record(summary)
    if not runs:
        raise UsageError(
            f"no study results in {root}: expected seedS/adapt-BASE (a crossing study) or "
            "seedS/BASE (a family cell, e.g. results/family-v1/paper/gap160/policy+expert)"
        )
    return CrossingResults(runs, {})


def two_sample_p(a: np.ndarray, b: np.ndarray, seed: int, resamples: int = 9999) -> float:
    """Two-sided permutation p-value of ``mean(a) - mean(b)`` (1.0 when both are constant)."""
    if np.ptp(np.concatenate([a, b])) == 0:
        return 1.0
    res = stats.permutation_test(
        (a, b),
        lambda x, y, axis: np.mean(x, axis=axis) - np.mean(y, axis=axis),
        vectorized=True,
        n_resamples=resamples,
        random_state=seed,
    )
    return float(res.pvalue)


def holm_rejects(p_values: list[float], alpha: float = 0.05) -> list[bool]:
    """Holm's step-down: which hypotheses are rejected at family-wise level ``alpha``."""
    order = np.argsort(p_values)
    out = [False] * len(p_values)
    for rank, i in enumerate(order):
        if p_values[i] > alpha / (len(p_values) - rank):
            break
        out[i] = True
    return out


def compare(reference: CrossingResults, new: CrossingResults, cfg: ReportConfig) -> list[Row]:
    rows = []
    for kind, metrics in METRICS.items():
        bases = BaseKind.trained() if kind == "train" else tuple(BaseKind)
        for base in bases:
            run = f"{kind}-{base}"
            for metric in metrics:
                a, b = _values(reference, run, metric), _values(new, run, metric)
                if a.size == 0 or b.size == 0:
                    continue
                rng = np.random.default_rng(cfg.rng_seed)
                rows.append(
                    Row(
                        run,
                        metric,
                        bootstrap_ci(a, iqm, rng, cfg.resamples),
                        bootstrap_ci(b, iqm, rng, cfg.resamples),
                        two_sample_p(a, b, cfg.rng_seed),
                    )
                )
    return rows


def markdown(rows: list[Row], reference: str, new: str) -> str:
    lines = [
        f"| run | metric | {reference}: IQM [95% CI] | {new}: IQM [95% CI] | within | p |",
        "|---|---|---|---|---|---:|",
    ]
    rejected = holm_rejects([r.p_value for r in rows])
    for r, rej in zip(rows, rejected, strict=True):
        digits = 3 if r.metric in ("final_evaluation", "normalised_auc") else 0
        mark = "yes" if r.within else "**no**"
        p = f"{r.p_value:.3f}" + (" (Holm: differs)" if rej else "")
        lines.append(
            f"| {r.run} | {r.metric} | {ci_text(r.reference, digits)} | "
            f"{ci_text(r.new, digits)} | {mark} | {p} |"
        )
    inside = sum(r.within for r in rows)
    lines.append(f"\n{inside} of {len(rows)} IQMs of `{new}` lie inside the CIs of `{reference}`.")
    smallest = min((r.p_value for r in rows), default=1.0)
    lines.append(
        f"Two-sample permutation tests: the smallest p is {smallest:.3f}; "
        f"{sum(rejected)} of {len(rows)} rows differ at 5% after Holm's correction."
    )
    return "\n".join(lines) + "\n"


#: Record keys that name when, where and with what a run was made, not what it measured.
CIRCUMSTANCES = frozenset(
    {
        "command",
        "commit",
        "dirty",
        "versions",
        "settings",
        "schema",
        "ensemble",
        "wall_s",
        "steps_per_s",
    }
)


def _same(a, b) -> bool:
    """Equal in what both records measured: dicts over the keys both have but the
    circumstances (a newer commit adds keys; their values are new, not changed), lists of one
    length item by item, anything else by ``==``."""
    if isinstance(a, dict) and isinstance(b, dict):
        return all(_same(a[k], b[k]) for k in (set(a) & set(b)) - CIRCUMSTANCES)
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _curve_rows(path: Path) -> list[dict]:
    """A ``curve.csv``'s rows without the wall-clock column."""
    with path.open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def _within(record: dict, root: Path) -> dict:
    """``record`` with a ``base_checkpoint`` inside the study folder ``root`` named relative to
    it: a study's own bases, compared with their twins in another folder (their weights are
    compared by ``base_sha256``)."""
    path = record.get("base_checkpoint")
    if not isinstance(path, str):
        return record
    full = Path(root).resolve()
    prefixes = [str(full)] + ([str(full.relative_to(ROOT))] if full.is_relative_to(ROOT) else [])
    for prefix in prefixes:
        if path.startswith(f"{prefix}/"):
            return record | {"base_checkpoint": "STUDY/" + path[len(prefix) + 1 :]}
    return record


def identical(
    reference: Path, new: Path, roots: tuple[Path, Path] | None = None
) -> tuple[int, list[str]]:
    """Does ``new`` repeat ``reference`` number for number? Every ``summary.json`` of the
    reference (its measured keys, ``_same``), every ``curve.csv`` (but wall-clock time),
    every other ``.csv`` table and every ``.npz`` (byte for byte) must have its twin at the
    same place under ``new``.

    A ``base_checkpoint`` inside ``roots`` (default the two folders: the study folders the runs
    lie in) is compared by its place there.

    Returns:
        (files compared, one line per file that is missing or differs).
    """
    reference, new = Path(reference), Path(new)
    files = sorted(
        [*reference.rglob("summary.json"), *reference.rglob("*.csv"), *reference.rglob("*.npz")]
    )
    problems = []
    for ref in files:
        rel = ref.relative_to(reference)
        twin = new / rel
        if not twin.is_file():
            problems.append(f"{rel}: missing")
        elif ref.name == "summary.json":
            a = _within(json.loads(ref.read_text()), roots[0] if roots else reference)
            b = _within(json.loads(twin.read_text()), roots[1] if roots else new)
            skip = set(CIRCUMSTANCES)
            if a.get("schema", 1) < 3 or b.get("schema", 1) < 3:
                skip.add("base_sha256")  # schema 2 hashed the zip's bytes, 3 the weights
            keys = sorted(k for k in (set(a) & set(b)) - skip if not _same(a[k], b[k]))
            if keys:
                problems.append(f"{rel}: {', '.join(keys)} differ")
        elif ref.name == "curve.csv":
            if _curve_rows(ref) != _curve_rows(twin):
                problems.append(f"{rel}: rows differ")
        elif ref.read_bytes() != twin.read_bytes():
            problems.append(f"{rel}: bytes differ")
    return len(files), problems
