"""The grid world's reward and termination table, cell by cell, and its success rule."""

import pytest

from grid.world import ORIGINAL, SWAPPED, cell_index, is_success

UP, DOWN, LEFT, RIGHT = range(4)


@pytest.mark.parametrize(
    ("world", "cell", "action", "moves", "expected"),
    [
        (ORIGINAL, (0, 1), LEFT, 0, ((0, 0), 20.0, True)),  # green: goal
        (ORIGINAL, (1, 1), RIGHT, 0, ((1, 2), -20.0, True)),  # red: trap
        (ORIGINAL, (1, 1), LEFT, 0, ((1, 0), -5.0, False)),  # brown
        (ORIGINAL, (1, 1), DOWN, 0, ((2, 1), -1.0, False)),  # white
        (ORIGINAL, (0, 1), UP, 0, ((0, 1), -100.0, True)),  # off the grid
        (ORIGINAL, (2, 2), RIGHT, 3, ((2, 2), -100.0, True)),  # off the grid
        (ORIGINAL, (1, 1), DOWN, 9, ((2, 1), -100.0, True)),  # 10th move: frozen
        (ORIGINAL, (1, 1), LEFT, 9, ((1, 0), -100.0, True)),  # frozen on brown too
        (ORIGINAL, (0, 1), LEFT, 9, ((0, 0), 20.0, True)),  # the goal beats the freeze
        (ORIGINAL, (1, 1), DOWN, 8, ((2, 1), -1.0, False)),  # 9th move: not yet
        (SWAPPED, (0, 1), LEFT, 0, ((0, 0), -20.0, True)),  # green is the trap now
        (SWAPPED, (1, 1), RIGHT, 0, ((1, 2), 20.0, True)),  # red is the goal now
        (SWAPPED, (2, 0), UP, 0, ((1, 0), -5.0, False)),
    ],
)
def test_step_table(world, cell, action, moves, expected) -> None:
    nxt, reward, done = world.step(cell_index(cell), action, moves)
    assert (nxt, reward, done) == (cell_index(expected[0]), expected[1], expected[2])


def test_start_cells_are_the_seven_non_terminal_cells() -> None:
    assert list(ORIGINAL.start_cells()) == [1, 2, 3, 4, 6, 7, 8]
    assert list(SWAPPED.start_cells()) == list(ORIGINAL.start_cells())


@pytest.mark.parametrize(
    ("world", "cells", "ok"),
    [
        (ORIGINAL, [1, 0], True),
        (ORIGINAL, [3, 0], True),  # starting on brown is allowed
        (ORIGINAL, [6, 3, 0], False),  # enters brown after the start
        (ORIGINAL, [4, 5], False),  # red
        (ORIGINAL, [4, 1, 0], True),
        (SWAPPED, [4, 5], True),
        (SWAPPED, [1, 0], False),
        (SWAPPED, [6, 3, 4, 5], False),
    ],
)
def test_success(world, cells, ok) -> None:
    assert is_success(world, cells) is ok


def test_bad_cell_is_rejected() -> None:
    with pytest.raises(ValueError, match="outside"):
        cell_index((3, 0))
