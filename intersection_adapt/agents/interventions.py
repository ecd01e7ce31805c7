"""Interventions on a trained DQN's Q error (issue 23, docs/dose.md), on the SB3 model itself.

Each function changes a loaded model in place, its online network and its target network alike
(the target is a copy of the online network after the change), so that a retraining starts
from the changed network exactly as from a base. The grid keeps its own copy on flat rows
(``grid/interventions.py``); both follow the table of docs/dose.md.

- ``value_shift``: ``c`` added to every output bias; the greedy action is unchanged everywhere.
- ``advantage_perturbation``: a seeded last-layer direction with zero mean over the actions, so
  the value part of the Q-values is untouched, scaled to an RMS of ``rms`` over given states.
- ``head_reset``: the last layer re-initialised (torch's default init, seeded).
- ``shrink_perturb``: every parameter ``lam * theta + noise * theta_fresh``.
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

from intersection_adapt.vocab import Ladder


def _layers(model) -> list[nn.Linear]:
    return [m for m in model.q_net.q_net if isinstance(m, nn.Linear)]


def _sync_target(model) -> None:
    model.q_net_target.load_state_dict(model.q_net.state_dict())


def features(model, obs: np.ndarray) -> th.Tensor:
    """The last hidden layer's activations at ``obs`` ``(n, obs_dim)``: ``(n, hidden)``."""
    with th.no_grad():
        x = model.q_net.extract_features(
            th.as_tensor(obs, dtype=th.float32), model.q_net.features_extractor
        )
        for layer in list(model.q_net.q_net)[:-1]:
            x = layer(x)
    return x


def value_shift(model, c: float) -> None:
    """Add ``c`` to every output bias (scaled-reward units)."""
    with th.no_grad():
        _layers(model)[-1].bias += c
    _sync_target(model)


def advantage_perturbation(model, rms: float, obs: np.ndarray, seed: int) -> None:
    """Add a zero-mean-over-actions last-layer direction whose output RMS over ``obs`` is ``rms``.

    The direction is one Gaussian draw (``seed``) in the last layer's weights and biases,
    centred over the actions for every hidden unit and for the bias.
    """
    last = _layers(model)[-1]
    rng = np.random.default_rng(seed)
    n_out, n_in = last.weight.shape
    dw = rng.standard_normal((n_out, n_in)) / np.sqrt(n_in)
    db = rng.standard_normal(n_out)
    dw -= dw.mean(axis=0, keepdims=True)
    db -= db.mean()
    h = features(model, obs).double().numpy()
    added = h @ dw.T + db
    scale = rms / np.sqrt((added**2).mean())
    with th.no_grad():
        last.weight += th.as_tensor(scale * dw, dtype=last.weight.dtype)
        last.bias += th.as_tensor(scale * db, dtype=last.bias.dtype)
    _sync_target(model)


def _fresh(layer: nn.Linear, seed: int) -> nn.Linear:
    gen_state = th.random.get_rng_state()
    try:
        th.manual_seed(seed)
        return nn.Linear(layer.in_features, layer.out_features)
    finally:
        th.random.set_rng_state(gen_state)


def head_reset(model, seed: int) -> None:
    """Re-initialise the last layer (torch's default ``nn.Linear`` init from ``seed``)."""
    last = _layers(model)[-1]
    fresh = _fresh(last, seed)
    with th.no_grad():
        last.weight.copy_(fresh.weight)
        last.bias.copy_(fresh.bias)
    _sync_target(model)


def shrink_perturb(model, lam: float, noise: float, seed: int) -> None:
    """Every parameter becomes ``lam * theta + noise * fresh`` (Ash and Adams, 2020); the fresh
    layers are torch's default init, layer ``i`` from ``seed + i``."""
    with th.no_grad():
        for i, layer in enumerate(_layers(model)):
            fresh = _fresh(layer, seed + i)
            layer.weight.copy_(lam * layer.weight + noise * fresh.weight)
            layer.bias.copy_(lam * layer.bias + noise * fresh.bias)
    _sync_target(model)


def intervene(model, ladder: str, level: float, obs: np.ndarray, seed: int, noise: float) -> None:
    """One intervention of docs/dose.md's table on ``model``, by its ladder's name."""
    ladder = Ladder(ladder)
    if ladder is Ladder.VALUE:
        value_shift(model, level)
    elif ladder is Ladder.ADVANTAGE:
        advantage_perturbation(model, level, obs, seed)
    elif ladder is Ladder.HEAD:
        head_reset(model, seed)
    elif ladder is Ladder.SHRINK:
        shrink_perturb(model, level, noise, seed)
