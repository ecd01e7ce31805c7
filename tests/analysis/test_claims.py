"""Each claim record on synthetic results: the verdict its rule gives, with the edge cases
(a run settled at step 0, a run that never settled, ties, exactly half the seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from intersection_adapt.analysis import claim_inputs as CI
from intersection_adapt.analysis import claims as C
from intersection_adapt.records.curves import CurvePoint

CFG = C.ReportConfig(resamples=500)
REGIMES = (
    "policy",
    "random",
    "expert",
    "random+policy",
    "random+expert",
    "policy+expert",
    "random+policy+expert",
    "supervised",
)


def grid(table1: dict | None = None, table2: dict | None = None, seeds: int = 4) -> C.GridResults:
    """Table-1 cells default to final accuracy 0.5, EPI None, MSE* 10, MSEq 100; ``table1`` maps
    a regime to overrides (a value or a per-seed list). Table 2 likewise, keyed (base, regime)."""
    rows = []

    def add(table: int, base: str, regime: str, over: dict) -> None:
        for s in range(seeds):
            values = {"final_acc": 0.5, "epi": None, "mse_star": 10.0, "mse_q": 100.0}
            for k, v in over.items():
                values[k] = v[s] if isinstance(v, list) else v
            rows.append(CI.GridSeed(table, base, regime, s, **values))

    for r in REGIMES:
        add(1, "", r, (table1 or {}).get(r, {}))
    for base in ("supervised", "policy+expert"):
        for r in REGIMES:
            add(2, base, r, (table2 or {}).get((base, r), {}))
    return C.GridResults(tuple(rows))


@pytest.mark.parametrize(
    ("full", "verdict"),
    [
        ({"policy+expert", "supervised"}, C.HOLDS),
        ({"policy+expert", "supervised", "random"}, C.PARTLY),
        ({"supervised"}, C.PARTLY),
        ({"random"}, C.FAILS),
        (set(), C.FAILS),
    ],
)
def test_full_accuracy(full, verdict) -> None:
    g = grid({r: {"final_acc": 1.0} for r in full})
    assert C.grid_full_accuracy(g, CFG).verdict == verdict


def test_full_accuracy_needs_every_seed() -> None:
    g = grid(
        {"policy+expert": {"final_acc": [1.0, 1.0, 1.0, 0.99]}, "supervised": {"final_acc": 1.0}}
    )
    assert C.grid_full_accuracy(g, CFG).verdict == C.PARTLY


@pytest.mark.parametrize(
    ("star", "q", "verdict"),
    [
        (0.001, 5000.0, C.HOLDS),
        (0.001, 50.0, C.PARTLY),
        (50.0, 5000.0, C.PARTLY),
        (50.0, 50.0, C.FAILS),
    ],
)
def test_op_ed_q_errors(star, q, verdict) -> None:
    g = grid({"policy+expert": {"mse_star": star, "mse_q": q}})
    assert C.grid_op_ed_q_errors(g, CFG).verdict == verdict


def test_op_ed_q_errors_tie_for_lowest_counts_as_lowest() -> None:
    g = grid({"policy+expert": {"mse_q": 5000.0}})  # every MSE* equal: a tie for the lowest
    assert C.grid_op_ed_q_errors(g, CFG).verdict == C.HOLDS


def test_random_lowers_mseq() -> None:
    with_random = {r: {"mse_q": 50.0} for r in REGIMES if "random" in r}
    assert C.grid_random_lowers_mseq(grid(with_random), CFG).verdict == C.HOLDS
    mixed = dict(with_random, expert={"mse_q": 10.0})  # lower on average, not everywhere
    assert C.grid_random_lowers_mseq(grid(mixed), CFG).verdict == C.PARTLY
    assert C.grid_random_lowers_mseq(grid(), CFG).verdict == C.FAILS  # all equal: a tie


def test_supervised_fastest_and_among_highest_errors() -> None:
    base = "supervised"
    cells = {(base, r): {"epi": 5000} for r in REGIMES}
    cells[(base, "supervised")] = {"epi": 60, "mse_q": 9000.0}
    measure = C.grid_supervised_fastest(base)
    assert measure(grid(table2=cells), CFG).verdict == C.HOLDS
    cells[(base, "supervised")] = {"epi": 60, "mse_q": 1.0}  # fastest, but the lowest error
    assert measure(grid(table2=cells), CFG).verdict == C.PARTLY


def test_a_regime_fast_in_its_lucky_seeds_alone_is_not_the_fastest() -> None:
    """Censoring in the grid: a regime that settled at 10 episodes in one seed of four and
    never in the others does not beat supervised's 60 in every seed."""
    base = "supervised"
    cells = {(base, r): {"epi": 5000} for r in REGIMES}
    cells[(base, "supervised")] = {"epi": 60, "mse_q": 9000.0}
    cells[(base, "policy")] = {"epi": [10, None, None, None]}
    m = C.grid_supervised_fastest(base)(grid(table2=cells), CFG)
    assert "fastest to settle: supervised" in m.text and m.verdict == C.HOLDS


