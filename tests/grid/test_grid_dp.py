"""Exact Q-values against values worked out by hand (gamma = 1)."""

import numpy as np
import pytest

from grid.dp import expert_actions, optimal_mask, stationary_q, time_indexed_q, true_q
from grid.world import ORIGINAL, SWAPPED, GridWorld, cell_index

UP, DOWN, LEFT, RIGHT = range(4)


@pytest.mark.parametrize(
    ("world", "cell", "action", "q"),
    [
        (ORIGINAL, (0, 1), LEFT, 20.0),  # straight into green
        (ORIGINAL, (0, 2), LEFT, 19.0),  # -1, then +20
        (ORIGINAL, (0, 2), DOWN, -20.0),  # red
        (ORIGINAL, (1, 1), LEFT, 15.0),  # brown -5, then up +20
        (ORIGINAL, (2, 0), RIGHT, 17.0),  # round the brown cell: -1 -1 -1 +20
        (ORIGINAL, (2, 0), UP, 15.0),
        (ORIGINAL, (2, 2), UP, -20.0),
        (ORIGINAL, (2, 2), DOWN, -100.0),
        (SWAPPED, (1, 1), RIGHT, 20.0),
        (SWAPPED, (0, 1), RIGHT, 19.0),
        (SWAPPED, (0, 1), DOWN, 19.0),  # a tie
        (SWAPPED, (1, 0), RIGHT, 19.0),
        (SWAPPED, (1, 0), UP, -20.0),
        (SWAPPED, (2, 0), UP, 14.0),
    ],
)
def test_hand_computed_values(world, cell, action, q) -> None:
    assert true_q(world)[cell_index(cell), action] == pytest.approx(q)


def test_terminal_rows_are_nan_and_others_finite() -> None:
    q = true_q(ORIGINAL)
    assert np.isnan(q[[0, 5]]).all()
    assert np.isfinite(q[ORIGINAL.start_cells()]).all()


@pytest.mark.parametrize("world", [ORIGINAL, SWAPPED])
def test_first_move_values_equal_the_stationary_fixed_point(world) -> None:
    np.testing.assert_allclose(true_q(world), stationary_q(world), equal_nan=True)


def test_freeze_binds_late_in_an_episode() -> None:
    q = time_indexed_q(ORIGINAL)
    last = ORIGINAL.max_steps - 1
    assert q[last, cell_index((2, 0)), RIGHT] == -100.0  # any non-terminal landing freezes
    assert q[last, cell_index((0, 1)), LEFT] == 20.0  # the goal still pays
    # Too late to reach green: the best is -1, -1, then red (-20) on the last move.
    assert q[last - 2, cell_index((2, 0)), RIGHT] == -22.0


def test_expert_actions_and_optimal_mask() -> None:
    acts = expert_actions(true_q(ORIGINAL)).reshape(3, 3)
    assert acts.tolist() == [[-1, LEFT, LEFT], [UP, UP, -1], [RIGHT, UP, LEFT]]
    mask = optimal_mask(true_q(SWAPPED))
    assert mask[cell_index((0, 1))].tolist() == [False, True, False, True]  # the tie
    assert mask.sum() == 9


def test_shorter_freeze_changes_values() -> None:
    world = GridWorld(max_steps=2)
    assert true_q(world)[cell_index((2, 0)), RIGHT] == -101.0


def test_the_discount_reaches_the_first_move_values() -> None:
    q = true_q(ORIGINAL, gamma=0.5)
    assert q[cell_index((0, 2)), LEFT] == -1.0 + 0.5 * 20.0  # -1, then +20 one move later
    assert q[cell_index((0, 1)), LEFT] == 20.0  # straight into green: nothing to discount
    np.testing.assert_array_equal(q, time_indexed_q(ORIGINAL, 0.5)[0])


def test_the_optimal_mask_takes_ties_within_its_tolerance_inclusively() -> None:
    q = np.array([[1.0, 0.5, 1.0 - 1e-12, -3.0], [np.nan] * 4])
    assert optimal_mask(q).tolist() == [[True, False, True, False], [False] * 4]
    # an action exactly atol below the best counts as optimal
    assert optimal_mask(q, atol=0.5).tolist() == [[True, True, True, False], [False] * 4]
