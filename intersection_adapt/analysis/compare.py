"""Two runs of the crossing study side by side: does one land within the other's CIs?

For each base and metric (steps and episodes to first reach 90% and to settle there, the final
evaluation's accuracy, normalised AUC) it gives the IQM and 95% bootstrap CI over seeds of
both studies, and whether the new IQM lies inside the reference CI. Used to check that a change
of simulator or of speed-ups leaves the learning curves where they were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intersection_adapt.analysis.claims import CrossingResults, ReportConfig, ci_text
from intersection_adapt.analysis.stats import bootstrap_ci, iqm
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
                    )
                )
    return rows


def markdown(rows: list[Row], reference: str, new: str) -> str:
    lines = [
        f"| run | metric | {reference}: IQM [95% CI] | {new}: IQM [95% CI] | within |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        digits = 3 if r.metric in ("final_evaluation", "normalised_auc") else 0
        mark = "yes" if r.within else "**no**"
        lines.append(
            f"| {r.run} | {r.metric} | {ci_text(r.reference, digits)} | "
            f"{ci_text(r.new, digits)} | {mark} |"
        )
    inside = sum(r.within for r in rows)
    lines.append(f"\n{inside} of {len(rows)} IQMs of `{new}` lie inside the CIs of `{reference}`.")
    return "\n".join(lines) + "\n"