def test_supervised_fastest_when_nothing_settles() -> None:
    m = C.grid_supervised_fastest("supervised")(grid(), CFG)
    assert "fastest to settle: no regime" in m.text and m.verdict == C.PARTLY  # rank 1 of 8 (ties)


@pytest.mark.parametrize(
    ("policy_epi", "expert_epi", "verdict"),
    [
        ([None] * 4, [None] * 4, C.HOLDS),
        ([100, None, None, None], [None] * 4, C.HOLDS),  # 1 of 4 settle: fewer than half
        ([100, 100, None, None], [None] * 4, C.PARTLY),  # exactly half: it reaches 100%
        ([100] * 4, [100] * 4, C.FAILS),
    ],
)
def test_single_behaviour_never_settles(policy_epi, expert_epi, verdict) -> None:
    base = "policy+expert"
    g = grid(table2={(base, "policy"): {"epi": policy_epi}, (base, "expert"): {"epi": expert_epi}})
    assert C.grid_single_behaviour_never_settles(base)(g, CFG).verdict == verdict


def test_op_ed_converges_counts_its_three_parts() -> None:
    base = "supervised"
    cells = {(base, r): {"epi": 3000} for r in REGIMES}
    cells[(base, "policy+expert")] = {"epi": 3000, "mse_star": 0.001}  # a tie with the median
    measure = C.grid_op_ed_converges(base)
    assert measure(grid(table2=cells), CFG).verdict == C.HOLDS
    cells[(base, "policy+expert")] = {"epi": [3000, 3000, 3000, None], "mse_star": 0.001}
    assert measure(grid(table2=cells), CFG).verdict == C.PARTLY  # one seed never settled
    cells[(base, "policy+expert")] = {"epi": [9000, 9000, 9000, None], "mse_star": 99.0}
    assert measure(grid(table2=cells), CFG).verdict == C.FAILS


def test_dqn_base_lower_q_error_ties_do_not_count() -> None:
    lower = {("policy+expert", r): {"mse_q": 10.0} for r in REGIMES}
    assert C.grid_dqn_base_lower_q_error(grid(table2=lower), CFG).verdict == C.HOLDS
    five = {k: v for k, v in lower.items() if k[1] in REGIMES[:5]}
    assert C.grid_dqn_base_lower_q_error(grid(table2=five), CFG).verdict == C.PARTLY
    assert C.grid_dqn_base_lower_q_error(grid(), CFG).verdict == C.FAILS  # every row tied


# --- the crossing ---------------------------------------------------------------------------
BUDGET = 10_000


def _points(accuracies: list[float]) -> list[CurvePoint]:
    return [
        CurvePoint(i * 1000, i * 100, 0.0, a, 0.0, 1 - a, 0.0, 0.0)
        for i, a in enumerate(accuracies)
    ]


def _settling(settle: int | None) -> list[float]:
    """A curve over the budget, one point per 1,000 steps: 0.5 before ``settle``, 0.95 from it
    (None: 0.5 throughout), so it holds 2,000 steps after it settles (3 evaluations)."""
    return [0.5 if settle is None or i * 1000 < settle else 0.95 for i in range(11)]


def crossing(
    settle: dict,
    reach_episodes: dict | None = None,
    q: dict | None = None,
    curves: dict | None = None,
) -> C.CrossingResults:
    """``settle[base]`` per seed (None: never settled; its curve ``_settling``);
    ``reach_episodes[base]`` per seed for the base training; ``q[base]`` per seed;
    ``curves[base]`` a list of accuracies (every seed, in place of ``_settling``)."""
    runs: dict = {}
    for base, values in settle.items():
        runs[f"adapt-{base}"] = {
            s: {
                "env_steps": BUDGET,
                "episodes": 1000,
                "curve": {"steps_to_settle": v, "steps_to_reach": v, "episodes_to_settle": v},
                "final_evaluation": {"accuracy": 0.9},
                "transfer": {"base_env_steps": 100_000},
                "points": _points(curves[base] if base in (curves or {}) else _settling(v)),
            }
            for s, v in enumerate(values)
        }
    for base, values in (reach_episodes or {}).items():
        runs[f"train-{base}"] = {
            s: {"curve": {"episodes_to_reach": v}} for s, v in enumerate(values)
        }
    for base, values in (q or {}).items():
        runs[f"qerror-{base}"] = {s: {"mse_both": v} for s, v in enumerate(values)}
    return C.CrossingResults(runs)


