"""The intervention statistics (analysis/intervention_effects.py): planted effects, and none."""

from __future__ import annotations

import json

import numpy as np
import pytest

from intersection_adapt.analysis import intervention_effects as iv
from intersection_adapt.analysis import intervention_stats as ivs
from intersection_adapt.vocab import Ladder, Verdict

BUDGET = 1000.0


def _ladder(effect_share: float, noise: float, seed: int = 0, bases: int = 5, seeds: int = 20):
    """Runs of one ladder: levels 0..4 (dose = level), base intercepts, a planted effect of
    ``effect_share`` of the budget over the whole ladder."""
    rng = np.random.default_rng(seed)
    level = np.tile(np.repeat(np.arange(5.0), seeds), bases)
    base = np.repeat(np.arange(bases), 5 * seeds)
    intercept = rng.uniform(200, 500, bases)[base]
    cost = intercept + effect_share * BUDGET * level / 4 + rng.normal(0, noise, level.size)
    return level, level.copy(), cost, base


def test_the_fixed_effect_slope_is_least_squares_with_one_intercept_per_base() -> None:
    rng = np.random.default_rng(3)
    base = np.repeat(np.arange(4), 6)
    dose, cost = rng.normal(size=24), rng.normal(size=24)
    design = np.column_stack([dose, (base[:, None] == np.arange(4)).astype(float)])
    expected = np.linalg.lstsq(design, cost, rcond=None)[0][0]
    assert ivs.fixed_effect_slope(cost, base, dose) == pytest.approx(expected)
    # a slope shared by every base, whatever the intercepts
    assert ivs.fixed_effect_slope(3.0 * dose + 10 * base, base, dose) == pytest.approx(3.0)


def test_a_planted_rise_holds_and_its_effect_is_recovered() -> None:
    level, dose, cost, base = _ladder(0.20, noise=40.0)
    res = iv.analyse_ladder(
        Ladder.VALUE, "c", level, dose, cost, base, [False] * cost.size, BUDGET, resamples=500
    )
    assert res.verdict == Verdict.HOLDS
    assert res.effect[1] < 0.20 < res.effect[2]
    assert res.permutation_p < 0.01


def test_no_effect_does_not_hold_and_a_noisy_null_is_not_holds() -> None:
    level, dose, cost, base = _ladder(0.0, noise=10.0)
    none = np.zeros(cost.size, bool)
    tight = iv.analyse_ladder(
        Ladder.ADVANTAGE, "c", level, dose, cost, base, none, BUDGET, resamples=500
    )
    assert tight.verdict == Verdict.FAILS
    assert tight.permutation_p > 0.05
    level, dose, cost, base = _ladder(0.0, noise=400.0, seed=1)
    noisy = iv.analyse_ladder(
        Ladder.ADVANTAGE, "c", level, dose, cost, base, none, BUDGET, resamples=500
    )
    assert noisy.verdict == Verdict.INCONCLUSIVE


def test_a_falling_cost_does_not_hold_for_a_rise_and_holds_for_shrinking() -> None:
    level, dose, cost, base = _ladder(-0.20, noise=40.0)
    none = np.zeros(cost.size, bool)
    rise = iv.analyse_ladder(
        Ladder.VALUE, "c", level, dose, cost, base, none, BUDGET, resamples=500
    )
    assert rise.verdict == Verdict.FAILS
    shrink = iv.analyse_ladder(
        Ladder.SHRINK, "c", 1.0 - level / 5, dose, cost, base, none, BUDGET, resamples=500
    )
    assert shrink.verdict == Verdict.HOLDS
    assert shrink.permutation_p < 0.01


def test_a_censored_base_cannot_fail_a_rise() -> None:
    level, dose, cost, base = _ladder(0.0, noise=10.0)
    censored = level == 0
    res = iv.analyse_ladder(
        Ladder.VALUE, "c", level, dose, cost, base, censored, BUDGET, resamples=500
    )
    assert res.base_censored == 1.0
    assert res.verdict == Verdict.INCONCLUSIVE


