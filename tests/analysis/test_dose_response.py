"""Dose or kind: a pooled correlation made of two clusters is not "holds"; a within-kind one is."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from intersection_adapt.analysis import dose_response
from intersection_adapt.vocab import Verdict


def _kinds(n: int, k: int) -> np.ndarray:
    return np.repeat([f"kind{j}" for j in range(k)], n)


def test_two_clusters_with_no_within_kind_effect_do_not_hold() -> None:
    rng = np.random.default_rng(0)
    kinds = _kinds(10, 2)
    # kind0: low Q error, low cost; kind1: high Q error, high cost; inside each, independent
    q = np.where(kinds == "kind0", 1.0, 30.0) + rng.random(20)
    cost = np.where(kinds == "kind0", 5000.0, 20000.0) + 1000 * rng.random(20)
    r = dose_response.analyse(q, cost, kinds, resamples=300)
    assert r.pooled_spearman > 0.7  # what the shipped report read as "holds"
    assert r.verdict == "inconclusive"
    assert abs(r.spearman[0]) < 0.4 and r.spearman[1] < 0 < r.spearman[2]
    assert r.permutation_p > 0.05
    assert dose_response.combined_verdict([dose_response.HOLDS, r.verdict]) == "inconclusive"


def test_a_real_within_kind_effect_holds() -> None:
    rng = np.random.default_rng(1)
    kinds = _kinds(10, 3)
    offset = {"kind0": 0.0, "kind1": 50.0, "kind2": -20.0}
    q = rng.random(30) * 10
    cost = 100 * q + np.array([offset[k] for k in kinds]) * 100 + rng.normal(0, 50, 30)
    r = dose_response.analyse(q, cost, kinds, resamples=300)
    assert r.verdict == dose_response.HOLDS and r.spearman[1] > 0
    assert r.kendall[0] > 0.5 and r.slope[1] > 50
    assert r.permutation_p < 0.01
    assert r.n_per_kind == {"kind0": 10, "kind1": 10, "kind2": 10}
    assert dose_response.combined_verdict([r.verdict, r.verdict]) == dose_response.HOLDS


def test_an_opposite_within_kind_effect_does_not_hold() -> None:
    # the shipped DQN bases: the lowest Q error settled slowest (rho = -0.71 inside the kind)
    rng = np.random.default_rng(2)
    kinds = _kinds(12, 2)
    q = rng.random(24)
    cost = -q * 10 + np.where(kinds == "kind1", 100.0, 0.0) + rng.normal(0, 0.5, 24)
    r = dose_response.analyse(q, cost, kinds, resamples=300)
    assert r.verdict == dose_response.FAILS


def test_the_stratified_statistics_reduce_to_the_usual_ones_for_one_kind() -> None:
    from scipy import stats

    rng = np.random.default_rng(3)
    q, cost = rng.random(15), rng.random(15)
    kinds = np.zeros(15, dtype=int)
    assert dose_response.stratified_spearman(q, cost, kinds) == pytest.approx(
        stats.spearmanr(q, cost)[0]
    )
    assert dose_response.stratified_kendall(q, cost, kinds) == pytest.approx(
        stats.kendalltau(q, cost)[0]
    )
    assert dose_response.kind_slope(q, 3 * q + 1, kinds) == pytest.approx(3.0)


def test_the_permutation_test_shuffles_only_within_kinds() -> None:
    kinds = _kinds(6, 2)
    q = np.concatenate([np.arange(6.0), np.arange(6.0) + 100])
    # within-kind perfect order: only the identity pairing (per kind) reaches rho = 1
    p = dose_response.within_kind_permutation(q, q, kinds, seed=0, resamples=999)
    assert p < 0.01
    # unequal kinds: the same test by hand; the kinds' offsets alone give no evidence
    unequal = dose_response.within_kind_permutation(
        q[:11], q[:11], kinds[:11], seed=0, resamples=999
    )
    assert unequal < 0.01
    rng = np.random.default_rng(4)
    noise = np.where(kinds == "kind0", 0.0, 100.0) + rng.random(12)
    assert dose_response.within_kind_permutation(q[:11], noise[:11], kinds[:11], 0, 999) > 0.05


@pytest.mark.whole  # trains the grid's bases; the tests below read its tables by hand
def test_the_grid_dose_study_end_to_end(tmp_path, capsys) -> None:
    """A tiny budget through both commands: every base is retrained by every regime and seed,
    and the verdict table names each kind's number of bases."""
    import grid.__main__ as grid_cli
    from intersection_adapt import dose as dose_cli
    from intersection_adapt.cli import run_cli

    out = tmp_path / "dose"
    argv = ["--dose", "--episodes", "100", "--seeds", "2", "--out", str(out), "--no-progress"]
    assert grid_cli.main(argv) == 0
    bases = (out / "bases.csv").read_text().splitlines()
    runs = (out / "runs.csv").read_text().splitlines()
    assert len(bases) - 1 == 2 * (6 + 2 * 10)  # 2 seeds: 6 finals + 2 ladders of 10
    assert len(runs) - 1 == (len(bases) - 1) * 2 * 2  # 2 regimes x 2 retraining seeds
    assert run_cli(dose_cli.main, ["--grid", str(out), "--resamples", "100"]) == 0
    table = (out / "dose.md").read_text()
    assert "policy+expert 20" in table
    assert table.count("**") == 2 * (4 + 1)  # 4 cells and the experiment's verdict
    assert (out / "dose_policy+expert.png").is_file()
    capsys.readouterr()
    assert run_cli(dose_cli.main, ["--grid", str(tmp_path)]) == 2
    assert "no bases.csv" in capsys.readouterr().err


