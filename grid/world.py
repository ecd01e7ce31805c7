"""The 3x3 grid world of the paper's Experiment 1.

Cells are ``(y, x)`` with rows ``y = 0..2`` from top to bottom; a cell is also addressed by its
index ``c = 3 * y + x``. Actions are ``0 = up, 1 = down, 2 = left, 3 = right``.

Rewards are for the cell *entered* (the start cell earns nothing):

============================  ==========================
event                         reward
============================  ==========================
enter the goal cell           +20, terminal
enter the trap cell           -20, terminal
enter the brown cell          -5, non-terminal
enter any other cell          -1, non-terminal
move out of the grid          -100, terminal
frozen: the ``max_steps``-th  -100, terminal (replaces the
move lands on a non-terminal  cell's reward)
cell
============================  ==========================

In the original task the goal is green ``(0, 0)`` and the trap is red ``(1, 2)``; the adapted
task swaps them. Success means reaching the goal without entering brown after the start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACTIONS: tuple[str, ...] = ("up", "down", "left", "right")
#: (dy, dx) per action, in the order of ``ACTIONS``.
MOVES: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))
SIZE = 3
N_CELLS = SIZE * SIZE
N_ACTIONS = len(ACTIONS)


@dataclass(frozen=True)
class GridWorld:
    """One task on the 3x3 grid. Defaults are the paper's original task (its Figure 1 table).

    Attributes:
        green: (y, x) of the green cell.
        red: (y, x) of the red cell.
        brown: (y, x) of the brown (penalty) cell.
        goal: which coloured cell ends the episode with ``goal_reward`` ("green" or "red").
        goal_reward: reward for entering the goal cell (terminal).
        trap_reward: reward for entering the other coloured terminal cell.
        brown_reward: reward for entering the brown cell (non-terminal).
        step_reward: reward for entering a white cell (non-terminal).
        out_of_bounds_reward: reward for a move off the grid (terminal).
        frozen_reward: reward when the ``max_steps``-th move lands on a non-terminal cell.
        max_steps: moves before the episode is frozen (the paper: "frozen (> 10 steps)").
    """

    green: tuple[int, int] = (0, 0)
    red: tuple[int, int] = (1, 2)
    brown: tuple[int, int] = (1, 0)
    goal: str = "green"
    goal_reward: float = 20.0
    trap_reward: float = -20.0
    brown_reward: float = -5.0
    step_reward: float = -1.0
    out_of_bounds_reward: float = -100.0
    frozen_reward: float = -100.0
    max_steps: int = 10

    def __post_init__(self) -> None:
        if self.goal not in ("green", "red"):
            raise ValueError(f"goal must be 'green' or 'red', not {self.goal!r}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, not {self.max_steps}")

    @property
    def goal_cell(self) -> int:
        """Index of the cell that pays ``goal_reward``."""
        return cell_index(self.green if self.goal == "green" else self.red)

    @property
    def trap_cell(self) -> int:
        """Index of the coloured cell that pays ``trap_reward``."""
        return cell_index(self.red if self.goal == "green" else self.green)

    @property
    def brown_cell(self) -> int:
        return cell_index(self.brown)

    def cell_rewards(self) -> np.ndarray:
        """Reward for entering each cell, shape ``(9,)``, float32."""
        rewards = np.full(N_CELLS, self.step_reward, dtype=np.float32)
        rewards[self.brown_cell] = self.brown_reward
        rewards[self.goal_cell] = self.goal_reward
        rewards[self.trap_cell] = self.trap_reward
        return rewards

    def terminal_cells(self) -> np.ndarray:
        """Whether entering each cell ends the episode, shape ``(9,)``, bool."""
        terminal = np.zeros(N_CELLS, dtype=bool)
        terminal[[self.goal_cell, self.trap_cell]] = True
        return terminal

    def start_cells(self) -> np.ndarray:
        """The non-terminal cells an episode may start in (uniformly), ascending, shape ``(7,)``."""
        return np.flatnonzero(~self.terminal_cells())

    def next_cells(self) -> np.ndarray:
        """Cell reached by each action, shape ``(9, 4)``; ``-1`` for a move off the grid."""
        nxt = np.full((N_CELLS, N_ACTIONS), -1, dtype=np.int64)
        for c in range(N_CELLS):
            y, x = divmod(c, SIZE)
            for a, (dy, dx) in enumerate(MOVES):
                ny, nx = y + dy, x + dx
                if 0 <= ny < SIZE and 0 <= nx < SIZE:
                    nxt[c, a] = cell_index((ny, nx))
        return nxt

    def step(self, cell: int, action: int, moves_done: int) -> tuple[int, float, bool]:
        """One move from ``cell``, the ``moves_done + 1``-th of the episode.

        Returns:
            (next cell, reward, terminated). After a move off the grid the next cell is ``cell``.
        """
        nxt = int(self.next_cells()[cell, action])
        if nxt < 0:
            return cell, self.out_of_bounds_reward, True
        if self.terminal_cells()[nxt]:
            return nxt, float(self.cell_rewards()[nxt]), True
        if moves_done + 1 >= self.max_steps:
            return nxt, self.frozen_reward, True
        return nxt, float(self.cell_rewards()[nxt]), False


ORIGINAL = GridWorld()
SWAPPED = GridWorld(goal="red")
TASKS: dict[str, GridWorld] = {"original": ORIGINAL, "swapped": SWAPPED}


def cell_index(yx: tuple[int, int]) -> int:
    """Index ``3 * y + x`` of cell ``(y, x)``."""
    y, x = yx
    if not (0 <= y < SIZE and 0 <= x < SIZE):
        raise ValueError(f"cell {yx} is outside the {SIZE}x{SIZE} grid")
    return y * SIZE + x


def cell_features() -> np.ndarray:
    """Network input for every cell: ``(y, x)`` as floats, shape ``(9, 2)``, float32."""
    return np.array([divmod(c, SIZE) for c in range(N_CELLS)], dtype=np.float32)


def is_success(world: GridWorld, cells: list[int]) -> bool:
    """Success of a trajectory of visited cells (start first).

    The trajectory must reach the goal cell and never enter brown after the start.
    """
    return world.goal_cell in cells and world.brown_cell not in cells[1:]
