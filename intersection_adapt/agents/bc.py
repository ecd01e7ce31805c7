"""Behaviour cloning: supervised learning on the expert's labels, into the DQN's own network.

The dataset comes from roll-outs on the training seeds: a share of them follow the expert, the
rest are perturbed (at each step, with probability ``perturb_prob``, a random action replaces the
expert's), so that states off the expert's path are covered; every visited state is labelled
with the expert's action. The Q-network of a fresh ``RegimeDQN`` (the same 16-1024-2 network as
the DQN base) is trained on the labels, with the one-hot MSE of the paper (the Q-values regress
onto 0/1) or cross-entropy, and its target network is synchronised before saving, so the result
is an ordinary SB3 DQN checkpoint.

Two options of imitation-learning practice (``[bc]``): ``dagger`` rounds, in which the roll-outs
after the first follow the network trained so far and the expert relabels every state it
visits (the states a waiting learner reaches, where the expert would go, are the ones its own
roll-outs never show); and a ``class_balanced`` loss, in which each label's states weigh as
much in total as the other's (the expert's roll-outs are mostly "stop").
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F

from intersection_adapt.config import BCConfig
from intersection_adapt.vocab import BCTarget
from intersection_adapt.world.expert import GapExpert


def collect(
    env: gym.Env,
    expert: GapExpert,
    seeds: list[int],
    cfg: BCConfig,
    rng: np.random.Generator,
    learner: Callable[[np.ndarray], int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Roll out one episode per seed; return states ``(n, obs_dim)`` and expert labels ``(n,)``.

    Args:
        learner: ``obs -> action`` to follow instead of the expert (DAgger); None: the expert.
    """
    states, labels = [], []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        perturbed = rng.random() < cfg.perturbed_fraction
        done = False
        while not done:
            label = expert.act(env)
            states.append(obs)
            labels.append(label)
            action = label if learner is None else int(learner(obs))
            if perturbed and rng.random() < cfg.perturb_prob:
                action = int(rng.integers(env.action_space.n))
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    return np.asarray(states, dtype=np.float32), np.asarray(labels, dtype=np.int64)


def bc_loss(
    q: th.Tensor, labels: th.Tensor, target: BCTarget, weights: th.Tensor | None = None
) -> th.Tensor:
    """One-hot MSE (Q-values regress onto the one-hot expert action), cross-entropy, or
    ``q``: MSE onto value targets ``(n, 2)`` (the dose study's Monte-Carlo Q-values).
    ``weights`` ``(n,)``: each state's weight in the mean (one-hot and cross-entropy)."""
    if target == "q":
        return F.mse_loss(q, labels)
    onehot = F.one_hot(labels, q.shape[1]).to(q.dtype)
    if weights is None:  # the unweighted losses exactly as they always were
        return F.mse_loss(q, onehot) if target == BCTarget.ONEHOT else F.cross_entropy(q, labels)
    if target == BCTarget.ONEHOT:
        per_state = ((q - onehot) ** 2).mean(dim=1)
    else:
        per_state = -F.log_softmax(q, dim=1).gather(1, labels[:, None]).squeeze(1)
    return (per_state * weights).mean()


def balanced_weights(labels: np.ndarray, n_actions: int = 2) -> np.ndarray:
    """``n / (n_actions * n_label)`` per state ``(n,)`` float32: every label present weighs
    ``n / n_actions`` in total, and the weights average 1 when every label is present."""
    counts = np.bincount(labels, minlength=n_actions).astype(np.float64)
    present = int((counts > 0).sum())
    weights = len(labels) / (present * counts[labels])
    return weights.astype(np.float32)


def fit(
    q_net: th.nn.Module,
    optimizer: th.optim.Optimizer,
    states: np.ndarray,
    labels: np.ndarray,
    target: BCTarget,
    batch_size: int,
    rng: np.random.Generator,
    epochs: int,
    weights: np.ndarray | None = None,
) -> float:
    """``epochs`` shuffled passes over the data with ``bc_loss(target)``; returns the last
    epoch's mean loss.

    Args:
        states: ``(n, obs_dim)`` float32.
        labels: expert actions ``(n,)`` int64, or value targets ``(n, 2)`` float32 for ``q``.
        weights: per-state loss weights ``(n,)`` (None: equal).
    """
    x, y = th.from_numpy(states), th.from_numpy(labels)
    w = None if weights is None else th.from_numpy(weights)
    q_net.train()
    mean = float("nan")
    for _ in range(epochs):
        order = th.from_numpy(rng.permutation(len(x)))
        losses = []
        for start in range(0, len(x), batch_size):
            idx = order[start : start + batch_size]
            loss = bc_loss(q_net(x[idx]), y[idx], target, None if w is None else w[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        mean = float(np.mean(losses))
    q_net.eval()
    return mean


def train_bc(
    model,
    env: gym.Env,
    expert: GapExpert,
    train_seeds: list[int],
    cfg: BCConfig,
    seed: int,
    after_round: Callable[[int, int, float], None] | None = None,
) -> int:
    """Clone ``expert`` into ``model.q_net`` over ``cfg.rounds`` rounds of data collection.

    Args:
        model: a ``RegimeDQN``; its target network is synchronised at the end.
        env: the training env (the expert's rule).
        expert: the demonstrator.
        train_seeds: one env seed per roll-out (``cfg.episodes`` of them).
        cfg: BC settings.
        seed: seeds shuffling and perturbations.
        after_round: called with (env steps collected, episodes collected, loss) after each
            round (e.g. to evaluate).

    Returns:
        The number of labelled states.
    """
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    optimizer = th.optim.Adam(model.q_net.parameters(), lr=cfg.learning_rate)
    parts = np.array_split(np.asarray(train_seeds), cfg.rounds)
    states = np.zeros((0, env.observation_space.shape[0]), dtype=np.float32)
    labels = np.zeros(0, dtype=np.int64)
    episodes = 0
    for i, part in enumerate(parts):
        learner = _greedy(model) if cfg.dagger and i > 0 else None
        s, y = collect(env, expert, [int(v) for v in part], cfg, rng, learner)
        states, labels = np.concatenate([states, s]), np.concatenate([labels, y])
        episodes += len(part)
        loss = fit(
            model.q_net,
            optimizer,
            states,
            labels,
            cfg.target,
            cfg.batch_size,
            rng,
            cfg.epochs_per_round,
            balanced_weights(labels) if cfg.class_balanced else None,
        )
        model.q_net_target.load_state_dict(model.q_net.state_dict())
        if after_round is not None:
            after_round(len(states), episodes, loss)
    return len(states)


def _greedy(model) -> Callable[[np.ndarray], int]:
    """The network's greedy action for one observation (DAgger's roll-out policy)."""

    def act(obs: np.ndarray) -> int:
        with th.no_grad():
            q = model.q_net(th.as_tensor(obs, dtype=th.float32).unsqueeze(0))
        return int(q.argmax(dim=1).item())

    return act