def test_the_contrast_recovers_a_planted_difference() -> None:
    rng = np.random.default_rng(5)
    base = np.repeat(np.arange(5), 20)
    a = 300 + 50 * base + rng.normal(0, 20, base.size)
    b = a - 100 + rng.normal(0, 20, base.size)
    v, lo, hi = iv.contrast_ci(a, b, base, base, BUDGET, resamples=500)
    assert lo < 0.1 < hi and v == pytest.approx(0.1, abs=0.02)


@pytest.mark.parametrize(
    ("value", "advantage", "cause"),
    [
        (Verdict.HOLDS, Verdict.HOLDS, Verdict.HOLDS),
        (Verdict.FAILS, Verdict.HOLDS, Verdict.ACTION_GAP),
        (Verdict.HOLDS, Verdict.FAILS, Verdict.VALUE_PART),
        (Verdict.FAILS, Verdict.FAILS, Verdict.FAILS),
        (Verdict.INCONCLUSIVE, Verdict.HOLDS, Verdict.INCONCLUSIVE),
        (Verdict.FAILS, Verdict.INCONCLUSIVE, Verdict.INCONCLUSIVE),
    ],
)
def test_the_causal_verdict_table(value, advantage, cause) -> None:
    assert iv.causal_verdict(value, advantage) == cause


def test_a_ladder_over_cells_needs_every_cell_to_agree() -> None:
    assert iv.ladder_over_cells([Verdict.HOLDS, Verdict.HOLDS]) == Verdict.HOLDS
    assert iv.ladder_over_cells([Verdict.FAILS, Verdict.FAILS]) == Verdict.FAILS
    assert iv.ladder_over_cells([Verdict.HOLDS, Verdict.FAILS]) == Verdict.INCONCLUSIVE
    assert iv.ladder_over_cells([]) == Verdict.INCONCLUSIVE


def _write_grid_folder(folder, value_levels, extra_cost, run_row, settings, seed: int) -> None:
    """A grid interventions folder: 4 bases, each with the untouched base, ``value_levels``,
    advantage 10 / 20 / 40, a head reset and shrink 0.8 / 0.5, 12 runs per variant;
    ``extra_cost(ladder, level)`` is the planted cost, ``run_row(i, t, cost)`` a run's CSV row,
    ``settings`` the record's."""
    rng = np.random.default_rng(seed)
    variants, runs = [], []
    ladders = [
        ("base", 0.0),
        *(("value", c) for c in value_levels),
        *(("advantage", e) for e in (10, 20, 40)),
        ("head", 0.0),
        *(("shrink", lam) for lam in (0.8, 0.5)),
    ]
    for b in range(4):
        for ladder, level in ladders:
            i = len(variants)
            value = level**2 if ladder == "value" else 0.0
            adv = level**2 if ladder == "advantage" else 0.0
            variants.append(f"{i},{b},{ladder},{level},{value},{adv}")
            for t in range(12):
                noise = rng.normal(0, 1)
                runs.append(run_row(i, t, b, noise, extra_cost(ladder, level)))
    (folder / "variants.csv").write_text(
        "variant,base,ladder,level,original_value,original_advantage\n" + "\n".join(variants)
    )
    (folder / "runs.csv").write_text(
        "variant,regime,retrain_seed,epi,epi_censored,final_accuracy,auc\n" + "\n".join(runs)
    )
    (folder / "run.json").write_text(json.dumps({"settings": settings}))


def _write_study(folder, advantage_effect: float) -> None:
    """A study folder whose advantage ladder has a planted effect and whose value ladder none
    (costs: episodes to settle, as the records before rule 6)."""

    def row(i, t, b, noise, extra):
        cost = 300 + 40 * b + 10 * noise + extra
        return f"{i},policy+expert,{t},{cost:.0f},{cost:.0f},1.0,0.5"

    def extra(ladder, level):
        return advantage_effect * BUDGET * level / 40 if ladder == "advantage" else 0.0

    settings = {"learner": {"episodes": BUDGET}}
    _write_grid_folder(folder, (10, 20, 40), extra, row, settings, seed=11)