def _by_hand_spearman(q, cost, kinds) -> float:
    """The stratified Spearman written out: ranks (ties averaged) within each kind, centred on
    that kind's mean rank, then one Pearson correlation through the origin over all bases."""
    from scipy.stats import rankdata

    q, cost, kinds = np.asarray(q, float), np.asarray(cost, float), np.asarray(kinds)
    rq, rc = np.zeros(len(q)), np.zeros(len(q))
    for k in set(kinds.tolist()):
        m = kinds == k
        a, b = rankdata(q[m]), rankdata(cost[m])
        rq[m], rc[m] = a - a.mean(), b - b.mean()
    return float((rq * rc).sum() / np.sqrt((rq**2).sum() * (rc**2).sum()))


UNEQUAL = np.array(["a"] * 2 + ["b"] * 20)


def _unequal_kinds(seed: int = 3):
    """Kinds of 2 and 20 bases whose within-kind ranks disagree with the pooled ranks."""
    rng = np.random.default_rng(seed)
    q = np.concatenate([[5.0, 1.0], rng.normal(size=20)])
    cost = np.concatenate([[0.0, 9.0], q[2:] * 0.5 + rng.normal(size=20)])
    return q, cost


def test_the_stratified_spearman_with_kinds_of_2_and_20_is_the_formula() -> None:
    q, cost = _unequal_kinds()
    value = dose_response.stratified_spearman(q, cost, UNEQUAL)
    assert value == pytest.approx(_by_hand_spearman(q, cost, UNEQUAL), abs=1e-12)
    # centring on the overall mean rank instead of each kind's gives another number
    from scipy.stats import rankdata

    rq, rc = np.zeros(22), np.zeros(22)
    for k in ("a", "b"):
        m = k == UNEQUAL
        rq[m], rc[m] = rankdata(q[m]), rankdata(cost[m])
    rq, rc = rq - rq.mean(), rc - rc.mean()
    wrong = (rq * rc).sum() / np.sqrt((rq**2).sum() * (rc**2).sum())
    assert abs(wrong - value) > 0.05


def test_a_constant_per_kind_leaves_the_stratified_statistics_unchanged() -> None:
    q, cost = _unequal_kinds()
    shift_q = np.where(UNEQUAL == "a", 100.0, -7.0)
    shift_c = np.where(UNEQUAL == "a", -50.0, 3.0)
    for statistic in (
        dose_response.stratified_spearman,
        dose_response.stratified_kendall,
        dose_response.kind_slope,
    ):
        before = statistic(q, cost, UNEQUAL)
        after = statistic(q + shift_q, cost + shift_c, UNEQUAL)
        assert after == pytest.approx(before, abs=1e-9), statistic.__name__
    assert dose_response.stratified_spearman(q, cost, UNEQUAL) != pytest.approx(
        dose_response.stratified_spearman(q + shift_q, cost + shift_c, np.array(["a"] * 22))
    )  # pooled as one kind, the shift matters


def test_the_within_kind_shuffle_keeps_each_kinds_values(monkeypatch) -> None:
    q, cost = _unequal_kinds()
    seen = []
    real = dose_response.stratified_spearman

    def spy(q_, cost_, kinds_):
        seen.append(np.array(q_))
        return real(q_, cost_, kinds_)

    monkeypatch.setattr(dose_response, "stratified_spearman", spy)
    dose_response.stratified_permutation(q, cost, UNEQUAL, seed=0, resamples=30)
    assert len(seen) == 31
    for shuffled in seen:
        for k in ("a", "b"):
            m = k == UNEQUAL
            assert sorted(shuffled[m]) == sorted(q[m])
    assert any(not np.array_equal(s, q) for s in seen[1:])


def test_the_permutation_p_counts_ties_with_the_observed_value() -> None:
    # every shuffle of a kind of 2 with tied costs gives the observed statistic: p = 1
    q = np.array([1.0, 2.0, 3.0, 4.0])
    cost = np.array([1.0, 2.0, 5.0, 5.0])
    kinds = np.array(["a", "a", "b", "b"])
    # kind b's costs tie, so only kind a's order matters; observed rho is reached by half the
    # shuffles (a kept in order) and exceeded by none: p = (1 + hits) / (1 + n)
    p = dose_response.stratified_permutation(q, cost, kinds, seed=0, resamples=400)
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(400):
        order = rng.permutation(np.array([0, 1]))
        rng.permutation(np.array([2, 3]))
        hits += bool(order[0] == 0)
    assert p == (1 + hits) / 401
    assert 0.4 < p < 0.6


