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
    with pytest.raises(ValueError, match="same number of bases per kind"):
        dose.within_kind_permutation(q[:11], q[:11], kinds[:11])
    # within-kind perfect order: only the identity pairing (per kind) reaches rho = 1
    p = dose.within_kind_permutation(q, q, kinds, resamples=999)
    assert p < 0.01