def test_a_run_settled_at_step_zero_counts_zero_steps_not_the_budget() -> None:
    c = crossing({"dqn": [0, 0, 0, 0, 0], "bc": [5000] * 5, "scratch": [None] * 5})
    np.testing.assert_array_equal(c.adapt("dqn", "steps_to_settle"), np.zeros(5))
    np.testing.assert_array_equal(c.adapt("scratch", "steps_to_settle"), np.full(5, BUDGET))
    assert C.crossing_dqn_settles_sooner(c, CFG).verdict == C.HOLDS
    assert C.crossing_dqn_beats_scratch(c, CFG).verdict == C.HOLDS


@pytest.mark.parametrize(
    ("dqn", "bc", "verdict"),
    [
        ([1000] * 5, [8000] * 5, C.HOLDS),
        ([8000] * 5, [1000] * 5, C.FAILS),
        ([3000] * 5, [3000] * 5, C.INCONCLUSIVE),  # ties: P = 0.5
        ([None] * 5, [None] * 5, C.INCONCLUSIVE),  # never settled: both the whole budget
    ],
)
def test_dqn_settles_sooner(dqn, bc, verdict) -> None:
    c = crossing({"dqn": dqn, "bc": bc, "scratch": [None] * 5})
    assert C.crossing_dqn_settles_sooner(c, CFG).verdict == verdict


def test_bc_learns_faster_treats_zero_episodes_as_a_value() -> None:
    c = crossing({b: [1] * 4 for b in CI.ADAPT_BASES}, {"bc": [0, 0, 0, 0], "dqn": [500] * 4})
    np.testing.assert_array_equal(C.base_episodes_to_reach(c, "bc"), np.zeros(4))
    assert C.crossing_bc_learns_faster(c, CFG).verdict == C.HOLDS


@pytest.mark.parametrize(
    ("bc", "dqn", "verdict", "text"),
    [
        # BC reached at 100 episodes in every seed, DQN never: BC is faster
        ([100] * 4, [None] * 4, "holds", "DQN never (4/4)"),
        # neither ever reached it: a tie, not a loss
        ([None] * 4, [None] * 4, "inconclusive", "BC never (4/4)"),
        # the mirror: DQN reached, BC never
        ([None] * 4, [100] * 4, "does not hold", "BC never (4/4)"),
        # some seeds censored on one side: those count as later than any that reached
        ([100, 120, 90, None], [None, None, 200, None], "holds", "DQN 200 [200, 200], never 3/4"),
    ],
)
def test_bc_learns_faster_treats_never_reaching_as_censored(bc, dqn, verdict, text) -> None:
    c = crossing({b: [1] * 4 for b in CI.ADAPT_BASES}, {"bc": bc, "dqn": dqn})
    m = C.crossing_bc_learns_faster(c, CFG)
    assert m.verdict == verdict, m.text
    assert text in m.text


@pytest.mark.parametrize(
    ("p", "verdict"),
    [
        ((0.9, 0.7, 1.0), "holds"),
        ((0.6, 0.5, 0.8), "inconclusive"),  # a CI touching 0.5 does not resolve it
        ((0.4, 0.2, 0.5), "inconclusive"),
        ((0.1, 0.0, 0.3), "does not hold"),
        ((float("nan"), float("nan"), float("nan")), "inconclusive"),
    ],
)
def test_the_probability_verdict_is_written_out(p, verdict) -> None:
    assert CI.verdict_from_p(p) == verdict


def test_relapses_count_dips_after_first_reaching() -> None:
    assert CI.relapses(_points([0.5, 0.95, 0.8, 0.95, 0.85]), 0.9) == 2
    assert CI.relapses(_points([0.5, 0.6]), 0.9) == 0  # never reached: nothing to relapse from
    assert CI.relapses(_points([0.9, 0.9]), 0.9) == 0  # at the threshold is not below it
    c = crossing(
        {"dqn": [1] * 5, "bc": [1] * 5, "scratch": [1] * 5},
        curves={"dqn": [0.95, 0.95, 0.95], "bc": [0.95, 0.5, 0.95]},
    )
    assert C.crossing_bc_less_stable(c, CFG).verdict == C.HOLDS


@pytest.mark.parametrize(("sign", "verdict"), [(1, C.HOLDS), (-1, C.FAILS)])
def test_the_pooled_q_error_claim_follows_the_rank_correlation(sign, verdict) -> None:
    settle = np.arange(1, 11) * 900
    q = np.arange(1, 11) * 2.0 if sign > 0 else np.arange(10, 0, -1) * 2.0
    c = crossing(
        {"dqn": list(settle[:5]), "bc": list(settle[5:]), "scratch": [None] * 5},
        q={"dqn": list(q[:5]), "bc": list(q[5:])},
    )
    assert C.crossing_pooled_q_error(c, CFG).verdict == verdict