@pytest.mark.parametrize(
    ("ci", "expected"),
    [
        ((0.5, 0.1, 0.9), "holds"),
        ((0.5, 0.0, 0.9), "inconclusive"),  # a CI touching 0 does not hold
        ((-0.5, -0.9, 0.0), "inconclusive"),
        ((-0.5, -0.9, -0.1), "does not hold"),
        ((float("nan"), float("nan"), float("nan")), "inconclusive"),
    ],
)
def test_the_verdict_of_a_cell(ci, expected) -> None:
    assert dose_response.verdict(ci) == expected


@pytest.mark.parametrize(
    ("verdicts", "expected"),
    [
        ([], "inconclusive"),
        (["holds"], "holds"),
        (["holds", "holds"], "holds"),
        (["holds", "inconclusive"], "inconclusive"),
        (["holds", "does not hold"], "does not hold"),
        (["inconclusive", "does not hold", "holds"], "does not hold"),
    ],
)
def test_the_combined_verdict(verdicts, expected) -> None:
    assert dose_response.combined_verdict(verdicts) == expected


# --- properties ------------------------------------------------------------------------------

VALUES = arrays(np.float64, 22, elements=st.floats(-1e3, 1e3, allow_nan=False))
SHIFTS = st.tuples(*(st.floats(-1e3, 1e3, allow_nan=False) for _ in range(4)))


@settings(max_examples=60, deadline=None)
@given(q=VALUES, cost=VALUES, shifts=SHIFTS)
def test_the_stratified_statistics_ignore_per_kind_shifts(q, cost, shifts) -> None:
    a = UNEQUAL == "a"
    q2 = q + np.where(a, shifts[0], shifts[1])
    c2 = cost + np.where(a, shifts[2], shifts[3])
    # a shift can merge or split ties only through rounding; skip those draws
    for x, y in ((q, q2), (cost, c2)):
        for m in (a, ~a):
            if len(np.unique(x[m])) != len(np.unique(y[m])):
                return
    s1, s2 = (
        dose_response.stratified_spearman(q, cost, UNEQUAL),
        dose_response.stratified_spearman(q2, c2, UNEQUAL),
    )
    assert (np.isnan(s1) and np.isnan(s2)) or s1 == pytest.approx(s2, abs=1e-9)
    k1, k2 = (
        dose_response.stratified_kendall(q, cost, UNEQUAL),
        dose_response.stratified_kendall(q2, c2, UNEQUAL),
    )
    assert (np.isnan(k1) and np.isnan(k2)) or k1 == pytest.approx(k2, abs=1e-9)


def _crossing_dose_folder(root, bases: dict[str, list[dict]]) -> None:
    """A ``study --design dose`` folder by hand: the ground truth's rules, one q_errors.csv row
    per base (mse_r80 = 10 * i + 1, mse_expert_r80 = i + 0.5, mse_r120 = 100 + i) and each
    base's adaptation summaries (``transfer`` blocks)."""
    import json

    (root / "ground-truth").mkdir(parents=True)
    (root / "ground-truth" / "summary.json").write_text(json.dumps({"rules_px": [80.0, 120.0]}))
    (root / "q-errors").mkdir()
    rows = ["base,kind,mse_r80,mse_expert_r80,mse_r120,mse_expert_r120"]
    for i, (base, runs) in enumerate(bases.items()):
        rows.append(f"{base},{base.split('/')[0]},{10 * i + 1},{i + 0.5},{100 + i},0")
        for s, transfer in enumerate(runs):
            run = root / "adapt" / base / f"seed{s}"
            run.mkdir(parents=True)
            (run / "summary.json").write_text(json.dumps({"transfer": transfer}))
    (root / "q-errors" / "q_errors.csv").write_text("\n".join(rows) + "\n")


def test_the_crossing_dose_folder_is_read_per_base_by_hand(tmp_path) -> None:
    def t(auc, reach):
        return {"auc": auc, "steps_to_reach": reach, "adapt_env_steps": 9000}

    _crossing_dose_folder(
        tmp_path,
        {
            "dqn/a": [t(0.5, 1000), t(0.7, None)],  # cost 0.4, reach (1000 + 9000) / 2
            "bc/b": [t(0.9, 3000)],  # one seed: no spread
        },
    )
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one seed's spread is NaN without numpy's warning
        d = dose_response.load_crossing_dose(tmp_path)
    assert list(d["base"]) == ["dqn/a", "bc/b"] and list(d["kind"]) == ["dqn", "bc"]
    assert d["mse_q"].tolist() == [1.0, 11.0]
    assert d["mse_expert"].tolist() == [0.5, 1.5]
    assert d["mse_target"].tolist() == [100.0, 101.0]
    assert d["cost"] == pytest.approx([0.4, 0.1], abs=1e-12)
    assert d["auc_sd"][0] == pytest.approx(np.std([0.5, 0.7], ddof=1)) and np.isnan(d["auc_sd"][1])
    assert d["reach"].tolist() == [5000.0, 3000.0]
    assert d["seeds"].tolist() == [2, 1]
    (tmp_path / "adapt" / "bc" / "b" / "seed0" / "summary.json").unlink()
    with pytest.raises(ValueError, match="base bc/b has no adaptation runs"):
        dose_response.load_crossing_dose(tmp_path)


