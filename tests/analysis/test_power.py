"""The power study's analysis (``analysis/power.py``) on run folders written here, each
expected verdict and value written out by hand."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from intersection_adapt.analysis import clustered, power, power_runs, power_tables
from intersection_adapt.analysis.claim_inputs import ReportConfig, relapse_rate
from intersection_adapt.errors import UsageError
from intersection_adapt.records.curves import CurvePoint, to_csv
from intersection_adapt.records.summaries import file_sha256
from intersection_adapt.vocab import BaseKind, Verdict

CFG = ReportConfig(resamples=400)
RULES = power_runs.PowerRules()
CELL = ("paper", 80.0, 160.0)
BUDGET = 100_000


def _points(accuracies: list[float]) -> list[CurvePoint]:
    step = BUDGET // (len(accuracies) - 1)
    return [
        CurvePoint(i * step, i * 10, 0.0, a, 0.0, 0.0, 0.0, 0.0) for i, a in enumerate(accuracies)
    ]


def _run(
    root: Path,
    folder: str,
    kind: str,
    seed: int,
    base: str | None = None,
    reach: int | None = None,
    settle: int | None = None,
    auc: float = 0.5,
    accuracies: tuple[float, ...] = (0.3, 0.5, 0.7),
    cell: tuple = CELL,
    collisions: int = 0,
    forgetting: float | None = None,
    regime: str = "policy+expert",
    wall_s: float = 1.0,
    members: tuple[int, ...] | None = None,
) -> None:
    flags, source, target = cell
    out = root / folder
    out.mkdir(parents=True)
    transfer = {
        "source_gap_px": source,
        "adapt_env_steps": BUDGET,
        "base_env_steps": None if kind == "scratch" else 50_000,
        "steps_to_reach": reach,
        "steps_to_settle": settle,
        "auc": auc,
        "jumpstart": 0.0,
        "transfer_ratio": None if kind == "scratch" else 1.0,
        "final_accuracy": accuracies[-1],
        "source_accuracy_after": 0.5,
        "forgetting": forgetting,
        "training_outcomes": {"safe": 10, "collision": collisions},
    }
    record = {
        "settings": {
            "observation": {"flags": flags},
            "evaluation": {"curve_episodes": 200, "settle_lower_bound": 0.85},
        },
        "gap_px": target,
        "regime": regime,
        "seed": seed,
        "base": kind,
        "base_sha256": base,
        "transfer": transfer,
        "commit": "abc",
        "dirty": False,
        "schema": 2,
        "wall_s": wall_s,
        "ensemble": None if members is None else {"members": len(members), "seeds": members},
    }
    (out / "summary.json").write_text(json.dumps(record))
    (out / "curve.csv").write_text(to_csv(_points(list(accuracies))))


def _cell(root: Path, dqn: dict, bc: dict, scratch: dict, bases: int = 5, seeds: int = 4) -> None:
    """``bases`` x ``seeds`` runs of dqn and bc and as many scratch runs, each kind's runs
    alike (``dqn``, ``bc``, ``scratch``: the keyword arguments of its runs)."""
    for i in range(bases):
        for r in range(seeds):
            s = i * seeds + r
            _run(root, f"a/dqn/base{i}/seed{s}", "dqn", s, base=f"d{i}", **dqn)
            _run(root, f"a/bc/base{i}/seed{s}", "bc", s, base=f"b{i}", **bc)
            _run(root, f"a/scratch/seed{s}", "scratch", s, **scratch)


def test_a_run_is_read_from_its_record_and_its_base_is_its_checkpoint(tmp_path: Path) -> None:
    _run(tmp_path, "misleading/none/120-80/bc/seed9", "dqn", 3, base="sha-x", reach=5000)
    _run(tmp_path, "x/scratch/seed1", "scratch", 1)
    runs = {r.kind: r for r in power_runs.load_power(tmp_path)}
    dqn = runs[BaseKind.DQN]
    assert (dqn.flags, dqn.source_px, dqn.target_px, dqn.seed, dqn.base) == (
        "paper",
        80.0,
        160.0,
        3,
        "sha-x",
    )
    assert dqn.budget == BUDGET and dqn.event("steps_to_reach") == 5000
    assert runs[BaseKind.SCRATCH].base is None and len(dqn.points) == 3


def test_a_summary_that_is_not_an_adaptation_names_its_file(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "summary.json").write_text(json.dumps({"base": "dqn"}))
    with pytest.raises(UsageError, match=r"x/summary.json: not an adaptation record"):
        power_runs.load_power(tmp_path)


def test_the_compute_counts_each_ensemble_unit_once(tmp_path: Path) -> None:
    """Two units of two members (walls 100 s and 50 / 60 s: a resumed member counts its own)
    and a run alone (30 s): 3 units, 100 + 60 + 30 = 190 core-seconds, not the 340 of the
    runs' walls summed; the same seeds in another kind are another unit."""
    _run(tmp_path, "a/dqn/s0", "dqn", 0, base="d", wall_s=100.0, members=(0, 1))
    _run(tmp_path, "a/dqn/s1", "dqn", 1, base="d", wall_s=100.0, members=(0, 1))
    _run(tmp_path, "a/bc/s0", "bc", 0, base="b", wall_s=50.0, members=(0, 1))
    _run(tmp_path, "a/bc/s1", "bc", 1, base="b", wall_s=60.0, members=(0, 1))
    _run(tmp_path, "a/scratch/s0", "scratch", 0, wall_s=30.0)
    runs = power_runs.load_power(tmp_path)
    assert power_runs.compute_cost(runs) == (3, 190.0)
    assert "5 runs in 3 units (an ensemble of up to 2 runs" in power_runs.cost_text(runs)
    assert "no wall time" not in power_runs.cost_text(runs)