@pytest.mark.parametrize(("effect", "cause"), [(0.3, Verdict.ACTION_GAP), (0.0, Verdict.FAILS)])
def test_a_study_folder_is_judged_by_its_ladders(tmp_path, effect, cause) -> None:
    _write_study(tmp_path, effect)
    res = iv.grid_interventions(tmp_path, resamples=300)
    by = {r.ladder: r for r in res.ladders}
    assert by[Ladder.VALUE].mean_dose == pytest.approx([0, 10, 20, 40])
    assert by[Ladder.SHRINK].levels == [0.5, 0.8, 1.0]
    assert res.verdict == cause
    assert iv.to_markdown(res, "x").rstrip().endswith(f"central claim: {cause}.**")


def _write_crossing_study(folder, value_effect: float, never_settle: bool = False) -> None:
    """A ``study --design interventions`` folder, by hand: 2 directions x 3 bases x 6 variants
    x 8 seeds, the value ladder's cost planted, every other ladder flat."""
    rng = np.random.default_rng(5)
    ladders = [
        ("base", 0.0, "base"),
        *(("value", c, f"value-{c:g}") for c in (1.0, 2.0, 4.0)),
        ("advantage", 2.0, "advantage-2"),
        ("head", 0.0, "head"),
    ]
    for cell, source in (("80-160", "80"), ("160-80", "160")):
        for b in range(3):
            for ladder, level, name in ladders:
                variant = folder / "variants" / "paper" / cell / f"base{b}" / name
                variant.mkdir(parents=True)
                value = (0.5 + level) ** 2 if ladder == "value" else 0.25  # RMS 0.5 + c
                adv = (0.1 + level) ** 2 if ladder == "advantage" else 0.01  # RMS 0.1 + e
                errors = {f"value_r{source}": value, f"advantage_r{source}": adv}
                errors[f"value_r{'160' if source == '80' else '80'}"] = 99.0  # the other rule
                record = {"settings": {"ladder": ladder, "level": level}, "q_errors": errors}
                (variant / "summary.json").write_text(json.dumps(record))
                for s in range(8):
                    run = folder / "paper" / cell / f"base{b}" / name / f"seed{s}"
                    run.mkdir(parents=True)
                    cost = 0.4 + 0.05 * b + rng.normal(0, 0.01)
                    if ladder == "value":
                        cost += value_effect * level / 4
                    settle = None if never_settle else 20000
                    transfer = {"auc": 1.0 - cost, "steps_to_settle": settle}
                    (run / "summary.json").write_text(json.dumps({"transfer": transfer}))


def test_a_crossing_study_folder_is_read_by_direction_with_source_rule_doses(tmp_path) -> None:
    _write_crossing_study(tmp_path, 0.2)
    res = iv.crossing_interventions(tmp_path, resamples=300)
    assert [(r.cell, r.ladder) for r in res.ladders] == [
        ("80-160", "value"),
        ("80-160", "advantage"),
        ("80-160", "shrink"),
        ("160-80", "value"),
        ("160-80", "advantage"),
        ("160-80", "shrink"),
    ]
    value = res.ladders[0]
    assert value.levels == [0.0, 1.0, 2.0, 4.0]
    assert value.mean_dose == pytest.approx([0.5, 1.5, 2.5, 4.5])  # RMS under the source rule
    assert value.mean_cost[0] == pytest.approx(0.45, abs=0.01)  # 1 - AUC, bases 0-2
    assert value.effect[0] == pytest.approx(0.2, abs=0.02)
    assert value.verdict == Verdict.HOLDS and res.ladders[1].verdict == Verdict.FAILS
    assert res.verdict == Verdict.VALUE_PART
    assert set(res.head_reset) == {"80-160", "160-80"}
    assert abs(res.head_reset["80-160"][0]) < 0.02