def test_the_crossing_study_writes_its_cell_per_measure_and_its_figure(tmp_path) -> None:
    rng = np.random.default_rng(0)
    bases = {
        f"{kind}/{i}": [{"auc": float(a), "steps_to_reach": 1, "adapt_env_steps": 2}]
        for kind in ("dqn", "bc")
        for i, a in enumerate(rng.uniform(0.2, 0.8, 6))
    }
    _crossing_dose_folder(tmp_path, bases)
    results = dose_response.crossing_study(tmp_path, resamples=50)
    assert list(results) == ["policy+expert"]
    assert list(results["policy+expert"]) == ["mse_q", "mse_expert"]
    assert (tmp_path / "dose_crossing.png").stat().st_size > 0
    table = dose_response.to_markdown(results, "results/x").splitlines()
    assert table[0] == "Dose-response of `results/x` (verdict rule: docs/dose.md)."
    assert [row.split(" | ")[:3] for row in table[4:6]] == [
        ["| policy+expert", "mse_q", "dqn 6, bc 6"],
        ["| policy+expert", "mse_expert", "dqn 6, bc 6"],
    ]
    verdicts = [r.verdict for r in results["policy+expert"].values()]
    assert table[-1] == (
        f"Experiment verdict (every cell must hold): **{dose_response.combined_verdict(verdicts)}**"
    )
    block, text = dose_response.summarise(
        tmp_path, resamples=50, crossing=True
    )  # the crossing's reader
    assert list(block["results"]["policy+expert"]) == ["mse_q", "mse_expert"]
    assert text.splitlines()[0] == f"Dose-response of `{tmp_path}` (verdict rule: docs/dose.md)."


def _split_study(root, rules: tuple[float, float], bases: int = 6) -> None:
    """A dose study with the split Q error: base i has value error i, advantage error 2 i
    and agreement 1 - i / 10 under the source rule, and cost rising with i in each kind."""
    import json

    src, tgt = (f"{g:g}" for g in rules)
    (root / "ground-truth").mkdir(parents=True)
    (root / "ground-truth" / "summary.json").write_text(json.dumps({"rules_px": list(rules)}))
    (root / "q-errors").mkdir()
    names = [f"mse_r{src}", f"mse_expert_r{src}", f"value_r{src}", f"advantage_r{src}"]
    names += [f"agreement_r{src}", f"mse_r{tgt}"]
    rows = ["base,kind," + ",".join(names)]
    for kind in ("dqn", "bc"):
        for i in range(bases):
            rows.append(f"{kind}/{i},{kind},{3 * i + 1},{i + 1},{i},{2 * i},{1 - i / 10},0")
            run = root / "adapt" / f"{kind}/{i}" / "seed0"
            run.mkdir(parents=True)
            transfer = {"auc": 0.9 - 0.1 * i, "steps_to_reach": 1, "adapt_env_steps": 2}
            (run / "summary.json").write_text(json.dumps({"transfer": transfer}))
    (root / "q-errors" / "q_errors.csv").write_text("\n".join(rows) + "\n")


def test_a_folder_of_directions_gives_the_split_cells_per_direction(tmp_path) -> None:
    _split_study(tmp_path / "80-160", (80.0, 160.0))
    _split_study(tmp_path / "160-80", (160.0, 80.0))
    (tmp_path / "notes").mkdir()  # a folder that is not a study is not one of them
    assert dose_response.crossing_folders(tmp_path) == [tmp_path / "160-80", tmp_path / "80-160"]
    d = dose_response.load_crossing_dose(tmp_path / "80-160")
    assert d["value"].tolist()[:3] == [0.0, 1.0, 2.0]
    assert d["advantage"].tolist()[:3] == [0.0, 2.0, 4.0]
    assert d["disagreement"].tolist()[:3] == pytest.approx([0.0, 0.1, 0.2])
    results = dose_response.crossing_study(tmp_path, resamples=50)
    assert list(results) == ["policy+expert, 160 -> 80 px", "policy+expert, 80 -> 160 px"]
    for cells in results.values():
        assert list(cells) == ["mse_q", "mse_expert", "value", "advantage", "disagreement"]
        # cost rises with every measure within each kind: rho 1 in every cell
        assert all(r.spearman[0] == pytest.approx(1.0) for r in cells.values())
    assert (tmp_path / "dose_crossing_80-160.png").is_file()
    assert (tmp_path / "dose_crossing_160-80.png").is_file()
    assert not (tmp_path / "dose_crossing.png").exists()


