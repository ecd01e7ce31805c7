"""The statistics that judge a ladder (analysis/intervention_stats.py), by hand: the slopes and
effects on small designs, the bootstrap and permutation pieces, the verdicts at their
thresholds, and the numbers following their seeds and documented defaults."""

from __future__ import annotations

import numpy as np
import pytest

from intersection_adapt.analysis import intervention_stats as ivs
from intersection_adapt.vocab import Ladder, Verdict

H, F, INC = Verdict.HOLDS, Verdict.FAILS, Verdict.INCONCLUSIVE


def _design(seed: int = 0):
    """3 bases x doses 1 / 2 / 4 x 4 runs: cost = base intercept + 0.1 dose + noise."""
    rng = np.random.default_rng(seed)
    base = np.repeat(["a", "b", "c"], 12)
    dose = np.tile(np.repeat([1.0, 2.0, 4.0], 4), 3)
    intercept = {"a": 0.2, "b": 0.4, "c": 0.3}
    cost = np.array([intercept[b] for b in base]) + 0.1 * dose + rng.normal(0, 0.01, 36)
    return dose, cost, base


def test_the_slope_is_each_bases_centred_least_squares_along_the_last_axis() -> None:
    """Two bases with doses 0 and 1 (the centred doses' squares sum to exactly 1): cost rises
    by 2 in one and 4 in the other, 3 on average; a leading axis of resamples is kept."""
    base, dose = np.array([0, 0, 1, 1]), np.array([0.0, 1.0, 0.0, 1.0])
    cost = np.array([[10.0, 12.0, 50.0, 54.0], [0.0, 0.0, 7.0, 7.0], [1.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(ivs.fixed_effect_slope(cost, base, dose), [3.0, 0.0, 0.0])
    assert np.isnan(ivs.fixed_effect_slope(cost[0], base, np.ones(4)))
    flat = ivs.fixed_effect_slope(cost, base, np.ones(4))
    assert flat.shape == (3,) and np.isnan(flat).all()


def test_the_effect_is_the_slope_times_the_dose_range_as_a_share_of_the_budget() -> None:
    """Doses 1 to 4 (range 3) at slope 0.1: an effect of 0.3 of a budget of 1, 0.15 of 2; its
    CI lies close around it (noise of SD 0.01)."""
    dose, cost, base = _design()
    value, low, high = ivs.effect_ci(dose, cost, base, budget=1.0, resamples=400)
    assert value == pytest.approx(0.3, abs=0.01) and low < value < high
    assert high - low < 0.05
    half = ivs.effect_ci(dose, cost, base, budget=2.0, resamples=400)
    np.testing.assert_allclose(half, np.array([value, low, high]) / 2, rtol=1e-9)


def test_the_per_base_effect_skips_a_base_whose_dose_does_not_vary() -> None:
    """Base x has one dose (left out); a rises by 1 over doses 0-1, b by 6 over 0-3: mean 3.5,
    along a leading axis of resamples too; with no varying base it is NaN of that shape."""
    cell_base = np.array(["x", "x", "a", "a", "b", "b"])
    cell_dose = np.array([2.0, 2.0, 0.0, 1.0, 0.0, 3.0])
    cost = np.array([[9.0, 1.0, 0.0, 1.0, 0.0, 6.0], [5.0, 5.0, 1.0, 1.0, 2.0, 0.0]])
    np.testing.assert_allclose(ivs.per_base_effect(cost, cell_base, cell_dose), [3.5, -1.0])
    none = ivs.per_base_effect(cost, cell_base, np.zeros(6))
    assert none.shape == (2,) and np.isnan(none).all()


def test_the_per_base_ci_stays_within_the_bases_own_effects() -> None:
    """Base a's doses 0 and 1, b's 0 and 3, neither rising; b sits 5 higher. Each base's own
    effect is 0, so every resample's is 0: a slope pooled over bases would see b's intercept
    as a rise. At a budget of 2, base a's own rise of 2 reads 1."""
    dose = [0, 0, 1, 1, 0, 0, 3, 3]
    cost = [0.0, 0.0, 0.0, 0.0, 5.0, 5.0, 5.0, 5.0]
    base = ["a"] * 4 + ["b"] * 4
    assert ivs.per_base_effect_ci(dose, cost, base, 1.0, resamples=200) == (0.0, 0.0, 0.0)
    rise = ivs.per_base_effect_ci([0, 1], [0.0, 2.0], ["a", "a"], 2.0, resamples=50)
    assert rise == (1.0, 1.0, 1.0)


def test_the_per_base_ci_resamples_every_run_of_a_cell() -> None:
    """One base; the cell at dose 1 holds runs 10, 0 x 9. A resample of its 10 runs has mean
    0-3 at the upper 2.5% (P(four or more 10s) = 0.013); drawing one run, or never the first,
    would put the bound at 10 or at 0."""
    dose = [0.0] * 10 + [1.0] * 10
    cost = [0.0] * 10 + [10.0] + [0.0] * 9
    value, low, high = ivs.per_base_effect_ci(dose, cost, ["a"] * 20, 1.0, resamples=4000)
    assert value == pytest.approx(1.0) and low == 0.0 and 2.0 <= high <= 3.0


def test_the_within_base_p_is_scipys_formula() -> None:
    """Costs equal within each base: every shuffle gives the observed slope, so p = (1 + R) /
    (1 + R) = 1; the permutation draws follow the seed."""
    base = ["a"] * 4 + ["b"] * 4
    dose = [0, 1, 2, 3] * 2
    cost = [1.0] * 4 + [3.0] * 4
    assert ivs.within_base_permutation(dose, cost, base, +1, resamples=99) == 1.0
    d, c, b = _design()
    c = c + np.random.default_rng(1).normal(0, 0.5, c.size)  # a slope the noise hides
    p = ivs.within_base_permutation(d, c, b, +1, seed=4, resamples=199)
    assert 0.0 < p < 1.0 and (p * 200) == pytest.approx(round(p * 200))
    assert p == ivs.within_base_permutation(d, c, b, +1, seed=4, resamples=199)


@pytest.mark.parametrize(
    ("effect", "p", "direction", "censored", "verdict"),
    [
        ((0.1, 0.02, 0.2), 0.01, 1, 0.0, H),
        ((0.1, 0.0, 0.2), 0.01, 1, 0.0, INC),  # the CI touches 0
        ((0.1, 0.02, 0.2), 0.05, 1, 0.0, INC),  # p at 0.05 is not below it
        ((0.1, 0.02, 0.2), 0.5, 1, 0.0, INC),
        ((0.0, -0.1, 0.1), 0.01, 1, 0.0, INC),  # p small, CI across 0
        ((0.0, -0.1, 0.04), 0.5, 1, 0.0, F),
        ((0.0, -0.1, ivs.MARGIN), 0.5, 1, 0.0, INC),  # the CI reaches the margin
        ((0.0, -0.1, 0.04), 0.5, 1, 0.5, F),  # half censored: a rise could still be seen
        ((0.0, -0.1, 0.04), 0.5, 1, 0.6, INC),
        ((0.0, -0.04, 0.1), 0.5, -1, 0.9, F),  # a predicted fall: censoring does not matter
        ((-0.1, -0.2, -0.02), 0.01, -1, 0.0, H),
        ((0.1, np.nan, 0.2), 0.01, 1, 0.0, INC),
        ((0.1, 0.02, np.inf), 0.01, 1, 0.0, INC),
    ],
)
def test_the_ladder_verdict_at_its_thresholds(effect, p, direction, censored, verdict) -> None:
    assert ivs.ladder_verdict(effect, p, direction, censored) == verdict


def test_the_ladder_verdict_reads_no_censoring_unless_told() -> None:
    assert ivs.ladder_verdict((0.0, -0.1, 0.04), 0.5, 1) == F


def test_an_analysed_ladder_is_its_pieces_at_its_seed() -> None:
    """``analyse_ladder`` passes its seed and resamples to each statistic (the permutation at
    five times the resamples, at least 4,995) and the untouched base's censored share to both
    verdicts; means per level are shares of the budget."""
    dose, cost, base = _design()
    level = dose.copy()
    level[dose == 1.0] = 0.0  # the untouched base at level 0 (the value ladder's)
    censored = dose == 1.0  # every untouched run never settled
    flat = np.where(censored, 1.0, cost)  # a flat ladder at the budget cannot rise
    r = ivs.analyse_ladder(Ladder.VALUE, "cell", level, dose, flat, base, censored, 2.0, 3, 400)
    assert r.old_effect == ivs.effect_ci(dose, flat, base, 2.0, 3, 400)
    assert r.effect == ivs.per_base_effect_ci(dose, flat, base, 2.0, 3, 400)
    assert r.permutation_p == ivs.within_base_permutation(dose, flat, base, 1, 3, 4995)
    assert r.levels == [0.0, 2.0, 4.0] and r.base_censored == 1.0
    assert r.mean_cost[0] == 0.5  # the budget's cost 1 is half of a budget of 2
    assert r.mean_dose == pytest.approx([1.0, 2.0, 4.0])
    assert (r.n_bases, r.runs_per_level) == (3, 4) and isinstance(r.runs_per_level, int)
    assert r.verdict == ivs.ladder_verdict(r.effect, r.permutation_p, 1, 1.0)
    assert r.old_verdict == ivs.ladder_verdict(r.old_effect, r.permutation_p, 1, 1.0)
    assert r.permutation_p > 0.05 and r.old_verdict == INC  # censored, so not "does not hold"
    many = ivs.analyse_ladder(Ladder.VALUE, "cell", level, dose, cost, base, censored, 1.0, 3, 1200)
    assert many.permutation_p == ivs.within_base_permutation(dose, cost, base, 1, 3, 6000)


def test_the_contrast_is_the_mean_of_per_base_differences() -> None:
    """a minus b per base: 2 in base 0, 4 in base 1 (b's base 1 runs far apart), so 3; at a
    budget of 2, 1.5. Runs of another base never enter a base's difference."""
    cost_a = [3.0, 3.0, 14.0, 14.0]
    cost_b = [1.0, 1.0, 6.0, 14.0]
    base_a = base_b = [0, 0, 1, 1]
    value, low, high = ivs.contrast_ci(cost_a, cost_b, base_a, base_b, 1.0, resamples=300)
    assert value == 3.0 and low < 3.0 < high
    assert low >= 1.0 - 1e-9 and high <= 5.0 + 1e-9  # b's base-1 mean between 6 and 14
    half = ivs.contrast_ci(cost_a, cost_b, base_a, base_b, 2.0, resamples=300)
    np.testing.assert_allclose(half, np.array([value, low, high]) / 2, rtol=1e-9)
    exact = ivs.contrast_ci([2.0, 2.0], [1.0, 1.0], [0, 0], [0, 0], 1.0)
    assert exact == (1.0, 1.0, 1.0)  # no spread: every resample would give it


def test_every_statistic_follows_its_seed_and_its_documented_defaults() -> None:
    """The defaults (seed 0; 2,000 resamples, 9,999 for the permutation) are what a call gets,
    and the same seed gives the same numbers."""
    dose, cost, base = _design()
    cost = cost + np.random.default_rng(2).normal(0, 0.05, cost.size)
    assert ivs.effect_ci(dose, cost, base, 1.0) == ivs.effect_ci(dose, cost, base, 1.0, 0, 2000)
    assert ivs.effect_ci(dose, cost, base, 1.0, 5, 300) == ivs.effect_ci(
        dose, cost, base, 1.0, 5, 300
    )
    per = ivs.per_base_effect_ci
    assert per(dose, cost, base, 1.0) == per(dose, cost, base, 1.0, 0, 2000)
    assert per(dose, cost, base, 1.0, 7, 200) == per(dose, cost, base, 1.0, 7, 200)
    perm = ivs.within_base_permutation
    hidden = cost + np.random.default_rng(4).normal(0, 1.0, cost.size)  # p well inside (0, 1)
    assert 0.05 < perm(dose, hidden, base, 1, 0, 999) < 0.95
    assert perm(dose, hidden, base, 1) == perm(dose, hidden, base, 1, 0, 9999)
    assert perm(dose, hidden, base, 1) != perm(dose, hidden, base, 1, 1, 9999)
    assert perm(dose, cost, base, -1, 6, 99) == perm(dose, cost, base, -1, 6, 99)
    level = np.where(dose == 1.0, 0.0, dose)
    censored = np.zeros(dose.size, bool)
    args = (Ladder.VALUE, "c", level, dose, cost, base, censored, 1.0)
    assert ivs.analyse_ladder(*args) == ivs.analyse_ladder(*args, 0, 2000)
    a, b = cost[:12], cost[12:24]
    owners = base[:12]
    con = ivs.contrast_ci
    assert con(a, b, owners, owners, 1.0) == con(a, b, owners, owners, 1.0, 0, 2000)
    assert con(a, b, owners, owners, 1.0, 8, 300) == con(a, b, owners, owners, 1.0, 8, 300)


def test_the_numbers_are_float64_whatever_the_inputs_precision() -> None:
    """float32 inputs (exactly representable in float64) give the float64 numbers bit for bit:
    every input is read as float64 before any arithmetic."""
    dose, cost, base = _design()
    d32, c32 = dose.astype(np.float32), cost.astype(np.float32)
    d64, c64 = d32.astype(float), c32.astype(float)
    assert ivs.effect_ci(d32, c32, base, 1.0, resamples=200) == ivs.effect_ci(
        d64, c64, base, 1.0, resamples=200
    )
    assert ivs.per_base_effect_ci(d32, c32, base, 1.0, resamples=100) == ivs.per_base_effect_ci(
        d64, c64, base, 1.0, resamples=100
    )
    assert ivs.within_base_permutation(d32, c32, base, 1, resamples=99) == (
        ivs.within_base_permutation(d64, c64, base, 1, resamples=99)
    )
    cells = np.array([0, 0, 1, 1])
    cd32, cc32 = (
        np.array([0.1, 0.7, 0.3, 0.9], np.float32),
        np.array([0.3, 0.1, 0.7, 0.2], np.float32),
    )
    assert ivs.fixed_effect_slope(cc32, cells, cd32) == ivs.fixed_effect_slope(
        cc32.astype(float), cells, cd32.astype(float)
    )
    assert ivs.per_base_effect(cc32, cells, cd32) == ivs.per_base_effect(
        cc32.astype(float), cells, cd32.astype(float)
    )
    level = np.where(dose == 1.0, 0.0, dose).astype(np.float32)
    censored = np.zeros(dose.size, bool)
    r32 = ivs.analyse_ladder(Ladder.VALUE, "c", level, d32, c32, base, censored, 1.0, 0, 100)
    r64 = ivs.analyse_ladder(
        Ladder.VALUE, "c", level.astype(float), d64, c64, base, censored, 1.0, 0, 100
    )
    assert r32 == r64
    a, b = c32[:12], c32[12:24]
    assert ivs.contrast_ci(a, b, base[:12], base[:12], 1.0, resamples=100) == ivs.contrast_ci(
        a.astype(float), b.astype(float), base[:12], base[:12], 1.0, resamples=100
    )


def test_runs_and_their_bases_must_pair_one_to_one() -> None:
    with pytest.raises(ValueError):
        ivs.effect_ci([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], ["a", "a"], 1.0, resamples=10)
    with pytest.raises(ValueError):
        ivs.within_base_permutation([0.0, 1.0], [0.0, 1.0, 2.0], ["a", "a", "a"], 1, resamples=9)


def test_the_permutation_shuffles_within_each_base_and_no_further() -> None:
    """Three bases, each's costs equal (1, 3, 5): no shuffle within a base moves the slope, so
    p = 1; a shuffle across bases would. One base with one run at dose 0 and three at dose
    1 (cost 6 in one of them): the observed slope 2 recurs when the 6 stays at dose 1 (3 in
    4 shuffles), so p is about 3/4."""
    base = np.repeat(["a", "b", "c"], 4)
    dose = np.tile([0.0, 1.0, 2.0, 3.0], 3)
    cost = np.repeat([1.0, 3.0, 5.0], 4)
    assert ivs.within_base_permutation(dose, cost, base, +1, resamples=199) == 1.0
    p = ivs.within_base_permutation([0, 1, 1, 1], [0.0, 0.0, 0.0, 6.0], ["a"] * 4, +1, 0, 4000)
    assert p == pytest.approx(0.75, abs=0.025)
