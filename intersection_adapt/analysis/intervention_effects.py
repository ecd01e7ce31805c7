"""Interventions on the Q error: dose-response slopes, their CIs and the pre-stated verdicts.

The rules are docs/dose.md's "Interventions on the Q error" (written before the runs). A
*ladder* is one intervention at several levels on each base, its first level the untouched
base. For the runs of one ladder in one cell (retraining regime or direction):

- ``fixed_effect_slope``: the least-squares slope of cost on dose with one intercept per base,
  computed from the (base, level) cells' mean costs (every cell has the same seeds);
- the *effect* is that slope times the ladder's dose range, as a share of the budget;
- ``effect_ci``: its 95% BCa CI, resampling runs within each (base, level) cell
  (``scipy.stats.bootstrap``, one sample per cell);
- ``within_base_permutation``: the levels shuffled among each base's runs, one-sided;
- ``ladder_verdict``: holds / does not hold / inconclusive with the margin ``MARGIN``.

``summarise`` also draws each cell's dose-response (``figure``: one panel per ladder, each
base's mean cost per level against its measured dose, and the level means).
"""

from __future__ import annotations

import csv
import dataclasses
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from intersection_adapt.analysis.intervention_stats import (
    BASE_LEVEL,
    DIRECTION,
    LadderResult,
    analyse_ladder,
    causal_verdict,
    contrast_ci,
    ladder_over_cells,
    symmetric_verdict,
)
from intersection_adapt.records.plotting import pyplot, save_figure
from intersection_adapt.records.summaries import read_record
from intersection_adapt.vocab import Ladder, Verdict


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@dataclass(frozen=True)
class Run:
    """One retraining of one variant, as the judges read it.

    Attributes:
        cell: its cell (a retraining regime, or a direction ``SOURCE-TARGET``).
        base: the base its variant came from.
        ladder, level: its variant (``Ladder``; the untouched base at level 0).
        value_rms, advantage_rms: the variant's RMS value and advantage errors on the truth.
        cost: its adaptation cost (budget units).
        censored: it never settled.
    """

    cell: str
    base: str
    ladder: str
    level: float
    value_rms: float
    advantage_rms: float
    cost: float
    censored: bool

    def level_on(self, ladder: Ladder) -> float:
        """Its level on ``ladder``'s scale: the untouched base sits at ``BASE_LEVEL``."""
        return BASE_LEVEL[ladder] if self.ladder == Ladder.BASE else self.level

    def dose(self, ladder: Ladder) -> float:
        """The error part ``ladder`` moves: RMS value, RMS advantage, or ``1 - lam``."""
        if ladder is Ladder.VALUE:
            return self.value_rms
        if ladder is Ladder.ADVANTAGE:
            return self.advantage_rms
        return 1.0 - self.level if self.ladder == Ladder.SHRINK else 0.0


@dataclass(frozen=True)
class InterventionResults:
    """An experiment's ladders per cell, its head-reset contrasts and its causal verdict."""

    ladders: list[LadderResult]
    head_reset: dict[str, tuple[float, float, float]]
    verdict: Verdict


def judge(runs: list[Run], budget: float, resamples: int = 2000) -> InterventionResults:
    """Every ladder of every cell (cells in the order of ``runs``), the head-reset contrasts
    and the experiment's causal verdict, by the rules of docs/dose.md."""
    ladders, heads, values = [], {}, []
    for cell in dict.fromkeys(r.cell for r in runs):
        mine = [r for r in runs if r.cell == cell]
        for ladder in (Ladder.VALUE, Ladder.ADVANTAGE, Ladder.SHRINK):
            rows = [r for r in mine if r.ladder in (Ladder.BASE, ladder)]
            parts = _signed(rows, cell) if ladder is Ladder.VALUE else [(cell, rows)]
            found = [_ladder(ladder, label, part, budget, resamples) for label, part in parts]
            ladders += found
            if ladder is Ladder.VALUE:  # one verdict per cell, both signs read (rule 5)
                verdicts = [r.verdict for r in found]
                values.append(verdicts[0] if len(verdicts) == 1 else symmetric_verdict(*verdicts))
        head = [r for r in mine if r.ladder == Ladder.HEAD]
        base = [r for r in mine if r.ladder == Ladder.BASE]
        heads[cell] = contrast_ci(
            [r.cost for r in head],
            [r.cost for r in base],
            [r.base for r in head],
            [r.base for r in base],
            budget,
            resamples=resamples,
        )
    value = ladder_over_cells(values)
    advantage = ladder_over_cells([r.verdict for r in ladders if r.ladder == Ladder.ADVANTAGE])
    return InterventionResults(ladders, heads, causal_verdict(value, advantage))