def test_a_flat_crossing_ladder_fails_unless_its_base_runs_never_settle(tmp_path) -> None:
    settled, censored = tmp_path / "settled", tmp_path / "censored"
    _write_crossing_study(settled, 0.0)
    _write_crossing_study(censored, 0.0, never_settle=True)
    res = iv.crossing_interventions(settled, resamples=300)
    assert res.ladders[0].verdict == Verdict.FAILS and res.verdict == Verdict.FAILS
    res = iv.crossing_interventions(censored, resamples=300)
    assert res.ladders[0].base_censored == 1.0
    assert res.ladders[0].verdict == Verdict.INCONCLUSIVE and res.verdict == Verdict.INCONCLUSIVE
    with pytest.raises(ValueError, match="no finished run"):
        iv.crossing_interventions(tmp_path / "variants", resamples=300)


def test_the_dose_command_judges_a_crossing_intervention_folder(tmp_path, capsys) -> None:
    from intersection_adapt import dose as dose_cli
    from intersection_adapt.cli import run_cli

    _write_crossing_study(tmp_path, 0.2)
    argv = ["--crossing-interventions", str(tmp_path), "--resamples", "200"]
    assert run_cli(dose_cli.main, argv) == 2  # no ground truth: not a study folder
    assert "no ground-truth/summary.json (run study --design interventions)" in (
        capsys.readouterr().err
    )
    (tmp_path / "ground-truth").mkdir()
    (tmp_path / "ground-truth" / "summary.json").write_text("{}")
    assert run_cli(dose_cli.main, argv) == 0
    table = (tmp_path / "interventions.md").read_text()
    assert "| 160-80 | value |" in table and table.rstrip().endswith(
        f"central claim: {Verdict.VALUE_PART}.**"
    )
    record = json.loads((tmp_path / "interventions.json").read_text())
    assert record["results"]["verdict"] == Verdict.VALUE_PART
    for cell in ("80-160", "160-80"):  # one dose-response figure per direction
        assert (tmp_path / f"interventions_{cell}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_dose_response_gives_each_bases_mean_per_level_by_hand(tmp_path) -> None:
    _write_crossing_study(tmp_path, 0.2)
    runs, budget = iv.crossing_runs(tmp_path)
    curves = iv.dose_response(runs, "160-80", Ladder.VALUE, budget)
    assert list(curves) == ["base0", "base1", "base2"]
    doses, costs = curves["base1"]
    assert doses == pytest.approx([0.5, 1.5, 2.5, 4.5])  # RMS 0.5 + c under the source rule
    # 0.4 + 0.05 b + 0.2 c / 4 for c = 0, 1, 2, 4, and noise of SD 0.01 / sqrt(8)
    assert costs == pytest.approx([0.45, 0.50, 0.55, 0.65], abs=0.012)
    assert iv.dose_response(runs, "160-80", Ladder.SHRINK, budget)["base0"][0] == [0.0]
    # the bases' curves average to the ladder's level means (every base has the same seeds)
    res = iv.crossing_interventions(tmp_path, resamples=200)
    value = next(r for r in res.ladders if r.cell == "160-80" and r.ladder == Ladder.VALUE)
    assert np.mean([c[1] for c in curves.values()], axis=0) == pytest.approx(value.mean_cost)
    assert np.mean([c[0] for c in curves.values()], axis=0) == pytest.approx(value.mean_dose)
    halved = iv.dose_response(runs, "160-80", Ladder.VALUE, 2.0)["base1"][1]
    assert halved == pytest.approx([c / 2 for c in costs])  # costs are shares of the budget


def test_the_effect_is_each_bases_own_change_averaged_not_the_pooled_range() -> None:
    """Rule 4 (docs/statistics.md): base A's doses 0 and 1 raise the cost by 1, base B's 0
    and 3 by 3: each base's own effect is 1 and 3, their mean 2; the pooled-range effect is
    the common slope 1 times the range over both, 3. The two-level CI resamples bases: it
    spans the two bases' own effects."""
    from intersection_adapt.analysis.intervention_stats import effect_ci, per_base_effect_ci

    dose = [0, 0, 1, 1, 0, 0, 3, 3]
    cost = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 3.0, 3.0]
    base = ["a", "a", "a", "a", "b", "b", "b", "b"]
    value, low, high = per_base_effect_ci(dose, cost, base, budget=1.0, resamples=400)
    assert value == pytest.approx(2.0) and low == pytest.approx(1.0) and high == pytest.approx(3.0)
    assert effect_ci(dose, cost, base, budget=1.0)[0] == pytest.approx(3.0)
    flat = per_base_effect_ci([0, 0, 0, 0], [1.0, 2.0, 3.0, 4.0], ["a"] * 4, 1.0, resamples=50)
    assert np.isnan(flat[0])  # no base whose dose varies: no effect


