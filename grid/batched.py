"""The fast grid learner: many networks trained at once by one compiled kernel.

Each network's arithmetic is the definition in ``grid.reference`` (same init, same random
streams, same update order, same Adam), fused per update into one pass over its 3,588
parameters, and the networks run in parallel over the cores. Networks are independent, so no
lock-step or masking is needed: every network runs its own 20,000 episodes.
"""

from __future__ import annotations

import numba
import numpy as np

from grid.dp import expert_actions, true_q
from grid.learning import LearnerConfig, Streams
from grid.network import HIDDEN, N_OUTPUTS, N_PARAMS
from grid.regimes import Regime
from grid.world import GridWorld, cell_features

_O_B1 = HIDDEN * 2
_O_W2 = _O_B1 + HIDDEN
_O_B2 = _O_W2 + N_OUTPUTS * HIDDEN
_POLICY, _RANDOM, _EXPERT = 0, 1, 2


@numba.njit(cache=True, inline="always")
def _forward(p, y, x, pre, q):
    """q = W2 relu(W1 (y, x) + b1) + b2 for one parameter row ``p``; fills ``pre`` (512,)."""
    for k in range(N_OUTPUTS):
        q[k] = p[_O_B2 + k]
    for j in range(HIDDEN):
        z = p[2 * j] * y + p[2 * j + 1] * x + p[_O_B1 + j]
        pre[j] = z
    for k in range(N_OUTPUTS):
        acc = np.float32(0.0)
        base = _O_W2 + k * HIDDEN
        for j in range(HIDDEN):
            z = pre[j]
            if z > 0:
                acc += p[base + j] * z
        q[k] += acc


@numba.njit(cache=True)
def _argmax4(q):
    best = 0
    for k in range(1, N_OUTPUTS):
        if q[k] > q[best]:
            best = k
    return best


@numba.njit(cache=True)
def _greedy_success(p, feats, starts, nxt, terminal, goal, brown, max_steps, pre, q, out):
    """Exact success of the greedy policy from each start cell, written into ``out``."""
    greedy = np.empty(9, dtype=np.int64)
    for c in range(9):
        _forward(p, feats[c, 0], feats[c, 1], pre, q)
        greedy[c] = _argmax4(q)
    for i in range(starts.shape[0]):
        cell = starts[i]
        ok = False
        for m in range(max_steps):
            c2 = nxt[cell, greedy[cell]]
            if c2 < 0:
                break
            if c2 == brown:
                break
            if c2 == goal:
                ok = True
                break
            if terminal[c2]:
                break
            cell = c2
            _ = m
        out[i] = ok


