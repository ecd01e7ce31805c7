"""The grid's retraining of many networks (``grid/dose.py``): batching does not change a run."""

from __future__ import annotations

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
