"""Transfer metrics of one adaptation run (Taylor and Stone, JMLR 2009, section 2.1).

Every adaptation's ``summary.json["transfer"]`` holds them; ``docs/crossing.md`` gives the
formulas. Accuracies are fractions of evaluation episodes that cross safely under the target
rule; an evaluation of ``n`` episodes with ``k`` safe ones is judged by its Wilson score
interval, so that one lucky or unlucky evaluation cannot decide "reached" or "settled".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from intersection_adapt.records.curves import CurvePoint, lower_bounds, wilson
from intersection_adapt.records.summaries import RunSummary, TransferMetrics, read_record


def robust_reach(points: list[CurvePoint], episodes: int, bound: float) -> int | None:
    """Env steps at the first evaluation whose Wilson lower bound is at least ``bound``."""
    ok = lower_bounds(points, episodes) >= bound
    return int(points[int(np.argmax(ok))].steps) if ok.any() else None


def robust_settle(points: list[CurvePoint], episodes: int, bound: float) -> int | None:
    """Env steps at the first evaluation from which every Wilson lower bound stays at least
    ``bound`` up to the end of the run."""
    ok = lower_bounds(points, episodes) >= bound
    if not ok[-1]:
        return None
    first = len(ok) - int(np.argmin(ok[::-1])) if not ok.all() else 0
    return int(points[first].steps)


def auc(points: list[CurvePoint]) -> float:
    """Normalised area under the accuracy curve: trapezoids over env steps / the last step."""
    steps = np.array([p.steps for p in points], dtype=float)
    acc = np.array([p.accuracy for p in points])
    if len(points) < 2 or steps[-1] <= 0:
        return float(acc[-1])
    return float(np.trapezoid(acc, steps) / steps[-1])


def base_env_steps(base_path: Path | None) -> int | None:
    """Env steps behind a base checkpoint, from its record: the DQN's training steps, or the
    states a BC base's roll-outs visited (its demonstrations). None if there is no record."""
    if base_path is None:
        return 0
    for record in (base_path.with_suffix(".json"), base_path.parent / "summary.json"):
        try:
            data = read_record(record)
        except (OSError, ValueError):
            continue
        steps = data.get("env_steps") or data.get("labelled_states")
        return None if steps is None else int(steps)
    return None


def outcome_totals(safety: dict[str, dict[str, int]]) -> dict[str, int]:
    """The training episodes' outcome counts over every behaviour."""
    return {
        kind: int(sum(counts.get(kind, 0) for counts in safety.values()))
        for kind in ("safe", "unsafe", "collision", "frozen")
    }


def transfer_metrics(
    *,
    points: list[CurvePoint],
    curve_episodes: int,
    bound: float,
    final: dict[str, Any],
    scratch_initial_accuracy: float,
    scratch: RunSummary | None,
    base_steps: int | None,
    safety: dict[str, dict[str, int]],
    source: dict[str, Any],
) -> TransferMetrics:
    """The ``summary.json["transfer"]`` block (keyword arguments only).

    Args:
        points: the run's curve (target rule), from step 0.
        curve_episodes: episodes per curve evaluation.
        bound: the Wilson lower bound that counts as "at the target accuracy".
        final: the final evaluation (``episodes``, ``accuracy``, ``frozen``,
            ``rejected_gaps_mean``, ``median_delay_s``; the last two may be absent).
        scratch_initial_accuracy: a fresh network's step-0 accuracy (same seed, same episodes).
        scratch: the scratch run of the same seed and budget (its record), or None.
        base_steps: env steps behind the base (``base_env_steps``).
        safety: outcome counts of the training episodes, per behaviour.
        source: ``before`` and ``after``: accuracies back on the source rule, and its gap.
    """
    k = round(final["accuracy"] * final["episodes"])
    area = auc(points)
    scratch_auc = None if scratch is None else scratch.transfer.auc
    before, after = source.get("before"), source["after"]
    adapt_steps = int(points[-1].steps)
    return TransferMetrics(
        criterion=f"Wilson 95% lower bound >= {bound:g} over {curve_episodes} episodes",
        initial_accuracy=points[0].accuracy,
        scratch_initial_accuracy=scratch_initial_accuracy,
        jumpstart=points[0].accuracy - scratch_initial_accuracy,
        steps_to_reach=robust_reach(points, curve_episodes, bound),
        steps_to_settle=robust_settle(points, curve_episodes, bound),
        auc=area,
        final_accuracy=final["accuracy"],
        final_accuracy_ci=list(wilson(k, final["episodes"])),
        final_episodes=final["episodes"],
        scratch_auc=scratch_auc,
        transfer_ratio=None if not scratch_auc else area / scratch_auc,
        base_env_steps=base_steps,
        adapt_env_steps=adapt_steps,
        total_env_steps=None if base_steps is None else base_steps + adapt_steps,
        training_outcomes=outcome_totals(safety),
        training_outcomes_by_behaviour=safety,
        source_gap_px=source["gap_px"],
        source_accuracy_before=before,
        source_accuracy_after=after,
        forgetting=None if before is None else before - after,
        rejected_gaps_mean=final.get("rejected_gaps_mean"),
        frozen_share=final.get("frozen"),
        median_delay_s=final.get("median_delay_s"),
    )