def test_a_run_without_a_wall_time_is_counted_and_said(tmp_path: Path) -> None:
    """A member whose wall is NaN adds nothing, whichever member comes first."""
    _run(tmp_path, "a/dqn/s0", "dqn", 0, base="d", wall_s=float("nan"), members=(0, 1))
    _run(tmp_path, "a/dqn/s1", "dqn", 1, base="d", wall_s=100.0, members=(0, 1))
    _run(tmp_path, "a/scratch/s0", "scratch", 0, wall_s=float("nan"))
    runs = power_runs.load_power(tmp_path)
    assert power_runs.compute_cost(runs) == (2, 100.0)
    assert "0.0 core-hours (2 runs have no wall time and count 0)" in power_runs.cost_text(runs)


def test_groups_are_bases_and_every_scratch_run_is_its_own() -> None:
    runs = [
        power_runs.PowerRun("paper", 80.0, 160.0, "p", BaseKind.DQN, s, b, 1, {"auc": a}, ())
        for s, (b, a) in enumerate([("x", 1.0), ("y", 2.0), ("x", 3.0)])
    ]
    got = power_runs.groups(runs, lambda r: r.transfer["auc"])
    assert [g.tolist() for g in got] == [[1.0, 3.0], [2.0]]
    scratch = [dataclasses.replace(r, kind=BaseKind.SCRATCH, base=None) for r in runs]
    assert [g.tolist() for g in power_runs.groups(scratch, lambda r: r.transfer["auc"])] == [
        [1.0],
        [2.0],
        [3.0],
    ]


def test_the_contrast_is_a_minus_b() -> None:
    a, b = [np.full(3, 0.8), np.full(3, 0.9)], [np.full(2, 0.5)] * 3
    value, low, high = power_runs.contrast_ci(a, b, CFG)
    assert value == pytest.approx(0.35) and 0.3 - 1e-9 <= low <= value <= high <= 0.4 + 1e-9


@pytest.mark.parametrize(
    ("dqn", "bc", "expected"),
    [
        ({"settle": 40_000, "reach": 30_000}, {}, Verdict.HOLDS),
        ({}, {"settle": 40_000, "reach": 30_000}, Verdict.FAILS),
        ({"settle": 40_000}, {"settle": 40_000}, Verdict.INCONCLUSIVE),
        ({}, {}, Verdict.INCONCLUSIVE),
    ],
)
def test_dqn_settles_sooner_than_bc(tmp_path: Path, dqn: dict, bc: dict, expected) -> None:
    _cell(tmp_path, dqn, bc, {})
    got = power.settles_sooner(power_runs.load_power(tmp_path), CELL, CFG, RULES, "steps_to_settle")
    assert got.verdict == expected and got.where == "paper, 80 -> 160 px"


def test_settling_sooner_needs_the_share_too(tmp_path: Path) -> None:
    """Both kinds settle in every run, DQN at 20k and BC at 60k: the log-rank says DQN
    sooner but the shares settled by the budget are equal, so not "holds"."""
    _cell(tmp_path, {"settle": 20_000}, {"settle": 60_000}, {})
    got = power.settles_sooner(power_runs.load_power(tmp_path), CELL, CFG, RULES, "steps_to_settle")
    assert got.verdict == Verdict.INCONCLUSIVE and "log-rank p = " in got.measured


def test_claim_2_reads_steps_to_hold_from_the_curves_with_the_old_reading_beside(
    tmp_path: Path,
) -> None:
    """DQN's curves hold 0.95 for the 10 evaluations of 100k steps (ending at 100k), BC's
    never reach it: holds by steps to hold. The records' old settle event says the
    opposite (BC settles at 100k, DQN never): the old verdict, beside, is "does not hold"."""
    high = {"accuracies": (0.5, *([0.95] * 10))}
    _cell(tmp_path, {**high}, {"accuracies": (0.5,) * 11, "settle": 100_000}, {})
    runs = power_runs.load_power(tmp_path)
    assert {r.event("steps_to_hold") for r in runs if r.kind == BaseKind.DQN} == {100_000}
    assert {r.event("steps_to_hold") for r in runs if r.kind == BaseKind.BC} == {None}
    got = power.settles_sooner(runs, CELL, CFG, RULES)
    assert (got.verdict, got.old) == (Verdict.HOLDS, Verdict.FAILS)
    assert got.verdict_text() == "**holds** (old: does not hold)"
    assert "median steps to hold: dqn 100k" in got.measured
    assert "old, from the end of the budget: median steps to settle" in got.measured


def test_a_hold_needs_the_whole_window_where_one_last_evaluation_settled(tmp_path: Path) -> None:
    """Nine evaluations at 0.95 ending at the budget: settled by the end (the old event),
    not held (10 needed): a run stopped there has not shown it holds."""
    late = {"accuracies": (0.5, 0.5, *([0.95] * 9)), "settle": 20_000}
    _run(tmp_path, "a/dqn/seed0", "dqn", 0, base="d0", **late)
    (run,) = power_runs.load_power(tmp_path)
    assert run.event("steps_to_settle") == 20_000 and run.event("steps_to_hold") is None
    assert power_runs.load_power(tmp_path, hold_steps=90_000)[0].event("steps_to_hold") == 100_000


def test_the_direction_is_by_medians_or_by_the_share_beyond_them() -> None:
    early = power.Times.of([10, 20, 30], [100] * 3)
    late = power.Times.of([40, 50, 60], [100] * 3)
    few = power.Times.of([10, None, None], [100] * 3)
    assert power_runs.sooner(early, late) == 1 and power_runs.sooner(late, early) == -1
    assert power_runs.sooner(few, power.Times.of([None] * 3, [100] * 3)) == 1
    assert power_runs.sooner(few, few) == 0