def test_a_folder_without_a_dose_study_names_what_is_missing(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"no ground-truth/summary.json \(run study --design"):
        dose_response.crossing_study(tmp_path, resamples=10)
    _split_study(tmp_path / "80-160", (80.0, 160.0))
    (tmp_path / "80-160" / "q-errors" / "q_errors.csv").unlink()
    with pytest.raises(ValueError, match=r"no q-errors/q_errors.csv \(run study --design dose\)"):
        dose_response.crossing_study(tmp_path, resamples=10)


def test_the_splits_cells_are_reported_and_do_not_decide() -> None:
    def cell(verdict: str) -> dose_response.DoseResult:
        nan3 = (np.nan, np.nan, np.nan)
        return dose_response.DoseResult(
            {"dqn": 3}, 0.0, nan3, nan3, nan3, 1.0, {}, Verdict(verdict)
        )

    results = {
        "policy+expert, 80 -> 160 px": {
            "mse_q": cell("holds"),
            "mse_expert": cell("holds"),
            "value": cell("does not hold"),
            "advantage": cell("inconclusive"),
            "disagreement": cell("does not hold"),
        }
    }
    assert dose_response.experiment_verdict(results) == Verdict.HOLDS
    assert dose_response.to_markdown(results, "x").splitlines()[-1] == (
        "Experiment verdict (every Q-error cell must hold; the value, advantage and "
        "disagreement cells are reported and do not decide): **holds**"
    )
    results["policy+expert, 80 -> 160 px"]["mse_expert"] = cell("does not hold")
    assert dose_response.experiment_verdict(results) == Verdict.FAILS


def _grid_dose_folder(root, bases: int = 6) -> None:
    """``python -m grid --dose``'s two tables by hand: base i of each kind has MSEq 10 i + 1,
    MSE* i, and under each regime two retraining seeds whose costs and AUCs are known."""
    rows = ["base,kind,seed,episodes,mse_star,mse_q"]
    runs = ["base,regime,retrain_seed,epi,epi_censored,final_accuracy,auc"]
    for k, kind in enumerate(("policy", "random")):
        for i in range(bases):
            b = k * bases + i
            rows.append(f"{b},{kind},{i},20000,{i},{10 * i + 1}")
            for regime, shift in (("policy+expert", 0), ("random+expert", 1000)):
                for s in range(2):
                    cost = 100 * i + 10 * s + shift + k
                    epi = cost // 2  # not the column read: the censored one is
                    runs.append(f"{b},{regime},{s},{epi},{cost},1.0,{0.5 + 0.1 * s}")
    root.mkdir(parents=True, exist_ok=True)
    (root / "bases.csv").write_text("\n".join(rows) + "\n")
    # the runs in another order than the bases: they are matched by base, not by position
    (root / "runs.csv").write_text("\n".join([runs[0], *reversed(runs[1:])]) + "\n")


def test_the_grid_dose_folder_is_read_per_base_by_hand(tmp_path) -> None:
    _grid_dose_folder(tmp_path, bases=3)
    d = dose_response.load_grid_dose(tmp_path)
    assert list(d) == ["random+expert", "policy+expert"]  # the order of runs.csv
    p = d["policy+expert"]
    assert p["kind"].tolist() == ["policy"] * 3 + ["random"] * 3
    assert p["mse_q"].tolist() == [1.0, 11.0, 21.0] * 2
    assert p["mse_star"].tolist() == [0.0, 1.0, 2.0] * 2
    # the mean over the two seeds' censored episodes: 100 i + 5 (+ 1 for the second kind)
    assert p["cost"].tolist() == [5.0, 105.0, 205.0, 6.0, 106.0, 206.0]
    assert d["random+expert"]["cost"].tolist() == [1005.0, 1105.0, 1205.0, 1006.0, 1106.0, 1206.0]
    assert p["auc"] == pytest.approx([0.55] * 6, abs=1e-12)


def test_the_grid_study_gives_two_cells_per_regime_and_a_figure_each(tmp_path) -> None:
    _grid_dose_folder(tmp_path)
    block, text = dose_response.summarise(tmp_path, resamples=50)
    assert list(block["results"]) == ["random+expert", "policy+expert"]
    for regime in block["results"]:
        assert list(block["results"][regime]) == ["mse_q", "mse_star"]
        assert (tmp_path / f"dose_{regime}.png").stat().st_size > 0
    cell = block["results"]["policy+expert"]["mse_q"]
    # cost rises with the Q error inside each kind, exactly: every within-kind rank agrees
    assert cell["spearman"][0] == pytest.approx(1.0)
    assert cell["n_per_kind"] == {"policy": 6, "random": 6}
    lines = text.splitlines()
    assert lines[0] == f"Dose-response of `{tmp_path}` (verdict rule: docs/dose.md)."
    assert [row.split(" | ")[:3] for row in lines[4:8]] == [
        ["| random+expert", "mse_q", "policy 6, random 6"],
        ["| random+expert", "mse_star", "policy 6, random 6"],
        ["| policy+expert", "mse_q", "policy 6, random 6"],
        ["| policy+expert", "mse_star", "policy 6, random 6"],
    ]
    verdicts = [c["verdict"] for by in block["results"].values() for c in by.values()]
    assert block["verdict"] == dose_response.combined_verdict(verdicts)
    assert lines[-1] == f"Experiment verdict (every cell must hold): **{block['verdict']}**"


