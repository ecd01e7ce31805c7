"""Bases as the unit (``analysis/clustered.py``): the design's least p, the permutation test's
exact and random paths, Holm at its boundary and the detectable effect, by hand."""

import numpy as np
import pytest
from scipy import stats

from intersection_adapt.analysis import clustered


def mean_difference(a: list, b: list) -> float:
    return float(np.mean(a) - np.mean(b))


def test_the_least_p_of_unequal_sides_is_one_over_the_splits() -> None:
    assert clustered.splits(2, 3) == 10
    assert clustered.smallest_p(2, 3) == pytest.approx(1 / 10)  # no mirror split
    assert clustered.smallest_p(3, 3) == pytest.approx(2 / 20)
    # exactly as many splits as the design enumerates: still exact
    exact = clustered.Permutation(max_exact=20, draws=4)  # few draws would floor it at 0.2
    assert clustered.smallest_p(3, 3, exact) == pytest.approx(0.1)
    # one more than it enumerates: random splits floor it at 1 / (1 + draws)
    random = clustered.Permutation(max_exact=19, draws=4)
    assert clustered.smallest_p(3, 3, random) == pytest.approx(1 / 5)


def test_a_design_of_exactly_max_exact_splits_is_enumerated() -> None:
    a, b = [[10.0], [11.0]], [[0.0], [1.0]]  # 6 splits, the observed one and its mirror extreme
    exact = clustered.Permutation(max_exact=6, draws=1000)
    assert clustered.permutation_p(a, b, mean_difference, exact) == pytest.approx(2 / 6)


def test_random_splits_count_the_observed_one_and_follow_their_seed() -> None:
    """Every split of equal groups is as extreme as the observed one: p = (1 + draws) / (1 +
    draws) = 1; a seeded design repeats its p, and another seed draws other splits."""
    equal = [[1.0]] * 3, [[1.0]] * 4
    design = clustered.Permutation(max_exact=0, draws=50)
    assert clustered.permutation_p(*equal, mean_difference, design) == 1.0
    a = [[5.0], [1.0], [4.0]]
    b = [[0.0], [3.0], [2.0], [6.0], [-1.0]]
    ps = {
        seed: clustered.permutation_p(
            a, b, mean_difference, clustered.Permutation(max_exact=0, draws=200, seed=seed)
        )
        for seed in range(6)
    }
    again = clustered.permutation_p(
        a, b, mean_difference, clustered.Permutation(max_exact=0, draws=200, seed=3)
    )
    assert again == ps[3]
    assert len(set(ps.values())) > 1
    assert all(p == pytest.approx(round(p * 201) / 201) for p in ps.values())


def test_holm_rejects_a_p_equal_to_its_threshold() -> None:
    assert clustered.holm([0.025, 0.05], 0.05) == [True, True]  # 0.025 <= 0.05 / 2, 0.05 <= 0.05
    assert clustered.holm([0.03, 0.026], 0.05) == [False, False]  # 0.026 > 0.05 / 2 stops it
    assert clustered.holm_threshold([0.03, 0.026], 0.05, 0) == pytest.approx(0.05)


def test_the_detectable_effect_is_the_two_sided_normal_formula() -> None:
    want = (stats.norm.ppf(1 - 0.01 / 2) + stats.norm.ppf(0.8)) * 0.5
    assert clustered.detectable(0.5, 0.01) == pytest.approx(want)
    assert clustered.detectable(0.5, 0.01) == pytest.approx(1.7087, abs=1e-4)
    assert clustered.detectable(2.0, 0.05, power=0.9) == pytest.approx(
        (1.959964 + 1.281552) * 2.0, abs=1e-5
    )
