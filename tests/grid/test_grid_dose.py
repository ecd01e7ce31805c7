"""The grid's retraining of many networks (``grid/dose.py``): batching does not change a run,
and kept calls resume one."""

from __future__ import annotations

import numpy as np

from grid import dose
from grid.learning import LearnerConfig
from grid.network import init_rows
from grid.regimes import BY_NAME
from grid.world import SWAPPED


def test_a_runs_numbers_do_not_depend_on_how_the_networks_are_batched(monkeypatch) -> None:
    """``retrain_rows`` batches as many networks as ``STREAM_BYTES`` holds; one network per
    call gives every run's numbers exactly as one call for all."""
    rows = init_rows([0, 1, 2])
    regimes = [BY_NAME["policy+expert"], BY_NAME["random+expert"], BY_NAME["policy"]]
    lc = LearnerConfig(episodes=60)
    together = dose.retrain_rows(rows, regimes, [11, 12, 13], lc)
    one = 9 * lc.episodes * SWAPPED.max_steps  # the streams of one network: one a call
    monkeypatch.setattr(dose, "STREAM_BYTES", one)
    assert dose.retrain_rows(rows, regimes, [11, 12, 13], lc) == together
    assert len(together) == 3 and together[0] != together[1]


def test_kept_calls_are_read_back_and_a_damaged_one_is_trained_again(monkeypatch, tmp_path) -> None:
    """With ``parts``, every batched call is kept as it ends; a second pass trains none of
    them, and a call whose file is damaged (or of another shape) is trained again."""
    rows = init_rows([0, 1, 2])
    regimes = [BY_NAME["policy+expert"], BY_NAME["random+expert"], BY_NAME["policy"]]
    lc = LearnerConfig(episodes=60)
    monkeypatch.setattr(dose, "STREAM_BYTES", 9 * lc.episodes * SWAPPED.max_steps)
    first = dose.retrain_rows(rows, regimes, [11, 12, 13], lc, tmp_path)
    kept = sorted(tmp_path.glob("*.npy"))
    assert len(kept) == 3
    calls = []
    real = dose.train_batch
    monkeypatch.setattr(dose, "train_batch", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert dose.retrain_rows(rows, regimes, [11, 12, 13], lc, tmp_path) == first
    assert calls == []
    kept[0].write_bytes(b"not an array")
    np.save(kept[1], np.zeros((2, lc.n_evals)))
    assert dose.retrain_rows(rows, regimes, [11, 12, 13], lc, tmp_path) == first
    assert len(calls) == 2
    assert dose.retrain_rows(rows, regimes, [11, 12, 14], lc, tmp_path) != first  # another seed
