"""Behaviour policies, the batched learner against the torch reference, and that learning
happens."""

import numpy as np
import pytest

from grid import batched, reference
from grid.dp import true_q
from grid.learning import LearnerConfig, choose_action, draw_streams, network_seed
from grid.metrics import exact_accuracy, mse_star
from grid.network import from_flat, init_rows, q_table, to_flat
from grid.regimes import BY_NAME, REGIMES
from grid.world import ORIGINAL, SWAPPED, cell_features


@pytest.mark.parametrize(
    ("behaviour", "expected"),
    [("policy", 2), ("random", 3), ("expert", 1)],
)
def test_behaviour_picks_its_action(behaviour: str, expected: int) -> None:
    q_row = np.array([0.0, -1.0, 5.0, 4.0])
    assert choose_action(behaviour, q_row, random_action=3, expert_action=1) == expected


def test_unknown_behaviour_is_rejected() -> None:
    with pytest.raises(ValueError, match="unknown behaviour"):
        choose_action("greedy", np.zeros(4), 0, 0)


def test_regime_cycles() -> None:
    assert BY_NAME["random+policy+expert"].behaviour_codes() == (1, 0, 2)
    assert BY_NAME["supervised"].target == "supervised"
    assert [r.number for r in REGIMES] == list(range(1, 9))


def test_flat_layout_round_trips_through_torch() -> None:
    row = init_rows([7])[0]
    np.testing.assert_array_equal(to_flat(from_flat(row)), row)
    import torch

    with torch.no_grad():
        torch_q = from_flat(row)(torch.from_numpy(cell_features())).numpy()
    np.testing.assert_allclose(q_table(row[None], cell_features())[0], torch_q, atol=1e-5)


@pytest.mark.parametrize("target_entry", ["taken", "max"])
@pytest.mark.parametrize("world", [ORIGINAL, SWAPPED], ids=["original", "swapped"])
def test_batched_equals_single(target_entry: str, world) -> None:
    """Same seed, same arithmetic: every regime's parameters agree to float tolerance."""
    cfg = LearnerConfig(episodes=40, target_entry=target_entry)
    seeds = [network_seed(3, r.number) for r in REGIMES]
    rows = init_rows(seeds)
    streams = [draw_streams(s, cfg.episodes, world.max_steps, 7) for s in seeds]
    params, success = batched.train_batch(rows, list(REGIMES), world, cfg, streams)
    for i, regime in enumerate(REGIMES):
        row, succ = reference.train_single(rows[i], regime, world, cfg, streams[i])
        assert np.abs(row - rows[i]).max() > 1e-4, "training must move the parameters"
        np.testing.assert_allclose(params[i], row, atol=2e-6, err_msg=regime.name)
        np.testing.assert_array_equal(success[i], succ)


def _train(regime: str, episodes: int, seed: int = 0):
    cfg = LearnerConfig(episodes=episodes)
    rows = init_rows([seed])
    streams = [draw_streams(seed, episodes, 10, 7)]
    params, success = batched.train_batch(rows, [BY_NAME[regime]], ORIGINAL, cfg, streams)
    return rows, params, exact_accuracy(success[0])


def test_supervised_learning_reaches_full_accuracy() -> None:
    _, _, acc = _train("supervised", 1500)
    assert acc[0] < 1.0
    assert acc[-1] == 1.0


def test_q_learning_lowers_the_error_on_optimal_actions() -> None:
    rows, params, acc = _train("policy+expert", 3000)
    q_star = true_q(ORIGINAL)
    before = mse_star(q_table(rows, cell_features()), q_star)[0]
    after = mse_star(q_table(params, cell_features()), q_star)[0]
    assert after < 0.2 * before
    assert acc[-1] > acc[0]


def test_same_seed_same_result() -> None:
    a = _train("random+policy", 300, seed=5)
    b = _train("random+policy", 300, seed=5)
    np.testing.assert_array_equal(a[1], b[1])
    c = _train("random+policy", 300, seed=6)
    assert not np.array_equal(a[1], c[1])


def test_snapshots_along_training_are_the_shorter_runs_exactly() -> None:
    """A snapshot after k episodes is the network a k-episode run gives (Adam state and all):
    what lets a dose-response study take bases of several budgets from one run."""
    cfg = LearnerConfig(episodes=40)
    seeds = [network_seed(5, r.number) for r in REGIMES[:3]]
    rows = init_rows(seeds)
    streams = [draw_streams(s, cfg.episodes, ORIGINAL.max_steps, 7) for s in seeds]
    snaps = np.zeros((3, 4, rows.shape[1]), dtype=np.float32)
    params, _ = batched.train_batch(
        rows, list(REGIMES[:3]), ORIGINAL, cfg, streams, snapshots=snaps
    )
    np.testing.assert_array_equal(snaps[:, -1], params)
    short, _ = batched.train_batch(
        rows, list(REGIMES[:3]), ORIGINAL, LearnerConfig(episodes=20), streams
    )
    np.testing.assert_array_equal(snaps[:, 1], short)
    assert np.abs(snaps[:, 0] - snaps[:, 1]).max() > 0
    with pytest.raises(ValueError, match="k dividing the episodes"):
        batched.train_batch(
            rows, list(REGIMES[:3]), ORIGINAL, cfg, streams, snapshots=snaps[:, :3].copy()
        )


_TRAIN_AND_HASH = """
import hashlib, numpy as np
from grid import batched
from grid.learning import LearnerConfig, draw_streams
from grid.network import init_rows
from grid.regimes import BY_NAME
from grid.world import ORIGINAL
lc = LearnerConfig(episodes=200)
regimes = [BY_NAME[n] for n in ("policy", "random+expert", "policy+expert", "supervised")]
rows = init_rows([0, 1, 2, 3])
streams = [draw_streams(s, lc.episodes, ORIGINAL.max_steps, 7) for s in (5, 6, 7, 8)]
params, success = batched.train_batch(rows, regimes, ORIGINAL, lc, streams)
print(hashlib.sha256(params.tobytes() + success.tobytes()).hexdigest())
"""


def test_a_fresh_compile_gives_the_numbers_of_a_cached_one(tmp_path) -> None:
    """The kernel compiled in this process and the one read back from numba's cache run the
    same arithmetic: with ``fastmath`` they did not (the shipped grid folders of e26f781 were
    a fresh compile's; a run in a clone that had compiled before gave other numbers)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    run = [sys.executable, "-c", _TRAIN_AND_HASH]
    fresh = subprocess.run(run, env=env, capture_output=True, text=True, check=True)
    assert any(tmp_path.rglob("*.nbi")), "the first run left no cache"
    cached = subprocess.run(run, env=env, capture_output=True, text=True, check=True)
    assert fresh.stdout.strip() == cached.stdout.strip() != ""
    kernels = (batched._forward, batched._train_kernel, batched._greedy_success)
    assert not any(k.targetoptions.get("fastmath") for k in kernels)
