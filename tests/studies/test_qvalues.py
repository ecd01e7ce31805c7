"""Monte-Carlo expert Q: a roll-out's discounted return on hand-built scenes, the table's shape
and standard errors, and a model's error against it."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from intersection_adapt.config import load_scenario
from intersection_adapt.studies.qvalues import QTable, estimate, q_errors, rollout_return
from intersection_adapt.world.env import GO, STOP
from intersection_adapt.world.expert import GapExpert
from intersection_adapt.world.rules import judge
from tests.conftest import scene

SMOKE = load_scenario("smoke")
GAMMA = 0.99


def _direct_return(env, actions) -> float:
    """The discounted scaled return of playing ``actions`` (then GO) in ``env`` itself."""
    total, discount, done, k = 0.0, 1.0, False, 0
    while not done:
        a = actions[k] if k < len(actions) else GO
        _, _, done, _, info = env.step(a)
        total += discount * judge(info, env.gap_px, env.rewards).reward * env.rewards.scale
        discount *= GAMMA
        k += 1
    return total


def test_rollout_return_on_an_empty_crossing_is_the_discounted_reward_sum() -> None:
    env = scene("gap80", [40.0, -45.0], speed_mps=0.0)  # no car comes near
    before = env.unwrapped.vehicle.position.copy()
    q_go = rollout_return(env, GO, GapExpert(80.0), GAMMA, seed=1)
    np.testing.assert_array_equal(env.unwrapped.vehicle.position, before)  # only a clone moved
    assert q_go == pytest.approx(_direct_return(env, [GO]))  # the same steps, played for real
    scale = env.rewards.scale
    assert 0 < q_go < 3000 * scale  # a safe crossing, discounted, after a few -1 steps


def test_going_into_a_stopped_car_is_worth_less_than_waiting() -> None:
    env = scene("gap80", [1.0, -30.0], speed_mps=0.0)  # a stopped car blocks the crossing
    expert = GapExpert(80.0)
    q_go = rollout_return(env, GO, expert, GAMMA, seed=2)
    q_stop = rollout_return(env, STOP, expert, GAMMA, seed=3)
    assert expert.act(env) == STOP
    assert q_go < 0 and q_stop > q_go
    assert q_go == pytest.approx(_direct_return(env, [GO]))  # (this plays the env itself)


@pytest.fixture(scope="module")
def table() -> QTable:
    from intersection_adapt.seeds import eval_seeds
    from intersection_adapt.world.env import make_env

    env = make_env(SMOKE)
    return estimate(env, eval_seeds(1_000_000, 2, 2), rollouts=2, gamma=GAMMA, every=4, seed=0)


def test_the_table_has_states_from_both_sources_and_two_actions(table) -> None:
    n = len(table.q)
    assert n > 4 and table.q.shape == (n, 2) and table.se.shape == (n, 2)
    assert table.obs.shape == (n, SMOKE.scene.observed_ado + 6)
    assert set(table.source) == {"expert", "random"}
    assert np.all(table.se >= 0) and np.all(np.isfinite(table.q))
    assert set(np.unique(table.expert_action)) <= {STOP, GO}
    # the expert is conservative (it waits for a gap with a 1 m margin), so waiting may cost a
    # few steps against going; it never takes the action that throws a safe crossing away
    idx = np.arange(n)
    gain = table.q[idx, table.expert_action] - table.q[idx, 1 - table.expert_action]
    safe = SMOKE.rewards.safe_crossing * SMOKE.rewards.scale
    assert gain.min() > -safe and gain.max() > safe


def test_save_and_load_round_trip(table, tmp_path) -> None:
    path = tmp_path / "q.npz"
    table.save(path)
    back = QTable.load(path)
    for name in ("obs", "q", "se", "expert_action", "source"):
        np.testing.assert_array_equal(getattr(back, name), getattr(table, name))


class _Exact:
    """A model whose Q-network returns the table's values plus ``offset``."""

    def __init__(self, table: QTable, offset: np.ndarray):
        lookup = {
            o.tobytes(): q for o, q in zip(table.obs.astype(np.float32), table.q, strict=True)
        }
        self.q_net = lambda x: th.as_tensor(
            np.array([lookup[r.tobytes()] for r in x.numpy()]) + offset, dtype=th.float32
        )


def test_q_errors_are_zero_for_the_truth_and_the_offset_squared_otherwise(table) -> None:
    exact = q_errors(_Exact(table, np.zeros(2)), table)
    assert exact["mse_both"] == pytest.approx(0.0, abs=1e-6)
    shifted = q_errors(_Exact(table, np.array([0.0, 2.0])), table)
    assert shifted["mse_both"] == pytest.approx(2.0, rel=1e-4)  # (0 + 4) / 2
    on_expert = np.mean(np.where(table.expert_action == 1, 4.0, 0.0))
    assert shifted["mse_expert_action"] == pytest.approx(on_expert, rel=1e-4)