def _dose_study(verdicts: list[str], verdict: str) -> dict:
    """A dose.json with one cell per verdict, and the study's verdict written out."""
    cells = {
        f"m{i}": {"spearman": [0.5, 0.1, 0.8], "n_per_kind": {"a": 3, "b": 3}, "verdict": v}
        for i, v in enumerate(verdicts)
    }
    cells = {"mse_q": cells.pop("m0"), **cells}
    return {"results": {"policy+expert": cells}, "verdict": verdict}


@pytest.mark.parametrize(
    ("grid", "crossing", "verdict"),
    [
        ((["holds", "holds"], "holds"), (["holds"], "holds"), "holds"),
        ((["holds", "holds"], "holds"), (["inconclusive"], "inconclusive"), "inconclusive"),
        # every cell must hold: a study of a holding and an inconclusive cell is inconclusive
        ((["holds", "inconclusive"], "inconclusive"), (["holds"], "holds"), "inconclusive"),
        ((["holds"], "holds"), (["does not hold"], "does not hold"), "does not hold"),
        ((["holds"], "holds"), None, "inconclusive"),  # a study not run decides nothing
    ],
)
def test_the_central_claim_needs_every_cell_of_both_dose_studies(grid, crossing, verdict) -> None:
    d = C.DoseResults(_dose_study(*grid), None if crossing is None else _dose_study(*crossing))
    m = C.closer_q_adapts_faster(d, CFG)
    assert m.verdict == verdict
    assert "grid (6 bases)" in m.text and ("crossing: not run" in m.text) == (crossing is None)


def test_every_claim_has_an_id_words_evidence_and_a_stated_rule() -> None:
    ids = [c.id for c in C.CLAIMS]
    assert len(ids) == len(set(ids)) == 16
    for claim in C.CLAIMS:
        assert claim.words and claim.evidence
        assert claim.experiment in ("grid", "crossing", "dose")
        assert "Rule" in (claim.measure.__doc__ or ""), claim.id


def test_verdict_rule_threshold_is_data() -> None:
    assert CI.verdict_from_p((0.9, 0.7, 1.0)) == C.HOLDS
    assert CI.verdict_from_p((0.9, 0.7, 1.0), threshold=0.8) == C.INCONCLUSIVE
    assert CI.verdict_from_p((0.1, 0.0, 0.3)) == C.FAILS


# --- the readers, on folders written by hand ---------------------------------------------------


def test_the_grid_rows_are_read_with_never_settled_as_none(tmp_path) -> None:
    from intersection_adapt.errors import UsageError

    (tmp_path / "per_seed.csv").write_text(
        "table,base,regime,seed,final_acc,epi,mse_star,mse_q\n"
        "1,,policy,0,0.857143,settles at 86%,50.5,3808.5\n"
        "2,supervised,policy+expert,3,1.0,1300,0.25,12.0\n"
    )
    g = CI.load_grid(tmp_path)
    assert g.rows == (
        CI.GridSeed(1, "", "policy", 0, 0.857143, None, 50.5, 3808.5),
        CI.GridSeed(2, "supervised", "policy+expert", 3, 1.0, 1300, 0.25, 12.0),
    )
    with pytest.raises(UsageError, match=r"per_seed\.csv: run python -m grid first"):
        CI.load_grid(tmp_path / "nowhere")


def _crossing_run(root, seed: int, name: str, env_steps: int, curve: bool = True) -> None:
    import json

    run = root / f"seed{seed}" / name
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"env_steps": env_steps, "curve": {"k": seed}}))
    if curve:
        (run / "curve.csv").write_text(
            "steps,episodes,wall_s,accuracy,collision,unsafe,frozen,mean_return\n"
            f"0,0,0.0,0.5,0,0,0.5,-1\n{env_steps},7,1.0,0.9,0,0,0.1,2\n"
        )