def _signed(rows: list[Run], cell: str) -> list[tuple[str, list[Run]]]:
    """A value ladder's runs as one ladder, or, when it shifts both ways (rule 5), as two from
    the untouched base: ``CELL, -c`` (the negative shifts, at their magnitudes) and ``CELL, +c``."""
    if all(r.level >= 0 for r in rows if r.ladder == Ladder.VALUE):
        return [(cell, rows)]
    base = [r for r in rows if r.ladder == Ladder.BASE]
    down = [replace(r, level=-r.level) for r in rows if r.ladder == Ladder.VALUE and r.level < 0]
    up = [r for r in rows if r.ladder == Ladder.VALUE and r.level > 0]
    return [(f"{cell}, -c", base + down), (f"{cell}, +c", base + up)]


def _ladder(ladder: Ladder, cell: str, rows: list[Run], budget: float, resamples: int):
    return analyse_ladder(
        ladder,
        cell,
        [r.level_on(ladder) for r in rows],
        [r.dose(ladder) for r in rows],
        [r.cost for r in rows],
        [r.base for r in rows],
        [r.censored for r in rows],
        budget,
        resamples=resamples,
    )


def grid_runs(folder) -> tuple[list[Run], float]:
    """``python -m grid --interventions``'s runs and its budget: each run's cost is ``1 - AUC``
    (budget 1) when its record's settings say ``cost = "1-auc"`` (docs/statistics.md, rule 6),
    else its episodes to settle censored at the budget (episodes), as the records before it."""
    folder = Path(folder)
    variants = {v["variant"]: v for v in _read_csv(folder / "variants.csv")}
    settings = json.loads((folder / "run.json").read_text())["settings"]
    auc = settings.get("cost", "episodes") == "1-auc"
    budget = 1.0 if auc else float(settings["learner"]["episodes"])
    runs = []
    for r in _read_csv(folder / "runs.csv"):
        v = variants[r["variant"]]
        runs.append(
            Run(
                r["regime"],
                v["base"],
                v["ladder"],
                float(v["level"]),
                float(np.sqrt(float(v["original_value"]))),
                float(np.sqrt(float(v["original_advantage"]))),
                1.0 - float(r["auc"]) if auc else float(r["epi_censored"]),
                r["epi"] == "",
            )
        )
    return runs, budget


def grid_interventions(folder, resamples: int = 2000) -> InterventionResults:
    """``python -m grid --interventions``'s folder, judged by the rules of docs/dose.md."""
    runs, budget = grid_runs(folder)
    return judge(runs, budget, resamples)


