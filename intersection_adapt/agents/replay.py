"""The K members' replay buffers as one stack: transitions stored row for row as each member's own
SB3 buffer would, sampled with each member's own generator, the n-step return and the
demonstrations' flags gathered with the batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch as th


@dataclass
class Batch:
    """One replay batch per member: ``obs``/``next_obs`` ``(K, B, D)`` float32, ``actions``
    ``(K, B, 1)`` int64, ``rewards``/``dones`` ``(K, B, 1)`` float32."""

    obs: th.Tensor
    actions: th.Tensor
    next_obs: th.Tensor
    rewards: th.Tensor
    dones: th.Tensor
    discounts: th.Tensor | None = None  # (K, B, 1): gamma**steps of n-step returns
    demo: th.Tensor | None = None  # (K, B, 1): 1 where an expert episode collected it


#: uniforms a member's replay generator draws per call, in batches (``StackedReplay.draw``)
DRAWS_AHEAD = 64


class StackedReplay:
    """K replay buffers of ``capacity`` transitions each, filled in lockstep (``n`` per add),
    sampled uniformly over each member's stored transitions with its own generator.

    Rows are written in order, so the next transition of the scene of row ``r`` is row
    ``r + n`` (modulo ``capacity``): n-step returns follow it (``sample``)."""

    def __init__(self, k: int, capacity: int, obs_size: int):
        self.k, self.capacity = k, capacity
        self.per_add = 1  # transitions per member of the last add (the scenes stepped)
        self.obs = np.zeros((k, capacity, obs_size), np.float32)
        self.next_obs = np.zeros((k, capacity, obs_size), np.float32)
        self.actions = np.zeros((k, capacity), np.int64)
        self.rewards = np.zeros((k, capacity), np.float32)
        self.dones = np.zeros((k, capacity), np.float32)
        self.demo: np.ndarray | None = None  # allocated by the first add that brings flags
        self.pos, self.size = 0, 0
        self.uniforms = np.empty((k, 0))  # each member's drawn, unused uniforms (``draw``)

    def add(self, obs, next_obs, actions, rewards, dones, demo=None) -> None:
        """Store ``n`` transitions per member (arrays ``(K, n, ...)``), overwriting the oldest;
        ``demo`` ``(K, n)``: which an expert episode collected (None: none)."""
        n = obs.shape[1]
        self.per_add = n
        rows = (self.pos + np.arange(n)) % self.capacity
        self.obs[:, rows], self.next_obs[:, rows] = obs, next_obs
        self.actions[:, rows], self.rewards[:, rows], self.dones[:, rows] = actions, rewards, dones
        if demo is not None:
            if self.demo is None:
                self.demo = np.zeros_like(self.rewards)
            self.demo[:, rows] = demo
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)

    def sample(
        self, batch_size: int, rngs: list[np.random.Generator], n_steps: int = 1, gamma=0.99
    ) -> Batch:
        """``batch_size`` transitions per member, drawn with replacement by its generator.

        With ``n_steps`` > 1, SB3's ``NStepReplayBuffer`` return: the discounted sum of up
        to ``n_steps`` rewards of the scene, cut after the first episode end or at the newest
        stored step (which bootstraps), with the next observation and done flag of the last
        step used and ``discounts`` ``gamma**steps`` (float32)."""
        return self.gather(self.draw(batch_size, rngs), n_steps, gamma)

    def draw(self, batch_size: int, rngs: list[np.random.Generator]) -> np.ndarray:
        """Rows ``(K, B)``, uniform over each member's stored transitions: ``floor(u * size)``
        of uniforms ``u`` in [0, 1) that each member's generator draws ``DRAWS_AHEAD`` batches
        at a time (one call per member per block, not per update). A member's rows depend on
        its generator alone, so they are the same in any ensemble."""
        if self.uniforms.shape[1] < batch_size:
            self.uniforms = np.stack([rng.random(batch_size * DRAWS_AHEAD) for rng in rngs])
        u, self.uniforms = self.uniforms[:, :batch_size], self.uniforms[:, batch_size:]
        return (u * self.size).astype(np.int64)

    def gather(self, idx: np.ndarray, n_steps: int = 1, gamma=0.99) -> Batch:
        """The batch of rows ``idx`` ``(K, B)`` (``sample``'s returns)."""
        rows = np.arange(self.k)[:, None]
        if n_steps == 1:
            last, rewards, discounts = idx, self.rewards[rows, idx], None
        else:
            ahead = np.arange(n_steps)
            seq = (idx[..., None] + ahead * self.per_add) % self.capacity  # (K, B, n)
            newest = (self.pos - 1 - seq) % self.capacity < self.per_add
            stop = (self.dones[rows[..., None], seq] > 0) | newest
            first = np.where(stop.any(axis=2), stop.argmax(axis=2), n_steps - 1)
            mask = ahead <= first[..., None]
            powers = np.float32(gamma) ** ahead.astype(np.float32)
            rewards = (self.rewards[rows[..., None], seq] * powers * mask).sum(axis=2)
            last = np.take_along_axis(seq, first[..., None], axis=2)[..., 0]
            steps = mask.sum(axis=2).astype(np.float32)
            discounts = th.from_numpy((gamma**steps).astype(np.float32)[..., None])
        at, after = (rows * self.capacity + idx).ravel(), (rows * self.capacity + last).ravel()

        def take(a: np.ndarray, flat: np.ndarray) -> th.Tensor:  # one flat gather: (K, B, ...)
            out = np.take(a.reshape(self.k * self.capacity, -1), flat, axis=0)
            return th.from_numpy(out.reshape(*idx.shape, -1))

        return Batch(
            obs=take(self.obs, at),
            actions=take(self.actions, at),
            next_obs=take(self.next_obs, after),
            rewards=th.from_numpy(np.ascontiguousarray(rewards, np.float32)[..., None]),
            dones=take(self.dones, after),
            discounts=discounts,
            demo=None if self.demo is None else take(self.demo, at),
        )
