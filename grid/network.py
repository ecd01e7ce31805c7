"""The paper's grid network (input (y, x), 512 ReLU, 4 outputs) and its flat parameter layout.

Many networks are held as rows of one float32 array of shape ``(n_networks, N_PARAMS)``. Each row
is ``[W1 (512 x 2), b1 (512), W2 (4 x 512), b2 (4)]``, row-major, which is the layout of
``torch.nn.Linear`` weights, so a row converts to and from ``make_torch_net`` exactly.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

N_INPUTS = 2
HIDDEN = 512
N_OUTPUTS = 4
N_PARAMS = HIDDEN * N_INPUTS + HIDDEN + N_OUTPUTS * HIDDEN + N_OUTPUTS


def make_torch_net(seed: int) -> nn.Sequential:
    """A freshly initialised network (torch's default ``nn.Linear`` init) from ``seed``."""
    gen_state = torch.random.get_rng_state()
    try:
        torch.manual_seed(seed)
        return nn.Sequential(
            nn.Linear(N_INPUTS, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, N_OUTPUTS)
        ).float()
    finally:
        torch.random.set_rng_state(gen_state)


def to_flat(net: nn.Sequential) -> np.ndarray:
    """Parameters of ``net`` as one float32 row of length ``N_PARAMS``."""
    parts = [net[0].weight, net[0].bias, net[2].weight, net[2].bias]
    return np.concatenate([p.detach().cpu().numpy().ravel() for p in parts]).astype(np.float32)


def from_flat(row: np.ndarray) -> nn.Sequential:
    """A torch network holding the parameters of one flat row."""
    if row.shape != (N_PARAMS,):
        raise ValueError(f"expected a row of {N_PARAMS} parameters, got shape {row.shape}")
    net = make_torch_net(0)
    sizes = [HIDDEN * N_INPUTS, HIDDEN, N_OUTPUTS * HIDDEN, N_OUTPUTS]
    params = [net[0].weight, net[0].bias, net[2].weight, net[2].bias]
    offset = 0
    with torch.no_grad():
        for p, n in zip(params, sizes, strict=True):
            p.copy_(torch.from_numpy(row[offset : offset + n].copy()).view_as(p))
            offset += n
    return net


def init_rows(seeds: list[int]) -> np.ndarray:
    """Fresh parameters for one network per seed, shape ``(len(seeds), N_PARAMS)``."""
    return np.stack([to_flat(make_torch_net(s)) for s in seeds]).astype(np.float32)


def q_table(rows: np.ndarray, features: np.ndarray) -> np.ndarray:
    """Q-values of every network at every input.

    Args:
        rows: parameters, shape ``(n, N_PARAMS)``.
        features: inputs, shape ``(k, 2)``.

    Returns:
        Q-values, shape ``(n, k, 4)``, float64.
    """
    rows = np.asarray(rows, dtype=np.float64)
    o1 = HIDDEN * N_INPUTS
    w1 = rows[:, :o1].reshape(-1, HIDDEN, N_INPUTS)
    b1 = rows[:, o1 : o1 + HIDDEN]
    o2 = o1 + HIDDEN
    w2 = rows[:, o2 : o2 + N_OUTPUTS * HIDDEN].reshape(-1, N_OUTPUTS, HIDDEN)
    b2 = rows[:, o2 + N_OUTPUTS * HIDDEN :]
    h = np.maximum(np.einsum("nhi,ki->nkh", w1, features) + b1[:, None, :], 0.0)
    return np.einsum("noh,nkh->nko", w2, h) + b2[:, None, :]