def _cell(verdict: str, rho: float) -> dose_response.DoseResult:
    return dose_response.DoseResult(
        n_per_kind={"a": 2, "b": 20},
        pooled_spearman=-0.123,
        spearman=(rho, rho - 0.25, rho + 0.125),
        kendall=(0.5, 0.25, 0.75),
        slope=(0.0123456, -0.5, 12345.0),
        permutation_p=0.01234,
        per_kind_spearman={"a": 1.0, "b": 0.5},
        verdict=verdict,
    )


def test_the_dose_table_is_written_out_by_hand() -> None:
    results = {"r1": {"mse_q": _cell("holds", 0.5)}, "r2": {"mse_star": _cell("inconclusive", 0.1)}}
    header = (
        "| retraining | Q error | bases per kind | pooled rho | within-kind rho [95% BCa] "
        "| within-kind tau [95% BCa] | slope per unit Q error [95% BCa] | permutation p | verdict |"
    )
    assert dose_response.to_markdown(results, "results/x") == "\n".join(
        [
            "Dose-response of `results/x` (verdict rule: docs/dose.md).",
            "",
            header,
            "|---|---|---|---:|---|---|---|---:|---|",
            "| r1 | mse_q | a 2, b 20 | -0.12 | 0.50 [0.25, 0.62] | 0.50 [0.25, 0.75] "
            "| 0.0123 [-0.5, 1.23e+04] | 0.0123 | **holds** |",
            "| r2 | mse_star | a 2, b 20 | -0.12 | 0.10 [-0.15, 0.23] | 0.50 [0.25, 0.75] "
            "| 0.0123 [-0.5, 1.23e+04] | 0.0123 | **inconclusive** |",
            "",
            "Experiment verdict (every cell must hold): **inconclusive**",
            "",
        ]
    )
    split = {"r1": {"mse_q": _cell("holds", 0.5), "value": _cell("does not hold", -0.5)}}
    assert dose_response.to_markdown(split, "x").splitlines()[-1] == (
        "Experiment verdict (every Q-error cell must hold; the value, advantage and "
        "disagreement cells are reported and do not decide): **holds**"
    )


def test_the_grid_study_draws_each_regimes_figure_with_its_labels(tmp_path, monkeypatch) -> None:
    _grid_dose_folder(tmp_path, bases=3)
    drawn = []
    monkeypatch.setattr(dose_response, "figure", lambda *args: drawn.append(args))
    dose_response.grid_study(tmp_path, resamples=20)
    assert [a[3] for a in drawn] == [
        tmp_path / "dose_random+expert.png",
        tmp_path / "dose_policy+expert.png",
    ]
    q, cost, kinds, _, title, xlabel, ylabel = drawn[1]
    assert q.tolist() == [1.0, 11.0, 21.0] * 2 and cost.tolist()[:3] == [5.0, 105.0, 205.0]
    assert kinds.tolist() == ["policy"] * 3 + ["random"] * 3
    assert title == "grid: retrained with policy+expert on the swapped task"
    assert xlabel == "log10 base MSEq (all Q-states, original task)"
    assert ylabel == "episodes to settle at 100% (never: 20,000)"