@pytest.mark.parametrize(
    ("bc_curve", "dqn_curve", "expected"),
    [
        ((0.95, 0.5, 0.95, 0.5, 0.95), (0.95, 0.95, 0.95, 0.95, 0.95), Verdict.HOLDS),
        ((0.95, 0.95, 0.95, 0.95, 0.95), (0.95, 0.5, 0.95, 0.5, 0.95), Verdict.FAILS),
        ((0.95, 0.5, 0.95, 0.95, 0.95), (0.95, 0.5, 0.95, 0.95, 0.95), Verdict.INCONCLUSIVE),
    ],
)
def test_bc_is_less_stable(tmp_path: Path, bc_curve, dqn_curve, expected) -> None:
    _cell(
        tmp_path,
        {"reach": 0, "accuracies": dqn_curve},
        {"reach": 0, "accuracies": bc_curve},
        {},
    )
    assert power.less_stable(power_runs.load_power(tmp_path), CELL, CFG, RULES).verdict == expected


def test_stability_with_too_few_runs_that_reached_is_inconclusive(tmp_path: Path) -> None:
    """4 BC runs reached (one base), the rule needs 5 per kind."""
    _cell(tmp_path, {"reach": 0, "accuracies": (0.95, 0.95)}, {}, {})
    _cell(tmp_path / "more", {}, {"reach": 0, "accuracies": (0.95, 0.5)}, {}, bases=1)
    got = power.less_stable(power_runs.load_power(tmp_path), CELL, CFG, RULES)
    assert got.verdict == Verdict.INCONCLUSIVE and got.measured.startswith(
        "runs exposed after reaching 90%: bc 4, dqn 20 (too few); old: runs that reached 90%: "
        "bc 4, dqn 20 (too few)"
    )


def test_relapses_are_read_per_evaluation_of_exposure_with_the_old_count_beside(
    tmp_path: Path,
) -> None:
    """DQN reaches 90% at once and relapses twice in 10 evaluations (0.2 each), BC reaches it
    late and relapses once in 2 (0.5): per run BC relapses less (old: does not hold), per
    evaluation of exposure more (holds)."""
    dqn = (0.95, 0.5, 0.5, *([0.95] * 8))
    bc = (*([0.5] * 8), 0.95, 0.5, 0.95)
    assert relapse_rate(_points(list(dqn)), 0.9) == pytest.approx(0.2)
    assert relapse_rate(_points(list(bc)), 0.9) == pytest.approx(0.5)
    assert relapse_rate(_points([0.5, 0.95]), 0.9) is None  # reached at the last: no exposure
    _cell(tmp_path, {"reach": 0, "accuracies": dqn}, {"reach": 80_000, "accuracies": bc}, {})
    got = power.less_stable(power_runs.load_power(tmp_path), CELL, CFG, RULES)
    assert (got.verdict, got.old) == (Verdict.HOLDS, Verdict.FAILS)
    assert "bc 0.500 (20 runs), dqn 0.200 (20); bc - dqn 0.300 [0.300, 0.300]" in got.measured
    assert "old: relapses per run that reached 90%: bc 1.00 (20 runs), dqn 2.00" in got.measured


@pytest.mark.parametrize(
    ("dqn_auc", "expected"),
    [(0.7, Verdict.HOLDS), (0.3, Verdict.FAILS), (0.5, Verdict.INCONCLUSIVE)],
)
def test_a_dqn_base_beats_scratch(tmp_path: Path, dqn_auc: float, expected) -> None:
    _cell(tmp_path, {"auc": dqn_auc}, {}, {"auc": 0.5})
    got = power.beats_scratch(power_runs.load_power(tmp_path), CELL, CFG)
    assert got.verdict == expected
    assert got.measured.startswith(f"AUC dqn - scratch {dqn_auc - 0.5:.2f}")


def _bases(bc: list, dqn: list, episodes: tuple[int, int] = (3200, 90_000)):
    return [
        power_runs.BaseTimes(BaseKind(kind), "paper", 80.0, s, e, budget)
        for kind, values, budget in (("bc", bc, episodes[0]), ("dqn", dqn, episodes[1]))
        for s, e in enumerate(values)
    ]


@pytest.mark.parametrize(
    ("bc", "dqn", "expected"),
    [
        ([2400] * 5, [40_000, 41_000, 42_000, 43_000, 44_000], Verdict.HOLDS),
        ([2400] * 5, [None] * 5, Verdict.HOLDS),
        ([6000] * 5, [40_000, 41_000, 42_000, 43_000, 44_000], Verdict.INCONCLUSIVE),
        ([None] * 5, [40_000] * 5, Verdict.FAILS),
        ([None] * 5, [None] * 5, Verdict.INCONCLUSIVE),
        ([2400, 2400, None, None, None], [40_000] * 5, Verdict.FAILS),
    ],
)
def test_bc_learns_the_original_task_far_faster(bc, dqn, expected) -> None:
    got = power.learns_far_faster(_bases(bc, dqn, (90_000, 90_000)), "paper", 80.0, RULES)
    assert got.verdict == expected and got.where == "paper, 80 px (bases)"


def test_the_kept_bases_read_as_censored_times() -> None:
    bases = power_runs.load_bases(Path("checkpoints/family-v2/bases"))
    assert len(bases) == 40
    cells = {(b.kind, b.flags, b.source_px) for b in bases}
    assert len(cells) == 8 and {b.seed for b in bases} == set(range(5))
    assert all(b.episodes > 0 for b in bases)
    assert all(b.episodes_to_reach is None or 0 <= b.episodes_to_reach <= b.episodes for b in bases)


