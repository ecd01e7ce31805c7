"""The learnability study (``study --design learnability``, issue 43; its rules in
docs/learnability.md, committed before its runs).

Every run is a DQN (or BC) base trained from scratch as the family's bases are, in the folder
``VARIANT/FLAGS/gapG/BASE/seedS``. What a run says: the first step of the "learnt" event (the
validation curve at or above the bar at ``event_evaluations`` consecutive evaluations ending
there: a stopping time), its last validation accuracy, and the chosen network's test-block
result (the record's ``final_evaluation``). The screen's runs choose the variants that go on
(``choose``); ``to_markdown`` is the study's table.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from intersection_adapt.config import LearnabilityStudyConfig
from intersection_adapt.harness.curves import CurvePoint, from_csv
from intersection_adapt.harness.records import read_record
from intersection_adapt.harness.train import base_label
from intersection_adapt.vocab import BaseKind

TABLE, ROWS = "learnability.md", "learnability.csv"  # written into the study's folder


def run_label(variant: str, flags: str, gap: float, base: str, seed: int) -> str:
    """A run's folder in the study: ``VARIANT/FLAGS/gapG/BASE/seedS`` (a variant given as a
    scenario file is named by its stem)."""
    return f"{Path(variant).stem}/{base_label(flags, gap, base, seed)}"


def event_step(points: Sequence[CurvePoint], accuracy: float, evaluations: int) -> int | None:
    """The steps of the first evaluation ending ``evaluations`` consecutive ones at or above
    ``accuracy`` (None: no such run of evaluations) [env steps]. The evaluation at step 0
    (the untrained network) counts like any other."""
    streak = 0
    for p in points:
        streak = streak + 1 if p.accuracy >= accuracy else 0
        if streak >= evaluations:
            return p.steps
    return None


@dataclass(frozen=True)
class LearnRun:
    """One finished run: where, its event [env steps] (None: censored at ``budget_steps``),
    its last validation accuracy, and the chosen network's test-block result."""

    variant: str
    flags: str
    gap_px: float
    base: str
    seed: int
    event_steps: int | None
    budget_steps: int
    last_validation: float
    selected_steps: int | None
    test_accuracy: float
    test_frozen: float
    test_collision: float
    test_unsafe: float


def read_run(root: Path, cfg: LearnabilityStudyConfig, variant, flags, gap, base, seed):
    """The run's ``LearnRun`` from its folder under ``root`` (None: not finished)."""
    folder = root / run_label(variant, flags, gap, base, seed)
    if not (folder / "summary.json").is_file():
        return None
    record = read_record(folder / "summary.json")
    final = record["final_evaluation"]
    points = from_csv((folder / "curve.csv").read_text())
    dqn = base == BaseKind.DQN
    event = event_step(points, cfg.event_accuracy, cfg.event_evaluations) if dqn else None
    return LearnRun(
        variant=Path(variant).stem,
        flags=str(flags),
        gap_px=float(gap),
        base=str(base),
        seed=int(seed),
        event_steps=event,
        budget_steps=int(record["settings"]["train"]["steps"]),
        last_validation=float(points[-1].accuracy),
        selected_steps=record.get("selected_steps"),
        test_accuracy=float(final["accuracy"]),
        test_frozen=float(final["frozen"]),
        test_collision=float(final["collision"]),
        test_unsafe=float(final["unsafe"]),
    )


def screen_runs(root: Path, cfg: LearnabilityStudyConfig, seeds: Sequence[int]):
    """Every screen run, per variant, or None while any is unfinished."""
    out: dict[str, list[LearnRun]] = {}
    for v in cfg.variants:
        runs = [
            read_run(root, cfg, v, cfg.screen_mode, cfg.screen_gap_px, BaseKind.DQN, s)
            for s in seeds[: cfg.screen_seeds]
        ]
        if any(r is None for r in runs):
            return None
        out[v] = runs
    return out


def censored_median(runs: Sequence[LearnRun]) -> float:
    """The median steps to the event, a censored run counting as its budget [env steps]."""
    return float(
        np.median([r.budget_steps if r.event_steps is None else r.event_steps for r in runs])
    )


