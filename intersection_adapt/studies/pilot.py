"""The budget pilot of the transfer study at power (``study --design pilot``, issue 22).

Scratch runs of ``pilot_steps`` per direction and mode; a cell's budget is the step count by
which ``settle_share`` of its runs had settled (``budget_at_share``), capped at the
pilot's length. The headline's one budget, ``[adapt] steps`` of the scenario, is the largest
cell budget (so that no cell is cut shorter than its pilot says); docs/family.md records it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from intersection_adapt.config import Scenario, direction
from intersection_adapt.records.summaries import read_record
from intersection_adapt.studies.plan import power_label
from intersection_adapt.vocab import BaseKind

PILOT_TABLE = "budgets.md"  # written into the pilot's folder


def budget_at_share(settle_steps: Sequence[float | None], share: float, cap: float) -> float:
    """The step count by which at least ``share`` of the runs had settled (``settle_steps``
    per run, None: never within its run), or ``cap`` when fewer did [env steps]."""
    if not settle_steps:
        raise ValueError("no runs")
    done = sorted(s for s in settle_steps if s is not None)
    needed = int(np.ceil(share * len(settle_steps) - 1e-9))
    if needed == 0:
        return 0.0
    return float(min(done[needed - 1], cap)) if len(done) >= needed else float(cap)


@dataclass(frozen=True)
class PilotCell:
    """One direction and mode of the pilot: each finished seed's steps to settle (None: did
    not settle within the pilot) and the cell's budget [env steps]."""

    flags: str
    source_px: float
    target_px: float
    settle_steps: tuple[int | None, ...]
    budget_steps: int


def load_pilot(root: Path, scenario: Scenario) -> list[PilotCell]:
    """The pilot's cells from the runs' records under ``root`` (unfinished seeds left out)."""
    cfg, cells = scenario.power_study, []
    for text in cfg.directions:
        source, target = direction(text)
        for flags in cfg.modes:
            folder = root / power_label(flags, source, target, cfg.regime, BaseKind.SCRATCH)
            settle = []
            for s in range(cfg.pilot_seeds):
                path = folder / f"seed{s}" / "summary.json"
                if path.is_file():
                    settle.append(read_record(path)["curve"]["steps_to_settle"])
            if settle:
                cap = cfg.pilot_steps
                budget = int(budget_at_share(settle, cfg.settle_share, cap))
                cells.append(PilotCell(flags, source, target, tuple(settle), budget))
    return cells


def headline_budget(cells: list[PilotCell]) -> int:
    """The headline's one budget: the largest cell budget [env steps]."""
    return max(c.budget_steps for c in cells)


def to_markdown(cells: list[PilotCell], scenario: Scenario) -> str:
    """The pilot's table: per cell, how many settled, each seed's steps, and the budget."""
    cfg = scenario.power_study
    lines = [
        f"Pilot: scratch for {cfg.pilot_steps:,} env steps; a cell's budget is the step count "
        f"by which {cfg.settle_share:.0%} of its runs settled (capped at the pilot's length).",
        "",
        "| direction | mode | settled | steps to settle per seed | budget |",
        "|---|---|---:|---|---:|",
    ]
    for c in cells:
        done = sum(s is not None for s in c.settle_steps)
        per_seed = ", ".join("never" if s is None else f"{s:,}" for s in c.settle_steps)
        lines.append(
            f"| {c.source_px:g} -> {c.target_px:g} | {c.flags} | {done}/{len(c.settle_steps)} "
            f"| {per_seed} | {c.budget_steps:,} |"
        )
    lines += ["", f"Headline budget (the largest): {headline_budget(cells):,} env steps.", ""]
    return "\n".join(lines)