def test_the_crossing_runs_are_read_per_name_and_seed_with_their_curves(tmp_path) -> None:
    import json

    from intersection_adapt.errors import UsageError

    for seed in (0, 2):
        for base in ("dqn", "bc", "scratch"):
            _crossing_run(tmp_path, seed, f"adapt-{base}", 600)
    _crossing_run(tmp_path, 1, "adapt-dqn", 600)  # seed 1 has only one of the three
    _crossing_run(tmp_path, 0, "train-bc", 40, curve=False)
    (tmp_path / "seed0" / "empty").mkdir()  # a folder without a summary is no run
    (tmp_path / "study.json").write_text(json.dumps({"seeds": [0, 1, 2]}))
    c = CI.load_crossing(tmp_path)
    assert sorted(c.runs) == ["adapt-bc", "adapt-dqn", "adapt-scratch", "train-bc"]
    assert sorted(c.runs["adapt-dqn"]) == [0, 1, 2] and list(c.runs["train-bc"]) == [0]
    assert c.adapt_seeds() == [0, 2] and c.budget() == 600
    assert c.study == {"seeds": [0, 1, 2]}
    points = c.runs["adapt-bc"][2]["points"]
    assert [(p.steps, p.episodes, p.accuracy) for p in points] == [(0, 0, 0.5), (600, 7, 0.9)]
    assert "points" not in c.runs["train-bc"][0]
    assert c.adapt("dqn", "k").tolist() == [0.0, 2.0]
    (tmp_path / "study.json").unlink()
    assert CI.load_crossing(tmp_path).study == {}
    for seed in (0, 2):
        for path in (tmp_path / f"seed{seed}" / "adapt-scratch").iterdir():
            path.unlink()
    with pytest.raises(UsageError, match="has no seed with all three adaptations finished"):
        CI.load_crossing(tmp_path)
    with pytest.raises(UsageError, match=r"no study results in .*: run python -m intersection"):
        CI.load_crossing(tmp_path / "nowhere")


def test_the_dose_results_are_read_where_analysed(tmp_path) -> None:
    import json

    (tmp_path / "grid").mkdir()
    (tmp_path / "grid" / "dose.json").write_text(json.dumps({"verdict": "holds"}))
    d = C.DoseResults.load(tmp_path / "grid", tmp_path / "crossing")
    assert d == C.DoseResults({"verdict": "holds"}, None)


def test_every_claim_is_measured_on_its_own_experiment() -> None:
    seen = []

    class Probe:
        def __init__(self, name):
            self.name = name

    probes = {k: Probe(k) for k in ("grid", "crossing")}
    cfg = C.ReportConfig()
    original = [c.measure for c in C.CLAIMS]
    try:
        for c in C.CLAIMS:
            object.__setattr__(
                c, "measure", lambda data, cfg, c=c: seen.append((c.id, data)) or c.id
            )
        out = C.evaluate_claims(probes["grid"], probes["crossing"], cfg)
    finally:
        for c, m in zip(C.CLAIMS, original, strict=True):
            object.__setattr__(c, "measure", m)
    assert [(c.id, m) for c, m in out] == [(c.id, c.id) for c in C.CLAIMS]
    for claim_id, data in seen:
        experiment = next(c.experiment for c in C.CLAIMS if c.id == claim_id)
        if experiment == "dose":
            assert data == C.DoseResults()  # no dose results given: both studies missing
        else:
            assert data is probes[experiment]
    ids = [c.id for c in C.CLAIMS]
    assert ids[3:9] == [
        "grid-supervised-supervised-fastest",
        "grid-supervised-single-behaviour",
        "grid-supervised-op-ed-converges",
        "grid-policy+expert-supervised-fastest",
        "grid-policy+expert-single-behaviour",
        "grid-policy+expert-op-ed-converges",
    ]
    assert C.CLAIMS[3].words.startswith("Grid, one-hot base: supervised retraining settles")
    assert C.CLAIMS[8].words.startswith("Grid, DQN base: on-policy + expert converges quickly")


# --- what each grid measurement says, written out ---------------------------------------------


def test_the_grid_measurements_texts_by_hand() -> None:
    g = grid({"policy+expert": {"final_acc": 1.0}, "supervised": {"final_acc": 1.0}})
    assert C.grid_full_accuracy(g, CFG).text == (
        "ACC 1.00 in every seed for: policy+expert, supervised"
    )
    assert C.grid_full_accuracy(grid(), CFG).text == "ACC 1.00 in every seed for: no regime"
    g = grid({"policy+expert": {"mse_star": 0.001, "mse_q": 5000.0}})
    assert C.grid_op_ed_q_errors(g, CFG).text == (
        "MSE* 0.0010 (lowest: True); MSEq 5,000.00 vs the median over regimes 100.00"
    )
    g = grid({r: {"mse_q": 50.0 + len(r)} for r in REGIMES if "random" in r})
    m = C.grid_random_lowers_mseq(g, CFG)
    assert m.text == "MSEq with random episodes 56.00-70.00; without 100.00-100.00"
    assert m.verdict == C.HOLDS
    g = grid({"random": {"mse_q": 50.0}, "expert": {"mse_q": 10.0}})
    m = C.grid_random_lowers_mseq(g, CFG)
    assert m.text == "MSEq with random episodes 50.00-100.00; without 10.00-100.00"
    assert m.verdict == C.FAILS  # means 87.5 with random episodes, 77.5 without
    base = "supervised"
    cells = {(base, r): {"epi": 5000} for r in REGIMES}
    cells[(base, "supervised")] = {"epi": 60, "mse_q": 9000.0}
    m = C.grid_supervised_fastest(base)(grid(table2=cells), CFG)
    assert (
        m.text == "fastest to settle: supervised; supervised EPI 60, MSEq rank 1 of 8 (1 = highest)"
    )
    m = C.grid_single_behaviour_never_settles(base)(grid(), CFG)
    assert m.text == "policy: settled at 100% in 0/4 seeds; expert: settled at 100% in 0/4 seeds"
    cells = {(base, r): {"epi": 3000} for r in REGIMES}
    cells[(base, "policy+expert")] = {"epi": 2500, "mse_star": 0.001}
    m = C.grid_op_ed_converges(base)(grid(table2=cells), CFG)
    assert m.text == (
        "EPI 2,500 (settled in 4/4 seeds) vs the median EPI of the regimes that settle, 3,000; "
        "lowest MSE*: policy+expert"
    )