def test_a_cell_table_gives_the_medians_log_ranks_and_bootstrap_rows(tmp_path: Path) -> None:
    _cell(
        tmp_path,
        {"settle": 40_000, "reach": 30_000, "collisions": 50, "forgetting": 0.25},
        {"reach": 50_000},
        {},
        bases=2,
        seeds=2,
    )
    text = power_tables.cell_table(power_runs.load_power(tmp_path), CELL, CFG)
    assert "#### paper, 80 -> 160 px" in text
    # every run at one step: the survival's CI is undefined past it, so the median's upper
    # bound is "beyond" (survival.kaplan_meier bounds an undefined CI by [0, 1])
    never = "beyond [beyond, beyond] (0/4)"  # the curves (0.3, 0.5, 0.7) never hold
    assert (
        f"| dqn | 4 (2) | 0 of 2 (2 unknown) | 30k [30k, beyond] (4/4) | {never} "
        "| 40k [40k, beyond] (4/4) |" in text
    )
    assert (
        f"| bc | 4 (2) | 0 of 2 (2 unknown) | 50k [50k, beyond] (4/4) | {never} | {never} |" in text
    )
    assert "| log-rank p | steps to hold | old: steps to settle |" in text
    assert "| share held | 0.00 [0.00, 0.00] |" in text
    assert "| scratch | 4 (4) | – | beyond [beyond, beyond] (0/4) |" in text
    assert "| collisions per 1,000 training steps | 0.50 [0.50, 0.50] | 0.00 [0.00, 0.00] |" in text
    assert "| forgetting (source rule) | 0.250 [0.250, 0.250] | – | – |" in text
    assert "| dqn vs scratch |" in text and "| dqn vs bc |" in text


def test_the_pilot_reads_as_twenty_scratch_runs_in_four_cells() -> None:
    runs = power_runs.load_power(Path("results/family-pilot"))
    assert len(runs) == 20 and {r.kind for r in runs} == {BaseKind.SCRATCH}
    assert power_runs.cells(runs) == [
        ("none", 80.0, 160.0),
        ("none", 160.0, 80.0),
        ("paper", 80.0, 160.0),
        ("paper", 160.0, 80.0),
    ]
    assert all(r.budget == 1_000_000 for r in runs)
    text = power_tables.to_markdown(runs, [], CFG)
    assert text.count("#### ") == 4 and "| scratch | 5 (5) |" in text


def test_the_mean_curve_bands_resample_bases_then_seeds(tmp_path: Path) -> None:
    """Two bases, each two seeds of one curve: base 0 at 0.2 / 0.4, base 1 at 0.6 / 0.8. The
    mean is 0.4 / 0.6 at every point; the band is the two-level one (drawing base 0 twice
    gives its curve, so the band reaches 0.2 and 0.6 at the first point, not the mean of a
    bootstrap over the four runs alone); runs evaluated at other steps are refused."""
    for i, accs in enumerate(((0.2, 0.4, 0.4), (0.6, 0.8, 0.8))):
        for r in range(2):
            _run(
                tmp_path, f"dqn/base{i}/seed{2 * i + r}", "dqn", 2 * i + r, f"d{i}", accuracies=accs
            )
    runs = power_runs.load_power(tmp_path)
    steps, mean, low, high = power_runs.mean_curve(runs, CFG)
    np.testing.assert_array_equal(steps, [0, 50_000, 100_000])
    np.testing.assert_allclose(mean, [0.4, 0.6, 0.6])
    np.testing.assert_allclose([low[0], high[0]], [0.2, 0.6])
    np.testing.assert_allclose(high - low, [0.4, 0.4, 0.4])
    cut = dataclasses.replace(runs[0], points=runs[0].points[:2])  # stopped at 50k
    np.testing.assert_array_equal(power_runs.mean_curve([cut, *runs[1:]], CFG)[0], [0, 50_000])
    other = dataclasses.replace(runs[0], points=tuple(_points([0.1, 0.2, 0.3, 0.4])))
    with pytest.raises(ValueError, match="different steps"):  # 0, 33,333, ...
        power_runs.mean_curve([other, *runs[1:]], CFG)


