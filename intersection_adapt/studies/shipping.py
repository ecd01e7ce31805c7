"""Ship a bases study's bases (``study --design bases``) as the family's checkpoints.

Per kind, mode and source rule of the scenario's ``[base_study]``, the lowest seed whose base
has learnt its rule (final accuracy >= ``evaluation.target_accuracy``) is copied to
``shipped_checkpoint`` (its record beside it, ``shipped_to`` set); the rule takes no best seed,
so nothing is selected on the outcome (``docs/family.md``). Every base of the study, learnt or
not, is listed in ``bases.csv`` of the study folder: the flag a later table carries. Every base
is also kept, as the study wrote it (``model.zip`` and ``summary.json``), under
``shipped_bases_dir`` with its own ``bases.csv``: the committed folder the power study
retrains from a fresh clone (``[power_study] bases_dir``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
from dataclasses import dataclass
from pathlib import Path

from intersection_adapt.atomic import copy_atomic, write_atomic
from intersection_adapt.config import Scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.records.summaries import BaseRecord, relative_path
from intersection_adapt.run.train import base_label, shipped_bases_dir, shipped_checkpoint
from intersection_adapt.vocab import BaseKind, FlagMode

BASES_TABLE = "bases.csv"  # in the study folder: every base, learnt or not


@dataclass(frozen=True)
class StudyBase:
    """One finished base of a bases study: its cell, seed, folder and record."""

    base: BaseKind
    flags: FlagMode
    gap_px: float
    seed: int
    folder: Path
    record: BaseRecord

    @property
    def accuracy(self) -> float:
        return float(self.record.final_evaluation["accuracy"])

    def learnt(self, threshold: float) -> bool:
        """Whether its final accuracy on its own rule reaches ``threshold``."""
        return self.accuracy >= threshold


def study_bases(study_dir: Path, scenario: Scenario) -> list[StudyBase]:
    """Every finished base (a ``summary.json``) of ``[base_study]`` under ``study_dir``, in
    the plan's cell order, seeds ascending.

    Raises:
        UsageError: no finished base at all, or a record that does not read.
    """
    cfg, out = scenario.base_study, []
    for base in cfg.kinds:
        for gap in cfg.sources_px:
            for flags in cfg.modes:
                cell = (study_dir / base_label(flags, gap, base, 0)).parent
                found = sorted(cell.glob("seed*/summary.json"), key=_seed_of)
                for path in found:
                    try:
                        record = BaseRecord.load(path)
                    except (OSError, ValueError) as err:
                        raise UsageError(
                            f"{relative_path(path)}: not a base record ({err})"
                        ) from None
                    seed = _seed_of(path)
                    out.append(StudyBase(base, flags, gap, seed, path.parent, record))
    if not out:
        raise UsageError(f"{relative_path(study_dir)}: no finished base of a bases study")
    return out


def _seed_of(path: Path) -> int:
    return int(path.parent.name.removeprefix("seed"))


def choose(bases: list[StudyBase], threshold: float) -> dict[tuple, StudyBase | None]:
    """Per cell ``(base, flags, gap_px)``, the lowest seed that has learnt its rule (None:
    none has)."""
    chosen: dict[tuple, StudyBase | None] = {}
    for b in bases:
        key = (b.base, b.flags, b.gap_px)
        if chosen.get(key) is None:
            chosen[key] = b if b.learnt(threshold) else None
    return chosen


def table(bases: list[StudyBase], threshold: float, shipped: dict[tuple, StudyBase | None]) -> str:
    """``bases.csv``: one row per base, its final evaluation, curve summary and flags."""
    buf = io.StringIO()
    names = [
        "base",
        "flags",
        "source_gap_px",
        "seed",
        "accuracy",
        "frozen",
        "collision",
        "unsafe",
        "rejected_gaps_mean",
        "steps_to_reach",
        "learnt",
        "shipped",
    ]
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    w.writeheader()
    for b in bases:
        f = b.record.final_evaluation
        w.writerow(
            {
                "base": b.base,
                "flags": b.flags,
                "source_gap_px": f"{b.gap_px:g}",
                "seed": b.seed,
                "accuracy": f["accuracy"],
                "frozen": f["frozen"],
                "collision": f["collision"],
                "unsafe": f["unsafe"],
                "rejected_gaps_mean": f.get("rejected_gaps_mean", ""),
                "steps_to_reach": b.record.curve.get("steps_to_reach") or "",
                "learnt": b.learnt(threshold),
                "shipped": shipped.get((b.base, b.flags, b.gap_px)) is b,
            }
        )
    return buf.getvalue()


def ship_bases(
    study_dir: Path, scenario: Scenario, force: bool = False
) -> dict[tuple, Path | None]:
    """Ship each cell's chosen base and write ``bases.csv``; returns cell -> shipped path.

    Raises:
        UsageError: nothing to ship from, or a shipped base exists and ``force`` is off
            (checked for every cell before anything is copied).
    """
    threshold = scenario.evaluation.target_accuracy
    bases = study_bases(study_dir, scenario)
    chosen = choose(bases, threshold)
    targets = {
        key: shipped_checkpoint(key[0], key[2], scenario.with_flags(key[1]))
        for key, b in chosen.items()
        if b is not None
    }
    kept = shipped_bases_dir(scenario)
    copies = {
        b.folder / name: kept / base_label(b.flags, b.gap_px, b.base, b.seed) / name
        for b in bases
        for name in ("model.zip", "summary.json")
    }
    existing = [t for t in [*targets.values(), *copies.values()] if t.exists()]
    if existing and not force:
        raise UsageError(
            f"{relative_path(existing[0])} exists ({len(existing)} shipped files would be "
            "replaced); pass --force to replace them"
        )
    for key, target in targets.items():
        b = chosen[key]
        target.parent.mkdir(parents=True, exist_ok=True)
        copy_atomic(b.folder / "model.zip", target)
        record = dataclasses.replace(b.record, shipped_to=relative_path(target))
        write_atomic(target.with_suffix(".json"), record.to_json())
    for source, target in copies.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        copy_atomic(source, target)
    text = table(bases, threshold, chosen)
    write_atomic(study_dir / BASES_TABLE, text)
    write_atomic(kept / BASES_TABLE, text)
    return {key: targets.get(key) for key in chosen}
