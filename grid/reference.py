"""The naive grid learner: one torch network, one Python-level update per transition.

This is the definition that ``grid.batched`` must reproduce; tests compare the two, and
``grid.bench`` measures both side by side.
"""

from __future__ import annotations

import numpy as np
import torch

from grid.dp import expert_actions, true_q
from grid.learning import LearnerConfig, Streams, choose_action
from grid.network import from_flat, to_flat
from grid.regimes import BEHAVIOURS, Regime
from grid.world import GridWorld, cell_features, is_success


def greedy_success(net: torch.nn.Module, world: GridWorld) -> np.ndarray:
    """Whether the greedy policy succeeds from each start cell, shape ``(7,)``, bool."""
    with torch.no_grad():
        greedy = net(torch.from_numpy(cell_features())).argmax(dim=1).numpy()
    out = []
    for start in world.start_cells():
        cells, cell, done, moves = [int(start)], int(start), False, 0
        while not done:
            cell, _, done = world.step(cell, int(greedy[cell]), moves)
            moves += 1
            cells.append(cell)
        out.append(is_success(world, cells))
    return np.array(out)


def train_single(
    row: np.ndarray, regime: Regime, world: GridWorld, cfg: LearnerConfig, streams: Streams
) -> tuple[np.ndarray, np.ndarray]:
    """Train one network.

    Args:
        row: initial parameters, shape ``(N_PARAMS,)``.
        regime: behaviour cycle and target kind.
        world: the task trained on.
        cfg: learning settings.
        streams: the network's pre-drawn randomness.

    Returns:
        (final parameters ``(N_PARAMS,)``, success per evaluation and start cell
        ``(cfg.n_evals, 7)``).
    """
    net = from_flat(row)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, betas=cfg.adam_betas, eps=cfg.adam_eps)
    feats = torch.from_numpy(cell_features())
    expert = expert_actions(true_q(world))
    starts = world.start_cells()
    codes = regime.behaviour_codes()
    success = np.zeros((cfg.n_evals, len(starts)), dtype=bool)
    success[0] = greedy_success(net, world)
    for ep in range(cfg.episodes):
        behaviour = BEHAVIOURS[codes[ep % len(codes)]]
        cell, done, moves, traj = int(starts[streams.starts[ep]]), False, 0, []
        while not done:
            with torch.no_grad():
                q_row = net(feats[cell]).numpy()
            action = choose_action(behaviour, q_row, streams.actions[ep, moves], expert[cell])
            nxt, reward, done = world.step(cell, action, moves)
            traj.append((cell, action, reward, nxt, done))
            cell, moves = nxt, moves + 1
        for s, a, r, s2, d in traj:
            pred = net(feats[s])
            with torch.no_grad():
                if regime.target == "supervised":
                    target = torch.zeros(4)
                    target[int(expert[s])] = 1.0
                else:
                    future = 0.0 if d else cfg.gamma * float(net(feats[s2]).max())
                    target = pred.detach().clone()
                    entry = a if cfg.target_entry == "taken" else int(pred.argmax())
                    target[entry] = r + future
            loss = torch.nn.functional.mse_loss(pred, target)
            opt.zero_grad()
            loss.backward()
            opt.step()
        if (ep + 1) % cfg.eval_every == 0:
            success[(ep + 1) // cfg.eval_every] = greedy_success(net, world)
    return to_flat(net), success