def test_the_symmetric_verdict_needs_both_signs() -> None:
    H, F, INC = Verdict.HOLDS, Verdict.FAILS, Verdict.INCONCLUSIVE
    assert ivs.symmetric_verdict(H, H) == H
    assert ivs.symmetric_verdict(H, F) == F and ivs.symmetric_verdict(F, H) == F
    assert ivs.symmetric_verdict(H, INC) == INC and ivs.symmetric_verdict(INC, INC) == INC


def _write_symmetric_study(folder, down_effect: float, up_effect: float) -> None:
    """A grid folder with a value ladder both ways and costs read as 1 - AUC (rule 6): the
    shifts below 0 raise the cost by ``down_effect`` over the ladder, those above by
    ``up_effect``; advantage and shrink ladders flat."""

    def row(i, t, b, noise, extra):
        cost = 0.3 + 0.02 * b + 0.01 * noise + extra
        return f"{i},random+expert,{t},5000,5000,1.0,{1 - cost:.4f}"

    def extra(ladder, level):
        if ladder != "value":
            return 0.0
        return (down_effect if level < 0 else up_effect) * abs(level) / 40

    settings = {"learner": {"episodes": BUDGET}, "cost": "1-auc"}
    _write_grid_folder(folder, (-40, -20, -10, 10, 20, 40), extra, row, settings, seed=5)


@pytest.mark.parametrize(
    ("down", "up", "value"),
    [(0.3, 0.3, Verdict.HOLDS), (0.0, 0.3, Verdict.FAILS), (0.3, 0.0, Verdict.FAILS)],
)
def test_a_symmetric_value_ladder_is_read_for_each_sign(tmp_path, down, up, value) -> None:
    """Each sign is its own ladder from the untouched base, at the shifts' magnitudes, and the
    value intervention holds only when both rise (docs/statistics.md, rule 5); the costs are
    read as 1 - AUC, as the record's settings say (rule 6)."""
    _write_symmetric_study(tmp_path, down, up)
    res = iv.grid_interventions(tmp_path, resamples=300)
    by = {(r.cell, r.ladder): r for r in res.ladders}
    down_ladder = by[("random+expert, -c", Ladder.VALUE)]
    up_ladder = by[("random+expert, +c", Ladder.VALUE)]
    assert down_ladder.levels == up_ladder.levels == [0.0, 10.0, 20.0, 40.0]
    assert down_ladder.mean_cost[-1] == pytest.approx(0.33 + down, abs=0.02)
    assert up_ladder.mean_cost[-1] == pytest.approx(0.33 + up, abs=0.02)
    assert ivs.symmetric_verdict(down_ladder.verdict, up_ladder.verdict) == value
    signs = f"(-c: {down_ladder.verdict}, +c: {up_ladder.verdict})"
    assert f"both signs read (rule 5): random+expert **{value}** {signs}." in iv.to_markdown(
        res, "x"
    )
    # the advantage ladder is flat: its verdict fails, so the cause follows the value's
    expected = {Verdict.HOLDS: Verdict.VALUE_PART, Verdict.FAILS: Verdict.FAILS}[value]
    assert res.verdict == expected