def crossing_runs(folder) -> tuple[list[Run], float]:
    """``study --design interventions``'s runs, per direction ``SOURCE-TARGET``, and its budget
    (1): each run's cost is ``1 - AUC``, it is censored when it never settled, and its
    variant's doses are its RMS value and advantage errors under the source rule
    (``variants/.../summary.json``, ``studies/ground_truth.q_errors``).

    Raises:
        ValueError: no finished run in ``folder``.
    """
    folder = Path(folder)
    runs, records = [], {}  # records: each variant's, read once for all its runs
    for path in sorted(folder.glob("*/*-*/base*/*/seed*/summary.json"), key=_run_order):
        mode, cell, base, variant, _ = path.relative_to(folder).parts[:5]
        record = folder / "variants" / mode / cell / base / variant / "summary.json"
        if record not in records:
            records[record] = read_record(record)
        v = records[record]
        source = cell.split("-")[0]
        t = read_record(path)["transfer"]
        runs.append(
            Run(
                cell,
                base,
                v["settings"]["ladder"],
                float(v["settings"]["level"]),
                float(np.sqrt(v["q_errors"][f"value_r{source}"])),
                float(np.sqrt(v["q_errors"][f"advantage_r{source}"])),
                1.0 - float(t["auc"]),
                t["steps_to_settle"] is None,
            )
        )
    if not runs:
        raise ValueError(f"{folder}: no finished run of an intervention study")
    return runs, 1.0


def crossing_interventions(folder, resamples: int = 2000) -> InterventionResults:
    """``study --design interventions``'s folder (read by ``crossing_runs``), judged by the
    rules of docs/dose.md.

    Raises:
        ValueError: no finished run in ``folder``.
    """
    runs, budget = crossing_runs(folder)
    return judge(runs, budget, resamples)


def _run_order(path: Path) -> tuple:
    """Directions in the order the plan runs them (80-160 before 160-80), then bases, variants
    and seeds by number."""
    mode, cell, base, variant, seed = path.parts[-6:-1]
    source, target = (float(g) for g in cell.split("-"))
    return (mode, source > target, source, int(base[4:]), variant, int(seed[4:]))


def _num(x: float) -> str:
    return f"{x:.3g}"


def to_markdown(results: InterventionResults, source: str) -> str:
    """The ladders' table, the head-reset contrasts and the experiment's verdict."""
    lines = [
        f'Interventions on the Q error of `{source}` (rules: docs/dose.md, "Interventions").',
        "",
        "| cell | ladder | levels | mean dose per level | mean cost per level (share of the "
        "budget) | effect per base over its own ladder [95% two-level] | old: effect over the "
        "pooled dose range [95% BCa] | permutation p | verdict |",
        "|---|---|---|---|---|---|---|---:|---|",
    ]
    for r in results.ladders:
        effect = f"{r.effect[0]:+.3f} [{r.effect[1]:+.3f}, {r.effect[2]:+.3f}]"
        old = f"{r.old_effect[0]:+.3f} [{r.old_effect[1]:+.3f}, {r.old_effect[2]:+.3f}]"
        was = "" if r.old_verdict is None else f" (old: {r.old_verdict})"
        lines.append(
            f"| {r.cell} | {r.ladder} | {' / '.join(_num(v) for v in r.levels)} | "
            f"{' / '.join(_num(v) for v in r.mean_dose)} | "
            f"{' / '.join(f'{v:.3f}' for v in r.mean_cost)} | {effect} | {old} | "
            f"{r.permutation_p:.4f} | **{r.verdict}**{was} |"
        )
    lines += ["", "| cell | head reset minus base (share of the budget) [95% BCa] |", "|---|---|"]
    lines += [
        f"| {cell} | {v:+.3f} [{lo:+.3f}, {hi:+.3f}] |"
        for cell, (v, lo, hi) in results.head_reset.items()
    ]
    n = results.ladders[0] if results.ladders else None
    if n is not None:
        lines += [
            "",
            f"{n.n_bases} bases, {n.runs_per_level} retraining seeds per base and level per cell; "
            "the untouched bases' runs that never settled: "
            + ", ".join(
                f"{r.cell} {r.base_censored:.2f}" for r in results.ladders if r.ladder == n.ladder
            )
            + ".",
        ]
    lines += _both_signs(results.ladders)
    lines += ["", f"**What the interventions say of the central claim: {results.verdict}.**", ""]
    return "\n".join(lines)