def choose(screen: dict[str, list[LearnRun]], cfg: LearnabilityStudyConfig) -> list[str]:
    """The screen's rule (docs/learnability.md): of the variants but the first (today's,
    which goes on anyway), the ``carried`` with the fewest median steps to the event
    (censored runs counting as the budget), ties to the earlier (simpler) variant, among
    those with the event in at least two thirds of their seeds (2 of 3); if fewer than
    ``carried`` have it that often, the ``carried`` with the highest median last validation
    accuracy, ties to the simpler."""
    order = list(cfg.variants[1:])
    rank = {v: i for i, v in enumerate(order)}

    def often(v: str) -> bool:
        runs = screen[v]
        return sum(r.event_steps is not None for r in runs) * 3 >= 2 * len(runs)

    eligible = [v for v in order if often(v)]
    if len(eligible) >= cfg.carried:
        return sorted(eligible, key=lambda v: (censored_median(screen[v]), rank[v]))[: cfg.carried]
    by_accuracy = lambda v: (-float(np.median([r.last_validation for r in screen[v]])), rank[v])  # noqa: E731
    return sorted(order, key=by_accuracy)[: cfg.carried]


def all_runs(root: Path, cfg: LearnabilityStudyConfig, seeds: Sequence[int]) -> list[LearnRun]:
    """Every finished run of the study's folder, in the plan's order."""
    out = []
    variants = [(v, BaseKind.DQN) for v in cfg.variants]
    for v, base in [*variants, *((v, BaseKind.BC) for v in cfg.bc_variants)]:
        for gap in dict.fromkeys((cfg.screen_gap_px, *cfg.gaps_px)):
            for flags in dict.fromkeys((cfg.screen_mode, *cfg.modes)):
                for s in seeds:
                    run = read_run(root, cfg, v, flags, gap, base, s)
                    if run is not None:
                        out.append(run)
    return out


def to_csv(runs: Sequence[LearnRun]) -> str:
    """One row per run."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(asdict(runs[0])), lineterminator="\n")
    writer.writeheader()
    writer.writerows(asdict(r) for r in runs)
    return buf.getvalue()


def to_markdown(runs: Sequence[LearnRun], cfg: LearnabilityStudyConfig, chosen) -> str:
    """The learnability table: per variant, rule and mode, the event count and median steps,
    the test accuracy (median, range) and how many seeds reach the bar, and the median
    frozen and collision shares."""
    bar = cfg.event_accuracy
    lines = [
        f"Learnt: validation accuracy >= {bar:g} at {cfg.event_evaluations} consecutive "
        "evaluations (censored at the budget); test: the chosen network on the test block.",
        "",
        f"Chosen by the screen: {', '.join(Path(v).stem for v in chosen) or 'not yet'}.",
        "",
        "| variant | base | rule | mode | runs | learnt | median steps to learnt "
        "| test accuracy, median (range) | test >= bar | frozen | collision |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    cells: dict[tuple, list[LearnRun]] = {}
    for r in runs:
        cells.setdefault((r.variant, r.base, r.gap_px, r.flags), []).append(r)
    for (variant, base, gap, flags), group in cells.items():
        acc = [r.test_accuracy for r in group]
        dqn = base == BaseKind.DQN
        learnt = f"{sum(r.event_steps is not None for r in group)}/{len(group)}" if dqn else "-"
        steps = f"{censored_median(group):,.0f}" if dqn else "-"
        lines.append(
            f"| {variant} | {base} | {gap:g} | {flags} | {len(group)} | {learnt} | {steps} "
            f"| {np.median(acc):.3f} ({min(acc):.3f}-{max(acc):.3f}) "
            f"| {sum(a >= bar for a in acc)}/{len(group)} "
            f"| {np.median([r.test_frozen for r in group]):.3f} "
            f"| {np.median([r.test_collision for r in group]):.3f} |"
        )
    return "\n".join(lines) + "\n"
