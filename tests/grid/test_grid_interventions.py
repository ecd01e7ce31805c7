"""The grid's interventions (grid/interventions.py) and the error decomposition they report."""

from __future__ import annotations

import numpy as np
import pytest

from grid import interventions as gi
from grid.__main__ import main
from grid.dp import true_q
from grid.learning import LearnerConfig
from grid.metrics import decompose, mse_q
from grid.network import init_rows, q_table
from grid.world import ORIGINAL, cell_features

TRUTH = true_q(ORIGINAL)
CELLS = ~np.isnan(TRUTH).all(axis=1)


@pytest.fixture(scope="module")
def exact_base() -> np.ndarray:
    return gi.fit_exact_q(7, steps=2000, lr=3e-3)


def _q(row: np.ndarray) -> np.ndarray:
    return q_table(row[None], cell_features())


def test_the_decomposition_sums_to_the_mse_and_agreement_counts_greedy_hits() -> None:
    q = q_table(init_rows([1, 2, 3]), cell_features()) * 50
    parts = decompose(q, TRUTH)
    assert parts["value"] + parts["advantage"] == pytest.approx(mse_q(q, TRUTH))
    exact = decompose(np.nan_to_num(TRUTH)[None], TRUTH)
    assert exact["value"][0] == exact["advantage"][0] == 0.0 and exact["agreement"][0] == 1.0
    flipped = np.nan_to_num(-TRUTH)[None]  # the worst action becomes the best everywhere
    assert decompose(flipped, TRUTH)["agreement"][0] == 0.0
    # a constant added to every action is all value error
    shifted = decompose(np.nan_to_num(TRUTH)[None] + 3.0, TRUTH)
    assert shifted["value"][0] == pytest.approx(9.0) and shifted["advantage"][0] == 0.0


def test_the_exact_q_base_is_near_the_truth(exact_base) -> None:
    assert mse_q(_q(exact_base), TRUTH)[0] < 1.0


@pytest.mark.parametrize("c", [10.0, 80.0])
def test_a_value_shift_keeps_every_greedy_action_and_moves_only_the_value_error(
    exact_base, c
) -> None:
    base, shifted = _q(exact_base), _q(gi.value_shift(exact_base, c))
    assert (base.argmax(axis=2) == shifted.argmax(axis=2)).all()  # on all 9 cells
    before, after = decompose(base, TRUTH), decompose(shifted, TRUTH)
    assert after["advantage"] == pytest.approx(before["advantage"], abs=1e-6)
    assert np.sqrt(after["value"][0]) == pytest.approx(c, rel=0.01)


@pytest.mark.parametrize("e", [10.0, 40.0])
def test_an_advantage_perturbation_holds_the_value_error_and_has_the_asked_rms(
    exact_base, e
) -> None:
    row = gi.advantage_perturbation(exact_base, e, seed=3)
    before, after = decompose(_q(exact_base), TRUTH), decompose(_q(row), TRUTH)
    assert after["value"] == pytest.approx(before["value"], abs=1e-4)
    assert np.sqrt(after["advantage"][0]) == pytest.approx(e, rel=0.01)
    assert (row[: gi.W2] == exact_base[: gi.W2]).all()  # the features are untouched


def test_a_head_reset_keeps_the_features_and_shrinking_mixes_a_fresh_init(exact_base) -> None:
    reset = gi.head_reset(exact_base, seed=4)
    assert (reset[: gi.W2] == exact_base[: gi.W2]).all()
    assert not np.allclose(reset[gi.W2 :], exact_base[gi.W2 :])
    fresh = init_rows([4])[0]
    mixed = gi.shrink_perturb(exact_base, 0.5, 0.1, seed=4)
    assert mixed == pytest.approx(0.5 * exact_base + 0.1 * fresh, abs=1e-6)


def test_every_variant_of_a_base_retrains_on_the_same_streams(monkeypatch) -> None:
    seen = {}

    def fake(rows, regimes, seeds, lc, parts):
        seen["seeds"] = seeds
        return [{"epi": None, "epi_censored": 1, "final_accuracy": 0.0, "auc": 0.0}] * len(rows)

    monkeypatch.setattr(gi, "retrain_rows", fake)
    cfg = gi.InterventionConfig(base_seeds=2, fit_steps=5, retrain_seeds=3)
    out = gi.run_interventions(cfg)
    n = len(cfg.variants())
    assert len(out["variants"]) == 2 * n and len(out["runs"]) == 2 * n * 2 * 3
    seeds = np.array(seen["seeds"]).reshape(2, n, 2, 3)
    assert (seeds == seeds[:, :1]).all()  # the same seeds for every variant of a base
    assert len(np.unique(seeds)) == 2 * 2 * 3  # and different ones across bases, regimes, seeds


def test_bad_designs_are_refused() -> None:
    with pytest.raises(ValueError, match="shrink"):
        gi.InterventionConfig(shrink_levels=(1.0,))
    with pytest.raises(ValueError, match="regime"):
        gi.InterventionConfig(retrain_regimes=("nope",))
    assert main(["--dose", "--interventions", "--out", "/nonexistent/x"]) == 2


def test_a_tiny_study_reports_each_variants_decomposed_errors() -> None:
    cfg = gi.InterventionConfig(
        base_seeds=1, fit_steps=50, retrain_seeds=1, learner=LearnerConfig(episodes=20)
    )
    res = gi.run_interventions(cfg)
    assert [v["ladder"] for v in res["variants"]][:2] == ["base", "value"]
    assert {"original_value", "swapped_advantage", "original_agreement"} <= set(res["variants"][0])


def test_the_value_ladder_shifts_both_ways_and_the_cost_is_named() -> None:
    """Rule 5's symmetric ladder is the default, a zero shift is no variant, and a run's cost
    is named in the record's settings (rule 6: 1 - AUC)."""
    from grid.interventions import InterventionConfig

    cfg = InterventionConfig()
    assert sorted(cfg.value_levels) == [-80.0, -40.0, -20.0, -10.0, 10.0, 20.0, 40.0, 80.0]
    assert cfg.cost == "1-auc"
    assert [level for ladder, level in cfg.variants() if ladder == "value"] == list(
        cfg.value_levels
    )
    for bad in ({"value_levels": (0.0, 10.0)}, {"advantage_levels": (-1.0,)}, {"cost": "time"}):
        with pytest.raises(ValueError):
            InterventionConfig(**bad)