@numba.njit(cache=True, parallel=True, nogil=True)
def _train_kernel(
    params,
    behaviours,
    n_behaviours,
    supervised,
    target_max,
    stream_starts,
    stream_actions,
    feats,
    starts,
    nxt,
    rewards,
    terminal,
    expert,
    goal,
    brown,
    oob_reward,
    frozen_reward,
    max_steps,
    gamma,
    lr,
    beta1,
    beta2,
    eps,
    eval_every,
    success,
    progress,
    updates,
    snap_every,
    snaps,
):
    n_nets = params.shape[0]
    n_episodes = stream_starts.shape[1]
    one = np.float32(1.0)
    for n in numba.prange(n_nets):
        p = params[n]
        m1 = np.zeros(N_PARAMS, dtype=np.float32)
        m2 = np.zeros(N_PARAMS, dtype=np.float32)
        g = np.zeros(N_PARAMS, dtype=np.float32)
        pre = np.zeros(HIDDEN, dtype=np.float32)
        pre2 = np.zeros(HIDDEN, dtype=np.float32)
        q = np.zeros(N_OUTPUTS, dtype=np.float32)
        q2 = np.zeros(N_OUTPUTS, dtype=np.float32)
        dq = np.zeros(N_OUTPUTS, dtype=np.float32)
        tr_s = np.zeros(max_steps, dtype=np.int64)
        tr_a = np.zeros(max_steps, dtype=np.int64)
        tr_r = np.zeros(max_steps, dtype=np.float32)
        tr_s2 = np.zeros(max_steps, dtype=np.int64)
        tr_d = np.zeros(max_steps, dtype=np.bool_)
        step = 0
        _greedy_success(
            p, feats, starts, nxt, terminal, goal, brown, max_steps, pre, q, success[n, 0]
        )
        for ep in range(n_episodes):
            behaviour = behaviours[n, ep % n_behaviours[n]]
            cell = starts[stream_starts[n, ep]]
            length = 0
            for mv in range(max_steps):
                if behaviour == _POLICY:
                    _forward(p, feats[cell, 0], feats[cell, 1], pre, q)
                    a = _argmax4(q)
                elif behaviour == _RANDOM:
                    a = stream_actions[n, ep, mv]
                else:
                    a = expert[cell]
                c2 = nxt[cell, a]
                if c2 < 0:
                    r, done, c2 = oob_reward, True, cell
                elif terminal[c2]:
                    r, done = rewards[c2], True
                elif mv + 1 >= max_steps:
                    r, done = frozen_reward, True
                else:
                    r, done = rewards[c2], False
                tr_s[length], tr_a[length], tr_r[length] = cell, a, r
                tr_s2[length], tr_d[length] = c2, done
                length += 1
                cell = c2
                if done:
                    break
            for t in range(length):
                s = tr_s[t]
                y0, x0 = feats[s, 0], feats[s, 1]
                _forward(p, y0, x0, pre, q)
                # dq = d(mean over 4 of (q - target)^2) / dq
                if supervised[n]:
                    for k in range(N_OUTPUTS):
                        lab = one if k == expert[s] else np.float32(0.0)
                        dq[k] = np.float32(0.5) * (q[k] - lab)
                else:
                    future = np.float32(0.0)
                    if not tr_d[t]:
                        s2 = tr_s2[t]
                        _forward(p, feats[s2, 0], feats[s2, 1], pre2, q2)
                        future = q2[_argmax4(q2)] * gamma
                    entry = _argmax4(q) if target_max else tr_a[t]
                    for k in range(N_OUTPUTS):
                        dq[k] = np.float32(0.0)
                    dq[entry] = np.float32(0.5) * (q[entry] - (tr_r[t] + future))
                # backward into g
                for k in range(N_OUTPUTS):
                    g[_O_B2 + k] = dq[k]
                for j in range(HIDDEN):
                    z = pre[j]
                    h = z if z > 0 else np.float32(0.0)
                    dh = np.float32(0.0)
                    for k in range(N_OUTPUTS):
                        g[_O_W2 + k * HIDDEN + j] = dq[k] * h
                        dh += dq[k] * p[_O_W2 + k * HIDDEN + j]
                    if z <= 0:
                        dh = np.float32(0.0)
                    g[_O_B1 + j] = dh
                    g[2 * j] = dh * y0
                    g[2 * j + 1] = dh * x0
                # Adam, torch's arithmetic: p -= lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps)
                step += 1
                updates[n] = step
                bc1 = one - beta1**step
                sqrt_bc2 = np.sqrt(one - beta2**step)
                step_size = lr / bc1
                for i in range(N_PARAMS):
                    gi = g[i]
                    m1[i] = beta1 * m1[i] + (one - beta1) * gi
                    m2[i] = beta2 * m2[i] + (one - beta2) * gi * gi
                    p[i] -= step_size * m1[i] / (np.sqrt(m2[i]) / sqrt_bc2 + eps)
            progress[n] = ep + 1
            if snap_every > 0 and (ep + 1) % snap_every == 0:
                snaps[n, (ep + 1) // snap_every - 1, :] = p
            if (ep + 1) % eval_every == 0:
                _greedy_success(
                    p,
                    feats,
                    starts,
                    nxt,
                    terminal,
                    goal,
                    brown,
                    max_steps,
                    pre,
                    q,
                    success[n, (ep + 1) // eval_every],
                )


def _behaviour_table(regimes: list[Regime]) -> tuple[np.ndarray, np.ndarray]:
    """Each regime's behaviour codes, ``(n, 3)`` int64 padded with 0, and their counts ``(n,)``."""
    behaviours = np.zeros((len(regimes), 3), dtype=np.int64)
    n_behaviours = np.zeros(len(regimes), dtype=np.int64)
    for i, regime in enumerate(regimes):
        codes = regime.behaviour_codes()
        behaviours[i, : len(codes)] = codes
        n_behaviours[i] = len(codes)
    return behaviours, n_behaviours


def _snapshot_every(snapshots: np.ndarray, n: int, episodes: int) -> int:
    """Episodes between snapshots for a ``(n, k, N_PARAMS)`` array (0: none taken).

    Raises:
        ValueError: the wrong shape, or ``k`` does not divide ``episodes``.
    """
    k = snapshots.shape[1]
    if not k:
        return 0
    if snapshots.shape != (n, k, N_PARAMS) or episodes % k:
        raise ValueError("snapshots must be (n, k, N_PARAMS) with k dividing the episodes")
    return episodes // k


def _world_arguments(world: GridWorld, starts: np.ndarray) -> tuple:
    """The kernel's world arguments, in its order: features, start cells, the step and reward
    tables, terminal cells, the expert's actions, the goal and brown cells, the two penalties
    (float32) and the step limit."""
    f32 = np.float32
    return (
        cell_features(),
        starts,
        world.next_cells(),
        world.cell_rewards(),
        world.terminal_cells(),
        expert_actions(true_q(world)),
        world.goal_cell,
        world.brown_cell,
        f32(world.out_of_bounds_reward),
        f32(world.frozen_reward),
        world.max_steps,
    )


def _learner_arguments(cfg: LearnerConfig) -> tuple:
    """The kernel's learner arguments, in its order: gamma, the learning rate, Adam's betas
    and epsilon (float32), and the evaluation interval."""
    f32 = np.float32
    b1, b2 = cfg.adam_betas
    return f32(cfg.gamma), f32(cfg.lr), f32(b1), f32(b2), f32(cfg.adam_eps), cfg.eval_every


def train_batch(
    rows: np.ndarray,
    regimes: list[Regime],
    world: GridWorld,
    cfg: LearnerConfig,
    streams: list[Streams],
    progress: np.ndarray | None = None,
    updates: np.ndarray | None = None,
    snapshots: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Train ``n`` networks, each on ``world`` with its own regime and random streams.

    Args:
        rows: initial parameters, shape ``(n, N_PARAMS)``.
        regimes: one regime per network.
        world: the task.
        cfg: learning settings (shared).
        streams: one ``Streams`` per network.
        progress: optional int64 ``(n,)``: each network's finished episodes, written while the
            kernel runs (it releases the GIL, so another thread can poll).
        updates: optional int64 ``(n,)``: each network's gradient-step count.
        snapshots: optional float32 array ``(n, k, N_PARAMS)``; receives each network's
            parameters after every ``cfg.episodes // k`` episodes (the last one is the final
            network). Taken inside the run, so Adam's state is never reset.

    Returns:
        (final parameters ``(n, N_PARAMS)`` float32, success ``(n, cfg.n_evals, 7)`` bool).
    """
    n = rows.shape[0]
    if not (len(regimes) == len(streams) == n):
        raise ValueError("rows, regimes and streams must have one entry per network")
    params = np.ascontiguousarray(rows, dtype=np.float32).copy()
    behaviours, n_behaviours = _behaviour_table(regimes)
    supervised = np.array([r.target == "supervised" for r in regimes])
    stream_starts = np.stack([s.starts[: cfg.episodes] for s in streams]).astype(np.int64)
    stream_actions = np.stack([s.actions[: cfg.episodes] for s in streams]).astype(np.int64)
    starts = world.start_cells().astype(np.int64)
    success = np.zeros((n, cfg.n_evals, len(starts)), dtype=np.bool_)
    progress = np.zeros(n, dtype=np.int64) if progress is None else progress
    updates = np.zeros(n, dtype=np.int64) if updates is None else updates
    if snapshots is None:
        snapshots = np.zeros((n, 0, N_PARAMS), dtype=np.float32)
    snap_every = _snapshot_every(snapshots, n, cfg.episodes)
    _train_kernel(
        params,
        behaviours,
        n_behaviours,
        supervised,
        cfg.target_entry == "max",
        stream_starts,
        stream_actions,
        *_world_arguments(world, starts),
        *_learner_arguments(cfg),
        success,
        progress,
        updates,
        snap_every,
        snapshots,
    )
    return params, success