def _result(ladder: str, cell: str, old_verdict=None, **kw) -> ivs.LadderResult:
    fields = dict(
        ladder=ladder,
        cell=cell,
        levels=[0.0, 10.0, 40.0],
        mean_dose=[0.5, 12.25, 1234.5],
        mean_cost=[0.1, 0.25, 0.5],
        base_censored=0.25,
        effect=(0.4, 0.1234, 0.75),
        permutation_p=0.0012,
        verdict=Verdict.HOLDS,
        n_bases=4,
        runs_per_level=12,
        old_effect=(0.5, -0.02, 0.9),
        old_verdict=old_verdict,
    )
    return ivs.LadderResult(**{**fields, **kw})


def test_the_interventions_table_is_written_out_by_hand() -> None:
    results = iv.InterventionResults(
        [
            _result("value", "a"),
            _result("advantage", "a", Verdict.FAILS, verdict=Verdict.INCONCLUSIVE),
            _result("value", "b", base_censored=1.0),
        ],
        {"a": (0.01, -0.2, 0.3), "b": (-0.5, -0.75, -0.25)},
        Verdict.VALUE_PART,
    )
    expected = [
        'Interventions on the Q error of `src` (rules: docs/dose.md, "Interventions").',
        "",
        "| cell | ladder | levels | mean dose per level | mean cost per level (share of the "
        "budget) | effect per base over its own ladder [95% two-level] | old: effect over the "
        "pooled dose range [95% BCa] | permutation p | verdict |",
        "|---|---|---|---|---|---|---|---:|---|",
        "| a | value | 0 / 10 / 40 | 0.5 / 12.2 / 1.23e+03 | 0.100 / 0.250 / 0.500 | "
        "+0.400 [+0.123, +0.750] | +0.500 [-0.020, +0.900] | 0.0012 | **holds** |",
        "| a | advantage | 0 / 10 / 40 | 0.5 / 12.2 / 1.23e+03 | 0.100 / 0.250 / 0.500 | "
        "+0.400 [+0.123, +0.750] | +0.500 [-0.020, +0.900] | 0.0012 | **inconclusive** "
        "(old: does not hold) |",
        "| b | value | 0 / 10 / 40 | 0.5 / 12.2 / 1.23e+03 | 0.100 / 0.250 / 0.500 | "
        "+0.400 [+0.123, +0.750] | +0.500 [-0.020, +0.900] | 0.0012 | **holds** |",
        "",
        "| cell | head reset minus base (share of the budget) [95% BCa] |",
        "|---|---|",
        "| a | +0.010 [-0.200, +0.300] |",
        "| b | -0.500 [-0.750, -0.250] |",
        "",
        "4 bases, 12 retraining seeds per base and level per cell; the untouched bases' runs "
        "that never settled: a 0.25, b 1.00.",
        "",
        f"**What the interventions say of the central claim: {Verdict.VALUE_PART}.**",
        "",
    ]
    assert iv.to_markdown(results, "src") == "\n".join(expected)
    empty = iv.to_markdown(iv.InterventionResults([], {}, Verdict.INCONCLUSIVE), "src")
    assert empty.endswith(
        "|---|---|\n\n**What the interventions say of the central claim: inconclusive.**\n"
    )


