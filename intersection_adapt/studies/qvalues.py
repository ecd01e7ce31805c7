"""Monte-Carlo estimates of the expert's Q(s, a) in the crossing, and a model's error on them.

At a sampled state the environment is cloned (``copy.deepcopy`` of the simulation, with a fresh
random generator per roll-out so that the ado stream's future differs), action ``a`` is taken,
then the expert of the rule follows to the episode's end. The discounted return (the learner's
scaled rewards and discount) is averaged over ``rollouts`` futures; its standard error is kept.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from intersection_adapt.seeds import stream_seed
from intersection_adapt.world.expert import GapExpert
from intersection_adapt.world.rules import judge


@dataclass(frozen=True)
class QTable:
    """Estimated expert Q at sampled states.

    Attributes:
        obs: observations, ``(n, obs_dim)``.
        q: mean discounted return per action, ``(n, 2)``.
        se: its standard error, ``(n, 2)``.
        expert_action: the expert's action per state, ``(n,)``.
        source: ``"expert"`` or ``"random"`` (the trajectories the state came from), ``(n,)``.
    """

    obs: np.ndarray
    q: np.ndarray
    se: np.ndarray
    expert_action: np.ndarray
    source: np.ndarray

    def save(self, path) -> None:
        np.savez_compressed(
            path,
            obs=self.obs,
            q=self.q,
            se=self.se,
            expert_action=self.expert_action,
            source=self.source,
        )

    @classmethod
    def load(cls, path) -> QTable:
        d = np.load(path)
        return cls(d["obs"], d["q"], d["se"], d["expert_action"], d["source"])


def rollout_return(env: gym.Env, action: int, expert: GapExpert, gamma: float, seed: int) -> float:
    """Discounted scaled return of ``action`` then the expert, from ``env``'s current state."""
    clone = copy.deepcopy(env.unwrapped)
    rng = np.random.default_rng(seed)
    clone._np_random = rng
    clone.road.np_random = rng
    rule, rewards = env.gap_px, env.rewards
    total, discount, a, done = 0.0, 1.0, action, False
    while not done:
        _, _, terminated, truncated, info = clone.step(a)
        total += discount * judge(info, rule, rewards).reward * rewards.scale
        discount *= gamma
        done = terminated or truncated
        a = expert.act(clone)
    return total


def sample_states(
    env: gym.Env, seeds: list[int], policy: str, every: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, dict]]:
    """Every ``every``-th state of one episode per seed, driven by the expert or at random.

    Returns (observation, the env's state as a deep copy) pairs.
    """
    expert = GapExpert(env.gap_px)
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        t, done = 0, False
        while not done:
            if t % every == 0:
                out.append((obs.copy(), copy.deepcopy(env.unwrapped)))
            a = expert.act(env) if policy == "expert" else int(rng.integers(2))
            obs, _, terminated, truncated, _ = env.step(a)
            done = terminated or truncated
            t += 1
    return out


def estimate(
    env: gym.Env, seeds: list[int], rollouts: int, gamma: float, every: int = 3, seed: int = 0
) -> QTable:
    """MC expert-Q at states from expert and random trajectories (one episode per seed each)."""
    rng = np.random.default_rng(seed)
    expert = GapExpert(env.gap_px)
    futures = 0  # every future draws its traffic from its own Monte-Carlo stream seed
    obs_l, q_l, se_l, act_l, src_l = [], [], [], [], []
    for source in ("expert", "random"):
        for obs, state in sample_states(env, seeds, source, every, rng):
            holder = _Holder(state, env)
            returns = np.empty((2, rollouts))
            for a in (0, 1):
                for r in range(rollouts):
                    returns[a, r] = rollout_return(
                        holder, a, expert, gamma, stream_seed("monte_carlo", seed, futures)
                    )
                    futures += 1
            obs_l.append(obs)
            q_l.append(returns.mean(axis=1))
            se_l.append(
                returns.std(axis=1, ddof=1) / np.sqrt(rollouts) if rollouts > 1 else np.zeros(2)
            )
            act_l.append(expert.act(holder))
            src_l.append(source)
    return QTable(np.array(obs_l), np.array(q_l), np.array(se_l), np.array(act_l), np.array(src_l))


class _Holder:
    """A saved env state that looks like the wrapped env to ``rollout_return`` and the expert."""

    def __init__(self, state, wrapped: gym.Env):
        self.unwrapped = state
        self.gap_px = wrapped.gap_px
        self.rewards = wrapped.rewards


def q_errors(model, table: QTable) -> dict[str, float]:
    """MSE of a model's Q-values against the estimate: on the expert's action and on both,
    over all states and per source."""
    import torch as th

    with th.no_grad():
        q_hat = model.q_net(th.as_tensor(table.obs, dtype=th.float32)).numpy()
    sq = (q_hat - table.q) ** 2
    on_expert = sq[np.arange(len(sq)), table.expert_action]
    out = {"mse_expert_action": float(on_expert.mean()), "mse_both": float(sq.mean())}
    for source in ("expert", "random"):
        m = table.source == source
        out[f"mse_expert_action_{source}_states"] = float(on_expert[m].mean())
        out[f"mse_both_{source}_states"] = float(sq[m].mean())
    out["mean_se"] = float(table.se.mean())
    return out