def test_the_regime_ablation_compares_each_regime_with_no_demonstrations(tmp_path: Path) -> None:
    """dqn in one cell: the headline (policy+expert, 2 bases x 4 seeds, AUC 0.8, 50
    collisions) is cut to the first 2 seeds of each base, as the ablation's regimes have
    (policy: AUC 0.5, 100 collisions, settles at 40k; random+expert: AUC 0.6); each regime
    minus policy is the difference of its means, with the log-rank p against policy."""
    for i in range(2):
        for r in range(4):
            _run(tmp_path, f"pe/b{i}/s{r}", "dqn", 4 * i + r, f"d{i}", auc=0.8, collisions=50)
        for r in range(2):
            s = 2 * i + r
            _run(
                tmp_path,
                f"p/b{i}/s{r}",
                "dqn",
                s,
                f"d{i}",
                auc=0.5,
                collisions=100,
                settle=40_000,
                regime="policy",
            )
            _run(tmp_path, f"re/b{i}/s{r}", "dqn", s, f"d{i}", auc=0.6, regime="random+expert")
    _run(tmp_path, "scratch/s0", "scratch", 0)  # the headline's scratch: not in the ablation
    runs = power_runs.load_power(tmp_path)
    assert power_tables.ablation_cells(runs) == [(CELL, "dqn")]
    by = power_tables.ablation_runs(runs, CELL, "dqn")
    assert {g: len(v) for g, v in by.items()} == {
        "policy": 4,
        "policy+expert": 4,
        "random+expert": 4,
    }
    assert sorted(r.seed for r in by["policy+expert"]) == [0, 1, 4, 5]
    text = power_tables.ablation_table(runs, CELL, "dqn", CFG)
    assert text.startswith("#### Regime ablation: paper, 80 -> 160 px, dqn")
    assert "| policy | 4 (2) | 40k [40k, beyond] (4/4) | 0.500 [0.500, 0.500] |" in text
    assert (
        "| policy+expert | 4 (2) | beyond [beyond, beyond] (0/4) | 0.800 [0.800, 0.800] |" in text
    )
    row = next(line for line in text.splitlines() if line.startswith("| policy+expert - policy"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "–" and cells[2].startswith("log-rank p = ")
    assert cells[3] == "0.300 [0.300, 0.300]" and cells[5] == "-0.50 [-0.50, -0.50]"
    assert "| random+expert - policy |" in text and "| policy - policy" not in text
    assert "#### Regime ablation" in power_tables.to_markdown(runs, [], CFG)


def test_the_kept_bases_carry_their_accuracy_learnt_flag_and_checkpoint() -> None:
    """The flag agrees with ``bases.csv``; the SHA-256 is the checkpoint's (runs name it)."""
    root = Path("checkpoints/family-v2/bases")
    bases = power_runs.load_bases(root)
    rows = (root / "bases.csv").read_text().splitlines()[1:]
    table = {}
    for row in rows:
        kind, flags, source, seed, accuracy, *_, learnt, _shipped = row.split(",")
        table[(kind, flags, float(source), int(seed))] = (float(accuracy), learnt == "True")
    assert len(table) == 40 and sum(v[1] for v in table.values()) == 20
    for b in bases:
        assert table[(str(b.kind), b.flags, b.source_px, b.seed)] == (b.accuracy, b.learnt)
    b = bases[0]
    folder = root / b.flags / f"gap{b.source_px:g}" / str(b.kind) / f"seed{b.seed}"
    assert b.sha256 == file_sha256(folder / "model.zip")


def test_a_cell_flags_the_bases_that_have_not_learnt_their_rule(tmp_path: Path) -> None:
    _cell(tmp_path, {}, {}, {}, bases=2, seeds=2)
    runs = power_runs.load_power(tmp_path)
    bases = [
        power_runs.BaseTimes(BaseKind.DQN, "paper", 80.0, 0, None, 1, 0.95, True, "d0"),
        power_runs.BaseTimes(BaseKind.DQN, "paper", 80.0, 1, None, 1, 0.85, False, "d1"),
        power_runs.BaseTimes(BaseKind.BC, "paper", 80.0, 0, None, 1, 0.95, True, "b0"),
        power_runs.BaseTimes(BaseKind.BC, "paper", 80.0, 1, None, 1, 0.91, True, "b1"),
    ]
    text = power_tables.cell_table(runs, CELL, CFG, bases)
    assert "| dqn | 4 (2) | 1 of 2 | " in text and "| bc | 4 (2) | 2 of 2 | " in text
    assert "| scratch | 4 (4) | – | " in text
    flagged = power_tables.unlearnt_text(runs, bases)
    assert flagged.endswith("paper, 80 -> 160 px: dqn 1 of 2.")
    assert power_tables.unlearnt_text(runs, bases[:0]).endswith(
        "paper, 80 -> 160 px: dqn 0 of 2 (2 unknown), bc 0 of 2 (2 unknown)."
    )
    learnt = [dataclasses.replace(b, learnt=True) for b in bases]
    assert power_tables.unlearnt_text(runs, learnt) == ""
    text = power_tables.to_markdown(runs, bases, CFG)
    assert "Flagged" in text
    assert "| dqn | paper | 80 px | 0.950 / 0.850* | 1 of 2 |" in text
    assert "| bc | paper | 80 px | 0.950 / 0.910 | 2 of 2 |" in text


def test_holm_steps_down_as_worked_by_hand() -> None:
    """m = 4, alpha 0.05: 0.01 <= 0.0125, 0.015 <= 0.0167, 0.03 > 0.025 stops; 0.04 kept."""
    assert clustered.holm([0.03, 0.01, 0.04, 0.015], 0.05) == [False, True, False, True]
    assert clustered.holm_threshold([0.03, 0.01, 0.04, 0.015], 0.05, 0) == pytest.approx(0.025)
    assert clustered.holm([0.2], 0.05) == [False]


def test_the_permutation_test_moves_whole_groups_and_counts_every_split() -> None:
    """Sides of 2 groups against 2: 6 splits; the observed one and its mirror are the most
    extreme, so p = 2/6; moving runs one by one (4 against 4 single runs) gives 2/70."""
    a, b = [[3.0, 3.0], [3.0, 3.0]], [[0.0, 0.0], [0.0, 0.0]]

    def mean_difference(x, y):
        return float(np.mean(x) - np.mean(y))

    assert clustered.permutation_p(a, b, mean_difference) == pytest.approx(2 / 6)
    singles = [[v] for g in a for v in g], [[v] for g in b for v in g]
    assert clustered.permutation_p(*singles, mean_difference) == pytest.approx(2 / 70)
    assert clustered.smallest_p(2, 2) == pytest.approx(2 / 6)
    assert clustered.smallest_p(5, 5) == pytest.approx(2 / 252)
    assert clustered.smallest_p(5, 20) == pytest.approx(1 / 20_001)  # random splits
    random = clustered.Permutation(max_exact=1, draws=999)
    assert clustered.permutation_p(*singles, mean_difference, random) == pytest.approx(
        2 / 70, abs=0.012
    )


def test_a_planted_base_effect_is_small_over_runs_and_not_over_bases() -> None:
    """Two of five DQN bases are good (their 4 seeds each at 0.9), the rest and every BC
    base at 0.5: over runs moved one by one (20 against 20) p = 0.0033; with the bases as
    units 2 of 10 groups are high, p = 2 * C(8, 3) / C(10, 5) = 0.44; a "holds" by the
    run-level reading becomes inconclusive, not rejected by Holm even in a family of one."""

    def mean_difference(x, y):
        return float(np.mean(x) - np.mean(y))

    dqn = [[0.9] * 4] * 2 + [[0.5] * 4] * 3
    bc = [[0.5] * 4] * 5
    runs_dqn, runs_bc = [[v] for g in dqn for v in g], [[v] for g in bc for v in g]
    assert clustered.permutation_p(runs_dqn, runs_bc, mean_difference) < 0.005
    assert clustered.permutation_p(dqn, bc, mean_difference) == pytest.approx(2 * 56 / 252)
    claim = power.Judged(
        "planted",
        "x",
        "run-level: holds",
        Verdict.HOLDS,
        Verdict.HOLDS,
        (dqn, bc, mean_difference, (0.16, 0.05, 0.27)),
    )
    (judged,) = power.with_bases_as_units([claim], RULES)
    assert (judged.verdict, judged.old) == (Verdict.INCONCLUSIVE, Verdict.HOLDS)
    assert "p = 0.444" in judged.measured and "(not rejected by Holm)" in judged.measured


def test_a_design_of_5_bases_against_5_cannot_decide_18_claims_before_any_run() -> None:
    """The power study's claims 2 and 3: 252 splits, smallest p 0.0079 above Holm's first
    threshold 0.05 / 18; 7 bases against 7 could (5.8e-4)."""
    first = RULES.alpha / 18
    assert clustered.smallest_p(5, 5) > first
    assert clustered.smallest_p(7, 7) < first


def test_claims_of_an_undecidable_design_say_so_whatever_the_runs_show(tmp_path: Path) -> None:
    """DQN's curves hold and BC's never do in every run (claim 2 holds by rule 1), but
    with 5 bases against 5 in a family of 18 the verdict is "cannot decide at this design"."""
    _cell(tmp_path, {"accuracies": (0.5, *([0.95] * 10))}, {"accuracies": (0.5,) * 11}, {})
    claim = power.settles_sooner(power_runs.load_power(tmp_path), CELL, CFG, RULES)
    assert claim.verdict == Verdict.HOLDS
    filler = [power.Judged("other", "x", "y", Verdict.INCONCLUSIVE)] * 17
    judged = power.with_bases_as_units([claim, *filler], RULES)[0]
    assert judged.verdict == Verdict.INCONCLUSIVE
    assert "p = 0.00794" in judged.measured and "(cannot decide at this design)" in judged.measured
    alone = power.with_bases_as_units([claim], RULES)[0]  # a family of one: 0.0079 < 0.05
    assert alone.verdict == Verdict.HOLDS


CELL2 = ("none", 80.0, 160.0)
HOLDING = (0.5, *([0.95] * 10))  # held for the 10 evaluations of 100k steps, ending at 100k


def _two_cells(root: Path) -> list:
    """Two cells of 5 bases x 4 seeds a kind: in ``paper`` DQN holds and BC never does, in
    ``none`` the reverse; BC's runs and scratch's differ in AUC there (0.6 against 0.5)."""
    _cell(root / "p", {"accuracies": HOLDING}, {"accuracies": (0.5,) * 11}, {})
    _cell(
        root / "n",
        {"accuracies": (0.5,) * 11, "cell": CELL2},
        {"accuracies": HOLDING, "cell": CELL2, "auc": 0.6},
        {"cell": CELL2, "auc": 0.5},
    )
    return power_runs.load_power(root)


def test_every_cell_is_judged_by_its_own_runs(tmp_path: Path) -> None:
    """Claims 2-4 of each cell read that cell's runs only, kind by kind, in a family of six:
    5 bases against 5 can reach Holm's first threshold there (2/252 < 0.05/6)."""
    judged = power.judge(_two_cells(tmp_path), [], CFG, RULES)
    assert [(j.claim, j.where) for j in judged] == [
        (power.SETTLES, "none, 80 -> 160 px"),
        (power.STABLE, "none, 80 -> 160 px"),
        (power.BEATS, "none, 80 -> 160 px"),
        (power.SETTLES, "paper, 80 -> 160 px"),
        (power.STABLE, "paper, 80 -> 160 px"),
        (power.BEATS, "paper, 80 -> 160 px"),
    ]
    settles_none, stable_none, beats_none, settles_paper, stable_paper, _ = judged
    assert (settles_none.verdict, settles_none.old) == (Verdict.FAILS, Verdict.INCONCLUSIVE)
    assert (settles_paper.verdict, settles_paper.old) == (Verdict.HOLDS, Verdict.INCONCLUSIVE)
    assert "median steps to hold: dqn beyond [beyond, beyond] (0/20), bc 100k" in (
        settles_none.measured
    )
    assert "p = 0.00794, Holm's threshold 0.00833" in settles_none.measured
    assert "p = 0.00794, Holm's threshold 0.01," in settles_paper.measured
    assert stable_none.measured.startswith("runs exposed after reaching 90%: bc 20, dqn 0 (too")
    assert stable_paper.measured.startswith("runs exposed after reaching 90%: bc 0, dqn 20 (too")
    assert (stable_none.claim, stable_none.old) == (power.STABLE, Verdict.INCONCLUSIVE)
    assert ", bc vs scratch 4.24e-10;" in beats_none.measured  # the cell's BC runs are read
    assert beats_none.measured.startswith("AUC dqn - scratch 0.00 [0.00, 0.00]")


def test_a_verdict_without_an_old_reading_is_bold_alone() -> None:
    assert power.Judged("c", "w", "m", Verdict.HOLDS).verdict_text() == "**holds**"


def test_a_median_reads_in_thousands_with_every_bound() -> None:
    km = power.kaplan_meier(power.Times.of([1500] * 10 + [3400] * 6 + [6000] * 4, [9000] * 20))
    assert power.km_text(km) == "2k [2k, 3k] (20/20)"  # 1.5k rounds to even; the bound 3.4k
    assert power.km_text(km, 1, "") == "1,500 [1,500, 3,400] (20/20)"


def test_claim_2_needs_the_shares_whole_ci_beyond_zero(tmp_path: Path) -> None:
    """DQN holds in every run from 90k; BC from 100k in every run of 3 bases and in none of 2.
    The log-rank says DQN sooner, but drawing only BC's holding bases makes the share's
    difference 0, so its CI's low end is 0: inconclusive, not "holds". The mirror (BC the
    one that holds early everywhere) is inconclusive, not "does not hold"."""
    early = (0.95,) * 11  # held from the first evaluation: the event at 90k
    for i in range(5):
        for r in range(4):
            s = i * 4 + r
            partial = HOLDING if i < 3 else (0.5,) * 11
            _run(tmp_path / "a", f"x/dqn/{s}", "dqn", s, base=f"d{i}", accuracies=early)
            _run(tmp_path / "a", f"x/bc/{s}", "bc", s, base=f"b{i}", accuracies=partial)
            _run(tmp_path / "m", f"x/dqn/{s}", "dqn", s, base=f"d{i}", accuracies=partial)
            _run(tmp_path / "m", f"x/bc/{s}", "bc", s, base=f"b{i}", accuracies=early)
    got = power.settles_sooner(power_runs.load_power(tmp_path / "a"), CELL, CFG, RULES)
    assert "median steps to hold: dqn 90k" in got.measured
    p = float(got.measured.split("log-rank p = ")[1].split(";")[0])
    assert p < RULES.alpha and got.verdict == Verdict.INCONCLUSIVE
    assert "share held dqn - bc 0.40 [0.00, " in got.measured
    mirror = power.settles_sooner(power_runs.load_power(tmp_path / "m"), CELL, CFG, RULES)
    p = float(mirror.measured.split("log-rank p = ")[1].split(";")[0])
    assert p < RULES.alpha and mirror.verdict == Verdict.INCONCLUSIVE
    assert "share held dqn - bc -0.40 [-" in mirror.measured
    assert mirror.measured.split("; old")[0].endswith("0.00]")


def test_the_base_level_log_rank_is_zero_without_events_or_without_spread(tmp_path) -> None:
    """No event on either side, or every event at one step (no variance): 0, not NaN."""
    _cell(tmp_path / "none", {}, {}, {}, bases=1, seeds=2)
    _cell(tmp_path / "one", {"accuracies": HOLDING}, {"accuracies": HOLDING}, {}, bases=1, seeds=2)
    for root in ("none", "one"):
        runs = power_runs.load_power(tmp_path / root)
        dqn = [r for r in runs if r.kind == BaseKind.DQN]
        bc = [r for r in runs if r.kind == BaseKind.BC]
        assert power._logrank_statistic(dqn, bc) == 0.0
    early = tmp_path / "early"
    _cell(early, {"accuracies": (0.95,) * 11}, {"accuracies": HOLDING}, {}, bases=1, seeds=2)
    runs = power_runs.load_power(early)
    dqn = [r for r in runs if r.kind == BaseKind.DQN]
    bc = [r for r in runs if r.kind == BaseKind.BC]
    assert abs(power._logrank_statistic(dqn, bc)) > 1.0


def test_the_old_reading_of_claim_2_is_the_same_claim(tmp_path: Path) -> None:
    _cell(tmp_path, {"settle": 40_000, "reach": 30_000}, {}, {})
    old = power.settles_sooner(power_runs.load_power(tmp_path), CELL, CFG, RULES, "steps_to_settle")
    assert (old.claim, old.where, old.old, old.test) == (
        power.SETTLES,
        "paper, 80 -> 160 px",
        None,
        None,
    )


def _holds_in_the_cell(got: power.Judged, claim: str) -> None:
    """``got`` is ``claim`` in ``CELL``, holding by the new rule and by the old."""
    want = (claim, "paper, 80 -> 160 px", Verdict.HOLDS, Verdict.HOLDS)
    assert (got.claim, got.where, got.verdict, got.old) == want


def _pooled(groups: list[list]) -> list:
    return [r for g in groups for r in g]


def test_stability_with_exactly_the_runs_it_needs_is_judged(tmp_path: Path) -> None:
    """5 BC runs exposed (one base of 5 seeds), the rule's minimum: judged, not "too few";
    the base-level statistic is BC's mean relapse rate minus DQN's (0.5 - 0)."""
    _cell(tmp_path, {"reach": 0, "accuracies": (0.95,) * 3}, {}, {})
    _cell(tmp_path / "bc", {}, {"reach": 0, "accuracies": (0.95, 0.5, 0.95)}, {}, bases=1, seeds=5)
    runs = [r for r in power_runs.load_power(tmp_path) if r.kind != BaseKind.SCRATCH]
    got = power.less_stable(runs, CELL, CFG, RULES)
    assert "(too few)" not in got.measured and got.measured.startswith(
        "relapses per evaluation after first reaching 90%: bc 0.500 (5 runs), dqn 0.000 (20)"
    )
    assert "old: relapses per run that reached 90%: bc 1.00 (5 runs), dqn 0.00 (20)" in got.measured
    _holds_in_the_cell(got, power.STABLE)
    bc_groups, dqn_groups, difference, ci = got.test
    assert (len(bc_groups), len(dqn_groups)) == (1, 5) and ci == (0.5, 0.5, 0.5)
    bc_runs, dqn_runs = _pooled(bc_groups), _pooled(dqn_groups)
    assert difference(bc_runs, dqn_runs) == pytest.approx(0.5)
    assert difference(dqn_runs, bc_runs) == pytest.approx(-0.5)


def test_claim_4_says_each_event_and_counts_the_bases_training(tmp_path: Path) -> None:
    """DQN AUC 0.7 against scratch 0.5, every run holding from 100k (the base trained 50,000
    steps first): the text gives both events' log-rank ps for DQN and BC against scratch,
    the old one labelled, then the total time; the base-level statistic is DQN's mean AUC
    minus scratch's."""
    held = {"accuracies": HOLDING}
    _cell(tmp_path, {"auc": 0.7, **held}, {**held}, {"auc": 0.5, **held})
    got = power.beats_scratch(power_runs.load_power(tmp_path), CELL, CFG)
    assert got.measured == (
        "AUC dqn - scratch 0.20 [0.20, 0.20]; log-rank p of steps to hold: dqn vs scratch 1, "
        "bc vs scratch 1; old, log-rank p of steps to settle: dqn vs scratch 1, bc vs scratch 1; "
        "total time to hold (the base's 50,000 training steps counted): DQN base 150,000, "
        "scratch 100,000: scratch sooner"
    )
    _holds_in_the_cell(got, power.BEATS)
    dqn_groups, scratch_groups, difference, ci = got.test
    assert (len(dqn_groups), len(scratch_groups)) == (5, 20)
    assert ci == pytest.approx((0.2, 0.2, 0.2))
    dqn_runs, scratch_runs = _pooled(dqn_groups), _pooled(scratch_groups)
    assert difference(dqn_runs, scratch_runs) == pytest.approx(0.2)


def test_claim_1_needs_both_kinds_and_fails_at_equal_medians() -> None:
    assert power.learns_far_faster(_bases([], [40_000] * 5), "paper", 80.0, RULES) is None
    assert power.learns_far_faster(_bases([2400] * 5, []), "paper", 80.0, RULES) is None
    equal = power.learns_far_faster(
        _bases([40_000] * 5, [40_000] * 5, (90_000,) * 2), "paper", 80.0, RULES
    )
    assert equal.verdict == Verdict.FAILS and equal.claim == power.FAST
    assert equal.measured == (
        "median episodes to 90%: bc 40,000 [40,000, beyond] (5/5), dqn 40,000 [40,000, beyond] "
        "(5/5); log-rank p = 1"
    )


def test_claim_1_is_judged_per_mode_and_source_by_the_rules_given() -> None:
    """Two modes of bases: each judged on its own; a stricter ``far`` turns a holds into
    inconclusive (2,400 is below 40,000 / 10 but not below 40,000 / 20)."""
    bases = _bases([2400] * 5, [40_000] * 5, (90_000,) * 2)
    bases += [dataclasses.replace(b, flags="none", episodes_to_reach=None) for b in bases]
    judged = power.judge([], bases, CFG, RULES)
    assert [(j.where, j.verdict) for j in judged] == [
        ("none, 80 px (bases)", Verdict.INCONCLUSIVE),
        ("paper, 80 px (bases)", Verdict.HOLDS),
    ]
    strict = power.judge([], bases, CFG, dataclasses.replace(RULES, far=20.0))
    assert strict[1].verdict == Verdict.INCONCLUSIVE


def test_rule_2_reads_every_claim_after_one_without_a_test_by_the_rules_design() -> None:
    """A claim without a test first (kept as it is), then two with tests: both judged, each
    text with the design's smallest p (random splits: at least 1 / (1 + draws)), and the
    detectable effect from the CI's width at Holm's first threshold and the rules' power."""

    def mean_difference(x, y):
        return float(np.mean(x) - np.mean(y))

    good = [[0.9] * 2] * 4, [[0.1] * 2] * 4
    plain = power.Judged("none", "x", "nothing to test", Verdict.INCONCLUSIVE)
    holds = power.Judged(
        "a", "x", "m", Verdict.HOLDS, None, (*good, mean_difference, (0.8, 0.6, 1.0))
    )
    flat = power.Judged(
        "b", "x", "m", Verdict.INCONCLUSIVE, None, (*good, mean_difference, (0.8, 0.8, 0.8))
    )
    design = clustered.Permutation(max_exact=10, draws=9, seed=1)
    rules = dataclasses.replace(RULES, permutation=design, power=0.9)
    out = power.with_bases_as_units([plain, holds, flat], rules)
    assert out[0] == plain and len(out) == 3
    p = clustered.permutation_p(*good, mean_difference, design)
    assert p * 10 == pytest.approx(round(p * 10)) and f"p = {p:.3g}," in out[1].measured
    se = 0.4 / (2 * 1.959963984540054)
    effect = clustered.detectable(se, 0.05 / 3, 0.9)
    assert f"smallest attainable p 0.1, detectable effect {effect:.3g}" in out[1].measured
    assert out[2].measured.endswith(
        "detectable effect undefined (no spread) (cannot decide at this design)"
    )
    alone = power.with_bases_as_units([holds], RULES)[0]
    effect_alone = clustered.detectable(se, 0.05, 0.8)
    assert f"detectable effect {effect_alone:.3g}" in alone.measured
    assert alone.verdict == Verdict.HOLDS and alone.measured.endswith(f"{effect_alone:.3g}")


def test_an_inconclusive_claim_rejected_by_holm_gives_no_reason() -> None:
    def mean_difference(x, y):
        return float(np.mean(x) - np.mean(y))

    good = [[0.9] * 2] * 4, [[0.1] * 2] * 4
    claim = power.Judged(
        "a", "x", "m", Verdict.INCONCLUSIVE, None, (*good, mean_difference, (0.8, -0.1, 1.0))
    )
    (out,) = power.with_bases_as_units([claim], RULES)
    assert out.verdict == Verdict.INCONCLUSIVE and out.measured.endswith(")") is False
