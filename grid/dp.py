"""Exact Q-values of a grid task by dynamic programming (the paper's Eq. 1, gamma = 1).

The freeze makes the exact problem time-dependent: ``Q_t(s, a)`` for ``t`` moves already made.
``true_q`` returns ``Q_0``, the values at the first move of an episode. The network sees only
``(y, x)``, so ``Q_0`` is its target; because every optimal path takes at most four moves,
``Q_0`` equals the stationary (freeze-free) fixed point, which ``stationary_q`` computes and a
test checks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from grid.world import N_ACTIONS, N_CELLS, GridWorld


def _backup(world: GridWorld) -> Callable[[np.ndarray], np.ndarray]:
    """One move's backup on ``world``'s tables (read once): ``arrive`` ``(9,)``, the return of
    landing on each non-terminal cell (its entries at terminal cells are not read: landing there
    pays the cell's reward and ends) -> the value of each move, ``(9, 4)``, terminal rows NaN."""
    nxt, rewards, terminal = world.next_cells(), world.cell_rewards(), world.terminal_cells()

    def move_q(arrive: np.ndarray) -> np.ndarray:
        q = np.full((N_CELLS, N_ACTIONS), np.nan)
        for s in np.flatnonzero(~terminal):
            for a in range(N_ACTIONS):
                s2 = nxt[s, a]
                if s2 < 0:
                    q[s, a] = world.out_of_bounds_reward
                elif terminal[s2]:
                    q[s, a] = rewards[s2]
                else:
                    q[s, a] = arrive[s2]
        return q

    return move_q


def _values(q: np.ndarray, terminal: np.ndarray) -> np.ndarray:
    """``max_a q`` at the non-terminal cells, shape ``(9,)`` (NaN at terminal cells)."""
    v = np.full(N_CELLS, np.nan)
    v[~terminal] = q[~terminal].max(axis=1)
    return v


def time_indexed_q(world: GridWorld, gamma: float = 1.0) -> np.ndarray:
    """Backward induction over the moves of an episode.

    Returns:
        Array of shape ``(max_steps, 9, 4)``: ``[t, s, a]`` is the return of taking ``a`` in
        ``s`` after ``t`` moves, then acting optimally. Rows of terminal cells are NaN.
    """
    rewards, terminal = world.cell_rewards(), world.terminal_cells()
    q = np.full((world.max_steps, N_CELLS, N_ACTIONS), np.nan)
    move_q = _backup(world)
    arrive = np.full(N_CELLS, world.frozen_reward)  # the last move: a non-terminal landing freezes
    for t in reversed(range(world.max_steps)):
        q[t] = move_q(arrive)
        arrive = rewards + gamma * _values(q[t], terminal)
    return q


def true_q(world: GridWorld, gamma: float = 1.0) -> np.ndarray:
    """Exact ``Q_0(s, a)``, shape ``(9, 4)``; rows of terminal cells are NaN."""
    return time_indexed_q(world, gamma)[0]


def stationary_q(world: GridWorld, gamma: float = 1.0, sweeps: int = 100) -> np.ndarray:
    """Freeze-free fixed point of Eq. 1 by value iteration, shape ``(9, 4)`` (terminal rows NaN)."""
    rewards, terminal = world.cell_rewards(), world.terminal_cells()
    move_q = _backup(world)
    v = np.zeros(N_CELLS)
    q = np.full((N_CELLS, N_ACTIONS), np.nan)
    for _ in range(sweeps):
        q = move_q(rewards + gamma * v)
        v = _values(q, terminal)
    return q


def expert_actions(q: np.ndarray) -> np.ndarray:
    """The expert's action per cell: argmax of the true Q, ties to the first action in
    ``ACTIONS`` order; shape ``(9,)``, ``-1`` on terminal cells."""
    acts = np.full(N_CELLS, -1)
    rows = ~np.isnan(q).all(axis=1)
    acts[rows] = np.argmax(q[rows], axis=1)
    return acts


def optimal_mask(q: np.ndarray, atol: float = 1e-9) -> np.ndarray:
    """All optimal (s, a) pairs of non-terminal cells (ties included), shape ``(9, 4)``, bool."""
    rows = ~np.isnan(q).all(axis=1)
    mask = np.zeros(q.shape, dtype=bool)
    mask[rows] = q[rows] >= np.nanmax(q[rows], axis=1, keepdims=True) - atol
    return mask