def test_the_dose_figure_draws_each_kinds_points_and_its_fitted_line(monkeypatch) -> None:
    """Read back from the figure before it is saved: one marker series per kind (log10 of the
    Q error, the cost) labelled with its count, a least-squares line in the same colour for a
    kind of more than two bases whose Q errors differ, and the labels and title as given."""
    saved = []
    monkeypatch.setattr(dose_response, "save_figure", lambda fig, path: saved.append((fig, path)))
    q = [1.0, 1.2, 1.44, 5.0, 5.0, 5.0, 2.0, 20.0]  # a's Q errors span less than 1
    cost = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 9.0]
    kinds = ["a"] * 3 + ["b"] * 3 + ["c"] * 2
    dose_response.figure(q, cost, kinds, "out.png", "the title", "the x", "the y")
    ((fig, path),) = saved
    assert path == "out.png" and tuple(fig.get_size_inches()) == (6.5, 4.5)
    (ax,) = fig.axes
    assert (ax.get_title(), ax.get_xlabel(), ax.get_ylabel()) == ("the title", "the x", "the y")
    assert ax.title.get_fontsize() == 9
    lines = ax.get_lines()
    dots = [ln for ln in lines if ln.get_marker() == "o"]
    fits = [ln for ln in lines if ln.get_marker() != "o"]
    assert [ln.get_label() for ln in dots] == ["a (n=3)", "b (n=3)", "c (n=2)"]
    assert all(ln.get_linestyle() == "None" and ln.get_markersize() == 4 for ln in dots)
    np.testing.assert_allclose(dots[0].get_xdata(), np.log10([1.0, 1.2, 1.44]))
    np.testing.assert_allclose(dots[2].get_ydata(), [7.0, 9.0])
    # only kind a gets a line (b's Q errors are equal, c has two bases): cost rises by 1 a
    # factor 1.2 of the Q error
    (fit,) = fits
    np.testing.assert_allclose(fit.get_xdata(), [0.0, np.log10(1.44)], atol=1e-12)
    np.testing.assert_allclose(fit.get_ydata(), [1.0, 3.0], atol=1e-12)
    assert fit.get_linestyle() == "-" and fit.get_linewidth() == 1
    assert fit.get_color() == dots[0].get_color() != dots[1].get_color()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [ln.get_label() for ln in dots]
    assert ax.get_legend().get_texts()[0].get_fontsize() == 7
    assert ax.xaxis.get_gridlines()[0].get_visible()
    assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3
    dose_response.pyplot().close(fig)


def _spy(monkeypatch, name: str) -> list[dict]:
    """Record the keyword arguments of every call of ``scipy.stats.NAME`` made by the module."""
    calls, real = [], getattr(dose_response.stats, name)

    def spy(*args, **kwargs):
        calls.append({**kwargs, "rng": kwargs["rng"].bit_generator.state})  # before it draws
        return real(*args, **kwargs)

    monkeypatch.setattr(dose_response.stats, name, spy)
    return calls


def _seeded(state: dict, seed: int) -> bool:
    return state == np.random.default_rng(seed).bit_generator.state


def test_the_bootstrap_and_the_permutation_are_asked_for_what_the_rule_says(monkeypatch) -> None:
    """BCa, unpaired, one kind per sample, the given resamples and a generator of the given
    seed; the permutation one-sided (greater), by pairings within kinds."""
    boot, perm = _spy(monkeypatch, "bootstrap"), _spy(monkeypatch, "permutation_test")
    kinds = _kinds(6, 2)
    rng = np.random.default_rng(3)
    q = rng.random(12)
    dose_response.within_kind_ci(
        dose_response.stratified_spearman, q, q + rng.random(12), kinds, 5, 40
    )
    (kw,) = boot
    assert _seeded(kw.pop("rng"), 5)
    assert kw == {"paired": False, "vectorized": False, "n_resamples": 40, "method": "BCa"}
    dose_response.within_kind_permutation(q, q, kinds, 6, 30)
    (kw,) = perm
    assert _seeded(kw.pop("rng"), 6)
    assert kw == {
        "permutation_type": "pairings",
        "vectorized": False,
        "n_resamples": 30,
        "alternative": "greater",
    }


def test_analyse_passes_its_seed_and_resamples_to_every_statistic(monkeypatch) -> None:
    seen = []
    real_ci, real_perm = dose_response.within_kind_ci, dose_response.within_kind_permutation
    monkeypatch.setattr(
        dose_response,
        "within_kind_ci",
        lambda f, q, c, k, s, r: seen.append((f, s, r)) or real_ci(f, q, c, k, s, r),
    )
    monkeypatch.setattr(
        dose_response,
        "within_kind_permutation",
        lambda q, c, k, s, r: seen.append(("p", s, r)) or real_perm(q, c, k, s, r),
    )
    kinds = _kinds(5, 2)
    q, cost = np.random.default_rng(0).random((2, 10))
    r = dose_response.analyse(q, cost, kinds, resamples=25, seed=9)
    assert seen == [
        (dose_response.stratified_spearman, 9, 25),
        (dose_response.stratified_kendall, 9, 25),
        (dose_response.kind_slope, 9, 25),
        ("p", 9, 25),
    ]
    assert r.permutation_p * 26 == pytest.approx(round(r.permutation_p * 26))  # of 25 + 1
    seen.clear()
    default, zero = (
        dose_response.analyse(q, cost, kinds, resamples=25),
        dose_response.analyse(q, cost, kinds, 25, 0),
    )
    assert default == zero and default.spearman != r.spearman  # the seed moves the CI
    assert {s for _, s, _ in seen} == {0}


