"""Exact Q-values of a grid task by dynamic programming (the paper's Eq. 1, gamma = 1).

The freeze makes the exact problem time-dependent: ``Q_t(s, a)`` for ``t`` moves already made.
``true_q`` returns ``Q_0``, the values at the first move of an episode. The network sees only
``(y, x)``, so ``Q_0`` is its target; because every optimal path takes at most four moves,
``Q_0`` equals the stationary (freeze-free) fixed point, which ``stationary_q`` computes and a
test checks.
"""

from __future__ import annotations

import numpy as np

from grid.world import N_ACTIONS, N_CELLS, GridWorld


def time_indexed_q(world: GridWorld, gamma: float = 1.0) -> np.ndarray:
    """Backward induction over the moves of an episode.

    Returns:
        Array of shape ``(max_steps, 9, 4)``: ``[t, s, a]`` is the return of taking ``a`` in
        ``s`` after ``t`` moves, then acting optimally. Rows of terminal cells are NaN.
    """
    nxt = world.next_cells()
    rewards = world.cell_rewards()
    terminal = world.terminal_cells()
    q = np.full((world.max_steps, N_CELLS, N_ACTIONS), np.nan)
    v_next = np.zeros(N_CELLS)  # unused at the last move: every outcome there is terminal
    for t in reversed(range(world.max_steps)):
        last = t + 1 >= world.max_steps
        for s in np.flatnonzero(~terminal):
            for a in range(N_ACTIONS):
                s2 = nxt[s, a]
                if s2 < 0:
                    q[t, s, a] = world.out_of_bounds_reward
                elif terminal[s2]:
                    q[t, s, a] = rewards[s2]
                elif last:
                    q[t, s, a] = world.frozen_reward
                else:
                    q[t, s, a] = rewards[s2] + gamma * v_next[s2]
        v_next = np.where(terminal, 0.0, np.nanmax(np.where(terminal[:, None], 0.0, q[t]), axis=1))
    return q


def true_q(world: GridWorld, gamma: float = 1.0) -> np.ndarray:
    """Exact ``Q_0(s, a)``, shape ``(9, 4)``; rows of terminal cells are NaN."""
    return time_indexed_q(world, gamma)[0]


def stationary_q(world: GridWorld, gamma: float = 1.0, sweeps: int = 100) -> np.ndarray:
    """Freeze-free fixed point of Eq. 1 by value iteration, shape ``(9, 4)`` (terminal rows NaN)."""
    nxt = world.next_cells()
    rewards = world.cell_rewards()
    terminal = world.terminal_cells()
    v = np.zeros(N_CELLS)
    q = np.full((N_CELLS, N_ACTIONS), np.nan)
    for _ in range(sweeps):
        for s in np.flatnonzero(~terminal):
            for a in range(N_ACTIONS):
                s2 = nxt[s, a]
                if s2 < 0:
                    q[s, a] = world.out_of_bounds_reward
                elif terminal[s2]:
                    q[s, a] = rewards[s2]
                else:
                    q[s, a] = rewards[s2] + gamma * v[s2]
        v = np.where(terminal, 0.0, np.nanmax(np.where(terminal[:, None], 0.0, q), axis=1))
    return q


def expert_actions(q: np.ndarray) -> np.ndarray:
    """The expert's action per cell: argmax of the true Q, ties to the first action in
    ``ACTIONS`` order; shape ``(9,)``, ``-1`` on terminal cells."""
    acts = np.full(N_CELLS, -1, dtype=np.int64)
    rows = ~np.isnan(q).all(axis=1)
    acts[rows] = np.argmax(q[rows], axis=1)
    return acts


def optimal_mask(q: np.ndarray, atol: float = 1e-9) -> np.ndarray:
    """All optimal (s, a) pairs of non-terminal cells (ties included), shape ``(9, 4)``, bool."""
    rows = ~np.isnan(q).all(axis=1)
    mask = np.zeros(q.shape, dtype=bool)
    mask[rows] = q[rows] >= np.nanmax(q[rows], axis=1, keepdims=True) - atol
    return mask