def test_among_the_highest_includes_the_last_rank_allowed() -> None:
    base = "supervised"
    cells = {(base, r): {"epi": 5000} for r in REGIMES}
    cells[(base, "supervised")] = {"epi": 60, "mse_q": 9000.0}
    cells[(base, "policy")] = {"epi": 5000, "mse_q": 9500.0}
    cells[(base, "expert")] = {"epi": 5000, "mse_q": 9900.0}  # supervised third highest
    m = C.grid_supervised_fastest(base)(grid(table2=cells), CFG)
    assert "MSEq rank 3 of 8" in m.text and m.verdict == C.HOLDS  # among_highest = 3


def test_a_q_error_exactly_at_the_median_is_not_high() -> None:
    # every regime ties: the lowest MSE* (a tie counts) but not above the median MSEq
    assert C.grid_op_ed_q_errors(grid(), CFG).verdict == C.PARTLY


def test_the_tables_keep_their_own_regimes() -> None:
    rows = [CI.GridSeed(1, "", r, 0, 1.0, 10, 1.0, float(i)) for i, r in enumerate(REGIMES)]
    rows += [CI.GridSeed(2, "supervised", "policy", 0, 1.0, 10, 1.0, 1.0)]
    g = C.GridResults(tuple(rows))
    assert g.regimes(1) == list(REGIMES) and g.regimes(2) == ["policy"]
    m = C.grid_full_accuracy(g, CFG)  # table 1's regimes, not table 2's
    assert m.text == f"ACC 1.00 in every seed for: {', '.join(REGIMES)}"
    m = C.grid_op_ed_q_errors(g, CFG)
    assert m.text.endswith("MSEq 5.00 vs the median over regimes 3.50")
    assert C.grid_random_lowers_mseq(g, CFG).text == (
        "MSEq with random episodes 1.00-6.00; without 0.00-7.00"
    )


def test_grid_cells_by_default_are_the_original_tables() -> None:
    import warnings

    rows = (CI.GridSeed(1, "", "policy", 0, 1.0, 30, 1.0, 1.0),)
    rows += (CI.GridSeed(1, "", "policy", 1, 1.0, 50, 1.0, 1.0),)
    g = C.GridResults(rows)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the mean of no settled seeds is NaN, without a warning
        assert g.epi_mean(1, "policy") == 40.0 and g.settled(1, "policy") == (2, 2)
        assert np.isnan(C.GridResults(rows[:0]).epi_mean(1, "policy"))


def test_relapses_start_at_the_first_evaluation_at_the_threshold() -> None:
    assert CI.relapses(_points([0.9, 0.8, 0.9, 0.7]), 0.9) == 2


def test_the_crossing_measurements_texts_by_hand() -> None:
    """Constant values per condition: every bootstrap resample gives the same statistic, so
    each CI is the value itself and each text can be written out."""
    c = crossing(
        {"dqn": [1000] * 5, "bc": [4000] * 5, "scratch": [None] * 5},
        reach_episodes={"bc": [50] * 5, "dqn": [600] * 5},
        curves={"dqn": [0.5, 0.95, 0.95, 0.95], "bc": [0.95, 0.5, 0.95, 0.95, 0.95]},
    )
    hold = "steps to hold (accuracy >= 90% at 3 evaluations running)"
    assert C.crossing_dqn_settles_sooner(c, CFG).text == (
        f"{hold}: DQN 3,000 [3,000, 3,000], BC 4,000 [4,000, 4,000]; "
        "P(DQN sooner) = 1.00 [1.00, 1.00]; old, from the budget's end: steps to settle: "
        "DQN 1,000 [1,000, 1,000], BC 4,000 [4,000, 4,000]; P(DQN sooner) = 1.00 [1.00, 1.00] "
        "-> holds"
    )
    assert C.crossing_dqn_beats_scratch(c, CFG).text == (
        f"{hold}: DQN base 3,000 [3,000, 3,000], scratch 10,000 [10,000, 10,000]; "
        "P(DQN sooner) = 1.00 [1.00, 1.00]; old, from the budget's end: steps to settle: "
        "DQN base 1,000 [1,000, 1,000], scratch 10,000 [10,000, 10,000]; "
        "P(DQN sooner) = 1.00 [1.00, 1.00] -> holds"
    )
    assert C.crossing_bc_learns_faster(c, CFG).text == (
        "episodes to 90%: BC 50 [50, 50], DQN 600 [600, 600]; P(BC faster) = 1.00 [1.00, 1.00]"
    )
    m = C.crossing_bc_less_stable(c, CFG)  # DQN never dips after reaching; BC dips once
    assert m.text == (
        "evaluations below 90% after first reaching it: DQN 0.0 [0.0, 0.0], BC 1.0 [1.0, 1.0]; "
        "P(DQN fewer) = 1.00 [1.00, 1.00]"
    )
    assert c.relapses("bc", 0.9).dtype == float