def test_the_interventions_figure_draws_each_bases_ladder_and_the_means(monkeypatch) -> None:
    """Read back before saving: one panel per ladder of the cell asked for (not the other's),
    each base's mean cost per level against its dose as a thin line, the level means in
    black, the axes labelled and bounded as given."""
    saved = []
    monkeypatch.setattr(iv, "save_figure", lambda fig, path: saved.append((fig, path)))
    runs = [
        iv.Run(cell, base, ladder, level, value, adv, cost, False)
        for cell in ("c1", "c2")
        for base, shift in (("b0", 0.0), ("b1", 0.1))
        for ladder, level, value, adv, cost in (
            ("base", 0.0, 1.0, 0.5, 0.2 + shift),
            ("value", 10.0, 3.0, 0.5, 0.4 + shift),
            ("advantage", 5.0, 1.0, 2.5, 0.3 + shift),
            ("shrink", 0.5, 1.0, 0.5, 0.6 + shift),
        )
    ]
    mine = [
        _result("value", "c2", levels=[0.0, 10.0], mean_dose=[1.0, 3.0], mean_cost=[0.25, 0.45]),
        _result("advantage", "c2", verdict=Verdict.FAILS, mean_dose=[0.5, 2.5], mean_cost=[0, 1]),
        _result("shrink", "c2", verdict=Verdict.INCONCLUSIVE, mean_dose=[0, 0.5], mean_cost=[1, 0]),
    ]
    other = _result("value", "c1", mean_dose=[9.0, 9.0], mean_cost=[0.9, 0.9])
    results = iv.InterventionResults([other, *mine], {}, Verdict.HOLDS)
    iv.figure(results, runs, "c2", 2.0, "out.png")
    ((fig, path),) = saved
    assert path == "out.png" and tuple(fig.get_size_inches()) == (12.0, 3.6)
    assert len(fig.axes) == 3
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == [
        "c2, value: holds",
        "c2, advantage: does not hold",
        "c2, shrink: inconclusive",
    ]
    assert [ax.get_xlabel() for ax in fig.axes] == [
        "RMS value error (source task)",
        "RMS advantage error (source task)",
        "shrink: 1 - lambda",
    ]
    for ax, res in zip(fig.axes, mine, strict=True):
        assert ax.title.get_fontsize() == 9 and ax.xaxis.label.get_fontsize() == 8
        assert ax.get_ylim() == (-0.02, 1.02)
        assert ax.xaxis.get_gridlines()[0].get_visible()
        assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3
        *bases, mean = ax.get_lines()
        assert len(bases) == 2  # b0 and b1, their curves halved by the budget of 2
        for line in bases:
            assert (line.get_linestyle(), line.get_marker()) == ("-", "o")
            assert (line.get_linewidth(), line.get_markersize(), line.get_alpha()) == (
                0.8,
                2.5,
                0.5,
            )
        assert (mean.get_linestyle(), mean.get_marker(), mean.get_color()) == ("-", "s", "black")
        assert (mean.get_linewidth(), mean.get_markersize(), mean.get_label()) == (1.8, 4, "mean")
        np.testing.assert_allclose(mean.get_xdata(), res.mean_dose)
        np.testing.assert_allclose(mean.get_ydata(), res.mean_cost)
    value_b1 = fig.axes[0].get_lines()[1]
    np.testing.assert_allclose(value_b1.get_xdata(), [1.0, 3.0])
    np.testing.assert_allclose(value_b1.get_ydata(), [0.15, 0.25])
    shrink_b0 = fig.axes[2].get_lines()[0]
    np.testing.assert_allclose(shrink_b0.get_xdata(), [0.0, 0.5])  # lambda 1 then 0.5
    first = fig.axes[0]
    assert first.get_ylabel() == "adaptation cost (share of the budget)"
    assert first.yaxis.label.get_fontsize() == 8 and fig.axes[1].get_ylabel() == ""
    legend = first.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["mean"]
    assert legend.get_texts()[0].get_fontsize() == 7 and fig.axes[1].get_legend() is None
    iv.pyplot().close(fig)


def test_a_shrunk_runs_dose_is_one_minus_lambda_and_other_runs_have_none() -> None:
    shrunk = iv.Run("c", "b", "shrink", 0.8, 1.0, 2.0, 0.5, False)
    assert shrunk.dose(Ladder.SHRINK) == pytest.approx(0.2)
    assert iv.Run("c", "b", "base", 0.0, 1.0, 2.0, 0.5, False).dose(Ladder.SHRINK) == 0.0
    assert (shrunk.dose(Ladder.VALUE), shrunk.dose(Ladder.ADVANTAGE)) == (1.0, 2.0)


def test_a_value_ladder_splits_by_sign_only_when_it_shifts_both_ways() -> None:
    def run(ladder, level):
        return iv.Run("c", "b", ladder, level, 0.0, 0.0, 0.5, False)

    small = [run("base", 0.0), run("value", 0.5), run("value", 1.0)]
    assert iv._signed(small, "c") == [("c", small)]
    both = [run("base", 0.0), run("value", -0.5), run("value", 0.5)]
    (down_label, down), (up_label, up) = iv._signed(both, "c")
    assert (down_label, up_label) == ("c, -c", "c, +c")
    assert [(r.ladder, r.level) for r in down] == [("base", 0.0), ("value", 0.5)]
    assert [(r.ladder, r.level) for r in up] == [("base", 0.0), ("value", 0.5)]


