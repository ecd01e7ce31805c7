"""Dose or kind: a pooled correlation made of two clusters is not "holds"; a within-kind one is."""

import numpy as np
import pytest

from intersection_adapt.analysis import dose


def _kinds(n: int, k: int) -> np.ndarray:
    return np.repeat([f"kind{j}" for j in range(k)], n)


def test_two_clusters_with_no_within_kind_effect_do_not_hold() -> None:
    rng = np.random.default_rng(0)
    kinds = _kinds(10, 2)
    # kind0: low Q error, low cost; kind1: high Q error, high cost; inside each, independent
    q = np.where(kinds == "kind0", 1.0, 30.0) + rng.random(20)
    cost = np.where(kinds == "kind0", 5000.0, 20000.0) + 1000 * rng.random(20)
    r = dose.analyse(q, cost, kinds, resamples=300)
    assert r.pooled_spearman > 0.7  # what the shipped report read as "holds"
    assert r.verdict != dose.HOLDS
    assert abs(r.spearman[0]) < 0.4 and r.spearman[1] < 0 < r.spearman[2]
    assert r.permutation_p > 0.05
    assert dose.combined_verdict([dose.HOLDS, r.verdict]) != dose.HOLDS


def test_a_real_within_kind_effect_holds() -> None:
    rng = np.random.default_rng(1)
    kinds = _kinds(10, 3)
    offset = {"kind0": 0.0, "kind1": 50.0, "kind2": -20.0}
    q = rng.random(30) * 10
    cost = 100 * q + np.array([offset[k] for k in kinds]) * 100 + rng.normal(0, 50, 30)
    r = dose.analyse(q, cost, kinds, resamples=300)
    assert r.verdict == dose.HOLDS and r.spearman[1] > 0
    assert r.kendall[0] > 0.5 and r.slope[1] > 50
    assert r.permutation_p < 0.01
    assert r.n_per_kind == {"kind0": 10, "kind1": 10, "kind2": 10}
    assert dose.combined_verdict([r.verdict, r.verdict]) == dose.HOLDS


def test_an_opposite_within_kind_effect_does_not_hold() -> None:
    # the shipped DQN bases: the lowest Q error settled slowest (rho = -0.71 inside the kind)
    rng = np.random.default_rng(2)
    kinds = _kinds(12, 2)
    q = rng.random(24)
    cost = -q * 10 + np.where(kinds == "kind1", 100.0, 0.0) + rng.normal(0, 0.5, 24)
    r = dose.analyse(q, cost, kinds, resamples=300)
    assert r.verdict == dose.FAILS


def test_the_stratified_statistics_reduce_to_the_usual_ones_for_one_kind() -> None:
    from scipy import stats

    rng = np.random.default_rng(3)
    q, cost = rng.random(15), rng.random(15)
    kinds = np.zeros(15, dtype=int)
    assert dose.stratified_spearman(q, cost, kinds) == pytest.approx(stats.spearmanr(q, cost)[0])
    assert dose.stratified_kendall(q, cost, kinds) == pytest.approx(stats.kendalltau(q, cost)[0])
    assert dose.kind_slope(q, 3 * q + 1, kinds) == pytest.approx(3.0)


def test_the_permutation_test_shuffles_only_within_kinds() -> None:
    kinds = _kinds(6, 2)
    q = np.concatenate([np.arange(6.0), np.arange(6.0) + 100])
    # within-kind perfect order: only the identity pairing (per kind) reaches rho = 1
    p = dose.within_kind_permutation(q, q, kinds, resamples=999)
    assert p < 0.01
    # unequal kinds: the same test by hand; the kinds' offsets alone give no evidence
    unequal = dose.within_kind_permutation(q[:11], q[:11], kinds[:11], resamples=999)
    assert unequal < 0.01
    rng = np.random.default_rng(4)
    noise = np.where(kinds == "kind0", 0.0, 100.0) + rng.random(12)
    assert dose.within_kind_permutation(q[:11], noise[:11], kinds[:11], resamples=999) > 0.05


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