def test_the_pooled_q_error_pairs_every_base_with_its_own_settling() -> None:
    c = crossing(
        {"dqn": [1000, 2000, 3000], "bc": [7000, 8000, 9000], "scratch": [None] * 3},
        q={"dqn": [1.0, 2.0, 3.0], "bc": [10.0, 20.0]},  # bc seed 2 has no Q error
    )
    xs, ys, kinds = C.q_error_pairs(c)
    assert xs.tolist() == [1.0, 2.0, 3.0, 10.0, 20.0]
    assert ys.tolist() == [1000, 2000, 3000, 7000, 8000]
    assert kinds == ["dqn", "dqn", "dqn", "bc", "bc"]
    m = C.crossing_pooled_q_error(c, CFG)
    assert m.text.startswith("P(DQN base has the lower Q error) = 1.00 [1.00, 1.00]; ")
    assert "over 5 bases" in m.text
    none = crossing({"dqn": [1000] * 3, "bc": [2000] * 3, "scratch": [None] * 3})
    assert C.q_error_pairs(none)[0].size == 0  # no Q-error runs: no pairs
    assert C.base_episodes_to_reach(none, "bc").size == 0  # no base-training runs


def test_the_central_claims_text_by_hand() -> None:
    crossing = _dose_study(["holds", "does not hold"], "does not hold")
    crossing["results"]["policy+expert"]["m1"]["spearman"] = [-0.3, -0.6, -0.1]
    m = C.closer_q_adapts_faster(C.DoseResults(None, crossing), CFG)
    assert m.text == (
        "within-kind rho per cell, grid: not run; crossing (6 bases): 0.50 [0.10, 0.80], "
        "-0.30 [-0.60, -0.10] -> does not hold (every cell must hold)"
    )
    assert m.verdict == C.FAILS  # a missing study does not stop a failing one from deciding
    for split in ("value", "advantage", "disagreement"):  # shown in the dose table, not here
        crossing["results"]["policy+expert"][split] = {"spearman": [0.9, 0.8, 0.99]}
    assert C.closer_q_adapts_faster(C.DoseResults(None, crossing), CFG).text == m.text


def test_the_dqn_base_claim_counts_rows_and_needs_more_than_half() -> None:
    def lower_in(n: int) -> C.GridResults:
        return grid(table2={("policy+expert", r): {"mse_q": 10.0} for r in REGIMES[:n]})

    m = C.grid_dqn_base_lower_q_error(lower_in(5), CFG)
    assert (m.text, m.verdict) == ("MSEq lower from the DQN base for 5 of 8 regimes", C.PARTLY)
    assert C.grid_dqn_base_lower_q_error(lower_in(4), CFG).verdict == C.FAILS  # half is not more
    assert C.grid_dqn_base_lower_q_error(lower_in(3), CFG).verdict == C.FAILS
    m = C.grid_dqn_base_lower_q_error(lower_in(8), CFG)
    assert (m.text, m.verdict) == ("MSEq lower from the DQN base for 8 of 8 regimes", C.HOLDS)


def test_both_dose_results_are_read_and_the_config_reaches_every_claim(tmp_path) -> None:
    import json

    for name, verdict in (("grid", "holds"), ("crossing", "inconclusive")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "dose.json").write_text(json.dumps({"verdict": verdict}))
    d = C.DoseResults.load(tmp_path / "grid", tmp_path / "crossing")
    assert d == C.DoseResults({"verdict": "holds"}, {"verdict": "inconclusive"})
    seen = set()
    original = [c.measure for c in C.CLAIMS]
    try:
        for c in C.CLAIMS:
            object.__setattr__(c, "measure", lambda data, cfg: seen.add(id(cfg)))
        C.evaluate_claims(None, None, CFG)
    finally:
        for c, m in zip(C.CLAIMS, original, strict=True):
            object.__setattr__(c, "measure", m)
    assert seen == {id(CFG)}