def test_a_grid_run_without_episodes_to_settle_is_censored(tmp_path) -> None:
    _write_study(tmp_path, 0.0)
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    head, first, *rest = rows
    cells = first.split(",")
    cells[3] = ""  # never settled
    (tmp_path / "runs.csv").write_text("\n".join([head, ",".join(cells), *rest]))
    runs, budget = iv.grid_runs(tmp_path)
    assert budget == BUDGET and runs[0].censored and not any(r.censored for r in runs[1:])


def test_the_shrink_ladders_dose_response_runs_from_the_untouched_base(tmp_path) -> None:
    _write_study(tmp_path, 0.0)
    runs, budget = iv.grid_runs(tmp_path)
    doses, _ = iv.dose_response(runs, "policy+expert", Ladder.SHRINK, budget)["0"]
    assert doses == pytest.approx([0.0, 0.2, 0.5])  # lambda 1, 0.8, 0.5


def test_every_judge_asks_for_its_documented_resamples(tmp_path, monkeypatch) -> None:
    """2,000 resamples unless told, for every ladder and every head-reset contrast."""
    asked = []
    real_ladder, real_contrast = iv.analyse_ladder, iv.contrast_ci

    def ladder(*args, resamples, **kwargs):
        asked.append(("ladder", resamples))
        return real_ladder(*args, resamples=30, **kwargs)

    def contrast(*args, resamples, **kwargs):
        asked.append(("contrast", resamples))
        return real_contrast(*args, resamples=30, **kwargs)

    monkeypatch.setattr(iv, "analyse_ladder", ladder)
    monkeypatch.setattr(iv, "contrast_ci", contrast)
    _write_study(tmp_path, 0.0)
    iv.grid_interventions(tmp_path)
    assert set(asked) == {("ladder", 2000), ("contrast", 2000)}
    asked.clear()
    runs, budget = iv.grid_runs(tmp_path)
    iv.judge(runs, budget)
    assert set(asked) == {("ladder", 2000), ("contrast", 2000)}
    asked.clear()
    iv.judge(runs, budget, 77)
    assert set(asked) == {("ladder", 77), ("contrast", 77)}
    asked.clear()
    crossing = tmp_path / "crossing"
    _write_crossing_study(crossing, 0.0)
    iv.crossing_interventions(crossing)
    assert set(asked) == {("ladder", 2000), ("contrast", 2000)}
    asked.clear()
    iv.summarise(tmp_path, 55)
    assert set(asked) == {("ladder", 55), ("contrast", 55)}


def test_the_summary_reads_a_grid_folder_unless_told_and_names_its_folder(tmp_path) -> None:
    _write_study(tmp_path, 0.3)
    record, table = iv.summarise(tmp_path, 30)
    assert table.startswith(f"Interventions on the Q error of `{tmp_path}`")
    assert record["results"]["verdict"] == Verdict.ACTION_GAP
    assert (tmp_path / "interventions_policy+expert.png").exists()


def test_both_signs_are_read_cell_by_cell_in_one_line() -> None:
    ladders = [
        _result("value", "a, -c", verdict=Verdict.FAILS),
        _result("value", "a, +c"),
        _result("advantage", "a"),
        _result("value", "b, -c"),
        _result("value", "b, +c", verdict=Verdict.INCONCLUSIVE),
    ]
    text = iv.to_markdown(iv.InterventionResults(ladders, {}, Verdict.FAILS), "src")
    line = (
        "The value shift, both signs read (rule 5): a **does not hold** (-c: does not hold, "
        "+c: holds); b **inconclusive** (-c: holds, +c: inconclusive)."
    )
    assert f"settled: a, -c 0.25, a, +c 0.25, b, -c 0.25, b, +c 0.25.\n\n{line}\n\n**What" in text