def test_each_kinds_own_spearman_needs_three_bases() -> None:
    q = np.array([1.0, 2.0, 3.0, 4.0, 1.0, 2.0, 3.0, 1.0, 2.0])
    cost = np.array([1.0, 3.0, 2.0, 4.0, 3.0, 2.0, 1.0, 2.0, 1.0])
    kinds = np.array(["a"] * 4 + ["b"] * 3 + ["c"] * 2)
    r = dose_response.analyse(q, cost, kinds, resamples=20)
    assert list(r.per_kind_spearman) == ["a", "b", "c"]
    assert r.per_kind_spearman["a"] == pytest.approx(0.8)  # ranks 1 3 2 4 against 1 2 3 4
    assert r.per_kind_spearman["b"] == pytest.approx(-1.0)  # three bases are enough
    assert np.isnan(r.per_kind_spearman["c"])  # two bases: no correlation worth the name
    assert r.n_per_kind == {"a": 4, "b": 3, "c": 2}


def test_the_stratified_kendall_weighs_each_kind_by_its_pairs_by_hand() -> None:
    """A kind of one base has no pair and is skipped (the kinds after it still count); a kind
    of two has tau +-1 and 1 pair; of three, 3 pairs: the average is weighted 1 : 3."""
    q = np.array([5.0, 1.0, 2.0, 1.0, 2.0, 3.0])
    cost = np.array([0.0, 2.0, 1.0, 1.0, 3.0, 2.0])
    kinds = np.array(["one", "two", "two", "three", "three", "three"])
    tau3 = (2 - 1) / 3  # pairs (1,2) (1,3) concordant, (2,3) discordant
    expected = (1 * -1.0 + 3 * tau3) / 4
    assert dose_response.stratified_kendall(q, cost, kinds) == pytest.approx(expected)
    assert np.isnan(dose_response.stratified_kendall(q[:1], cost[:1], kinds[:1]))  # no pair at all


def test_the_kind_slope_is_one_slope_with_an_intercept_per_kind() -> None:
    q = np.array([1.0, 2.0, 3.0, 1.0, 2.0, 3.0])
    kinds = np.array(["a"] * 3 + ["b"] * 3)
    cost = 2.0 * q + np.where(kinds == "a", 10.0, -5.0)
    assert dose_response.kind_slope(q, cost, kinds) == pytest.approx(2.0)
    noisy = cost + np.array([0.1, -0.2, 0.1, 0.0, 0.0, 0.0])  # a's residuals sum to 0
    assert dose_response.kind_slope(q, noisy, kinds) == pytest.approx(2.0)


def test_a_constant_side_has_no_spearman_and_no_warning() -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(
            dose_response.stratified_spearman(
                [1.0, 1.0, 2.0, 2.0], [3.0, 4.0, 5.0, 6.0], ["a", "a", "b", "b"]
            )
        )


def test_unequal_kinds_are_permuted_by_hand_with_the_same_seed_and_resamples() -> None:
    q, cost = _unequal_kinds()
    got = dose_response.within_kind_permutation(q, cost, UNEQUAL, 3, 40)
    assert got == dose_response.stratified_permutation(q, cost, UNEQUAL, 3, 40)
    assert got != dose_response.stratified_permutation(q, cost, UNEQUAL, 4, 40)
    assert (got * 41) == pytest.approx(round(got * 41))


def test_a_folder_with_no_dose_study_is_one_clear_error(tmp_path) -> None:
    for where in (tmp_path / "missing", tmp_path):
        with pytest.raises(
            ValueError, match=r"^no ground-truth/summary\.json \(run study --design dose\)$"
        ):
            dose_response.crossing_folders(where)
    _crossing_dose_folder(
        tmp_path / "s", {"dqn/0": [{"auc": 0.5, "steps_to_reach": 1, "adapt_env_steps": 2}]}
    )
    (tmp_path / "s" / "q-errors" / "q_errors.csv").unlink()
    with pytest.raises(
        ValueError, match=r"^no q-errors/q_errors\.csv \(run study --design dose\)$"
    ):
        dose_response.crossing_study(tmp_path / "s", resamples=10)


def test_the_crossing_study_draws_each_directions_figure_with_its_labels(
    tmp_path, monkeypatch
) -> None:
    drawn = []
    monkeypatch.setattr(dose_response, "figure", lambda *args: drawn.append(args))
    _split_study(tmp_path / "80-160", (80.0, 160.0))
    _split_study(tmp_path / "160-80", (160.0, 80.0))
    dose_response.crossing_study(tmp_path, resamples=20)
    assert [a[3] for a in drawn] == [
        tmp_path / "dose_crossing_160-80.png",
        tmp_path / "dose_crossing_80-160.png",
    ]
    q, cost, kinds, _, title, xlabel, ylabel = drawn[1]
    assert q.tolist() == [3 * i + 1 for i in range(6)] * 2  # the MSE over both actions
    assert kinds.tolist() == ["dqn"] * 6 + ["bc"] * 6
    assert cost == pytest.approx([0.1 + 0.1 * i for i in range(6)] * 2)
    assert title == "crossing: adapted from 80 to 160 px (policy+expert)"
    assert xlabel == "log10 base Q MSE (both actions, source rule, Monte-Carlo truth)"
    assert ylabel == "adaptation cost: 1 - normalised AUC"