def _both_signs(ladders: list[LadderResult]) -> list[str]:
    """The value shift of each cell read for both signs (docs/statistics.md, rule 5), with
    each sign's verdict beside it; nothing for a ladder that shifts one way."""
    by = {(r.cell, r.ladder): r for r in ladders}
    cells = [r.cell[: -len(", -c")] for r in ladders if r.cell.endswith(", -c")]
    parts = []
    for cell in cells:
        down, up = by[(f"{cell}, -c", Ladder.VALUE)], by[(f"{cell}, +c", Ladder.VALUE)]
        both = symmetric_verdict(down.verdict, up.verdict)
        parts.append(f"{cell} **{both}** (-c: {down.verdict}, +c: {up.verdict})")
    if not parts:
        return []
    return ["", "The value shift, both signs read (rule 5): " + "; ".join(parts) + "."]


def dose_response(
    runs: list[Run], cell: str, ladder: Ladder, budget: float
) -> dict[str, tuple[list[float], list[float]]]:
    """Per base of ``cell``: its variants on ``ladder`` (the untouched base first), as the mean
    dose and the mean cost (share of the budget) of each level's runs, in ladder order."""
    groups: dict[str, dict[float, list[Run]]] = {}  # base -> level -> its runs
    for r in runs:
        if r.cell == cell and r.ladder in (Ladder.BASE, ladder):
            groups.setdefault(r.base, {}).setdefault(r.level_on(ladder), []).append(r)
    out = {}
    for b, by_level in groups.items():
        levels = sorted(by_level, key=lambda v: DIRECTION[ladder] * v)
        doses = [float(np.mean([r.dose(ladder) for r in by_level[v]])) for v in levels]
        costs = [float(np.mean([r.cost for r in by_level[v]])) / budget for v in levels]
        out[b] = (doses, costs)
    return out


#: Each ladder's dose, as the figures' x axes name it.
DOSE_LABEL = {
    Ladder.VALUE: "RMS value error (source task)",
    Ladder.ADVANTAGE: "RMS advantage error (source task)",
    Ladder.SHRINK: "shrink: 1 - lambda",
}


def figure(results: InterventionResults, runs: list[Run], cell: str, budget: float, path) -> None:
    """``cell``'s dose-response, one panel per ladder: each base's mean cost per level against
    its measured dose (thin lines), the level means (black) and the ladder's verdict."""
    plt = pyplot()
    mine = [r for r in results.ladders if r.cell == cell]
    fig, axes = plt.subplots(1, len(mine), figsize=(4.0 * len(mine), 3.6), squeeze=False)
    for ax, res in zip(axes[0], mine, strict=True):
        lad = Ladder(res.ladder)
        for doses, costs in dose_response(runs, cell, lad, budget).values():
            ax.plot(doses, costs, "-o", lw=0.8, ms=2.5, alpha=0.5)
        ax.plot(res.mean_dose, res.mean_cost, "-s", color="black", lw=1.8, ms=4, label="mean")
        ax.set_xlabel(DOSE_LABEL[lad], fontsize=8)
        ax.set_title(f"{cell}, {lad}: {res.verdict}", fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("adaptation cost (share of the budget)", fontsize=8)
    axes[0][0].legend(fontsize=7)
    save_figure(fig, path)


def summarise(folder, resamples: int, crossing: bool = False) -> tuple[dict, str]:
    """An intervention folder's record block (``results``) and its ``interventions.md``: the
    grid's (``python -m grid --interventions``), or the crossing's if ``crossing``; draws
    ``interventions_CELL.png`` per cell into ``folder``."""
    runs, budget = (crossing_runs if crossing else grid_runs)(folder)
    res = judge(runs, budget, resamples)
    for cell in dict.fromkeys(r.cell for r in runs):
        figure(res, runs, cell, budget, Path(folder) / f"interventions_{cell}.png")
    return {"results": dataclasses.asdict(res)}, to_markdown(res, str(folder))