@pytest.mark.parametrize(
    ("grid_iv", "crossing_iv", "verdict", "cause"),
    [
        ("holds", "holds", C.HOLDS, "holds"),
        ("holds", "does not hold", C.INCONCLUSIVE, "inconclusive"),
        ("does not hold", "does not hold", C.FAILS, "does not hold"),
        (
            "holds only for the value part",
            "holds only for the value part",
            C.PARTLY,
            "holds only for the value part",
        ),
        (
            "holds only for the value part",
            "holds only for the action-gap part",
            C.INCONCLUSIVE,
            "inconclusive",
        ),
    ],
)
def test_both_experiments_interventions_decide_the_central_claim(
    grid_iv, crossing_iv, verdict, cause
) -> None:
    """The within-kind test says "holds" in both experiments; the interventions override it
    once both have run, and the text says whether the two agree."""
    observed = (_dose_study(["holds"], "holds"), _dose_study(["holds"], "holds"))
    m = C.closer_q_adapts_faster(C.DoseResults(*observed, grid_iv, crossing_iv), CFG)
    assert m.verdict == verdict
    # an inconclusive row names its reason when more seeds cannot decide it (rule 6)
    disagree = grid_iv != crossing_iv
    assert m.phrase == ("inconclusive (the experiments disagree)" if disagree else verdict.phrase)
    assert m.text.startswith(
        f"interventions on the Q error: grid {grid_iv}, crossing {crossing_iv} -> {cause} "
        "(the two must agree); the within-kind test "
        + ("agrees" if verdict == C.HOLDS else "disagrees")
        + " (holds): within-kind rho per cell, grid (6 bases)"
    )


def test_one_experiments_interventions_leave_the_observational_rule_deciding() -> None:
    observed = (_dose_study(["holds"], "holds"), _dose_study(["holds"], "holds"))
    for grid_iv, crossing_iv in (("does not hold", None), (None, "does not hold")):
        m = C.closer_q_adapts_faster(C.DoseResults(*observed, grid_iv, crossing_iv), CFG)
        assert m.verdict == C.HOLDS and m.text.startswith("within-kind rho per cell")


def test_the_intervention_verdicts_are_read_with_the_dose_studies(tmp_path) -> None:
    import json

    for name in ("grid-iv", "crossing-iv"):
        (tmp_path / name).mkdir()
    record = {"results": {"verdict": "holds only for the value part"}}
    (tmp_path / "crossing-iv" / "interventions.json").write_text(json.dumps(record))
    d = C.DoseResults.load(
        tmp_path / "g", tmp_path / "c", (tmp_path / "grid-iv", tmp_path / "crossing-iv")
    )
    assert d == C.DoseResults(None, None, None, "holds only for the value part")
    assert C.DoseResults.load(tmp_path / "g", tmp_path / "c") == C.DoseResults()


def test_steps_to_hold_is_a_stopping_time_and_decides_where_the_old_settle_differs() -> None:
    """Rule 1 for the reproduction: the event needs 3 evaluations running at the bar and is
    never changed by cutting the curve later; a DQN curve that held early and dips at the
    last evaluation has no old "settle" but holds sooner, so the verdicts part."""

    def event(acc: list[float]) -> int | None:
        one = {"dqn": [None], "bc": [None], "scratch": [None]}
        return crossing(one, curves={"dqn": acc}).hold_events("dqn", CFG)[0]

    rng = np.random.default_rng(5)
    for _ in range(200):
        acc = rng.choice([0.5, 0.95], size=11, p=[0.3, 0.7]).tolist()
        whole = event(acc)
        for cut in range(2, 12):
            part = event(acc[:cut])
            if part is not None:  # an event the cut curve had is the whole curve's
                assert part == whole
            if whole is not None and whole < cut * 1000:
                assert part == whole
    dips = [0.5, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95, 0.5]
    late = [0.5] * 7 + [0.95] * 4
    c = crossing(
        {"dqn": [None] * 5, "bc": [7000] * 5, "scratch": [None] * 5},
        curves={"dqn": dips, "bc": late, "scratch": [0.5] * 11},
    )
    assert c.held("dqn", CFG).tolist() == [3000.0] * 5
    assert c.held("bc", CFG).tolist() == [9000.0] * 5
    m = C.crossing_dqn_settles_sooner(c, CFG)
    assert m.verdict == C.HOLDS and m.text.endswith("-> does not hold")
    assert C.crossing_total_time(c, CFG) == (
        'Beside "starting from the trained DQN helps" (docs/statistics.md, rule 7): total time '
        "to hold (the base's 100,000 training steps counted): DQN base 103,000, scratch beyond "
        "its 10,000 steps, which end before that: cannot tell.\n"
    )
