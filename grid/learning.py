"""What both grid learners share: their settings, random streams and rollout semantics.

Deep Q-learning as the paper's Preliminaries describe it: an episode is collected with the
network's current weights; then, for each step of the trajectory in order, the target is a copy
of the prediction with one entry replaced by ``r + gamma * max_a Q(s', a)`` (0 beyond a terminal
step), and one Adam step is taken on the MSE between prediction and target (mean over the 4
outputs). ``target_entry="taken"`` replaces the taken action's entry (standard Q-learning);
``"max"`` replaces the entry of the largest prediction, as the paper's text literally says.
The supervised regime uses the one-hot vector of the expert's action as the whole target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TARGET_ENTRIES: tuple[str, ...] = ("taken", "max")


@dataclass(frozen=True)
class LearnerConfig:
    """Learning settings (the paper's where it gives them).

    Attributes:
        episodes: training episodes per network (paper: 20,000).
        lr: Adam learning rate (paper: 0.0001).
        gamma: discount (paper: 1).
        eval_every: episodes between test-while-train evaluations (paper: 10).
        target_entry: ``"taken"`` or ``"max"`` (see the module docstring).
        adam_betas: Adam's (beta1, beta2), torch's defaults.
        adam_eps: Adam's epsilon, torch's default.
    """

    episodes: int = 20_000
    lr: float = 1e-4
    gamma: float = 1.0
    eval_every: int = 10
    target_entry: str = "taken"
    adam_betas: tuple[float, float] = (0.9, 0.999)
    adam_eps: float = 1e-8

    def __post_init__(self) -> None:
        if self.target_entry not in TARGET_ENTRIES:
            raise ValueError(f"target_entry must be one of {TARGET_ENTRIES}")
        if self.episodes < 1 or self.eval_every < 1:
            raise ValueError("episodes and eval_every must be positive")

    @property
    def n_evals(self) -> int:
        """Evaluation points: before training, then after every ``eval_every`` episodes."""
        return self.episodes // self.eval_every + 1


@dataclass(frozen=True)
class Streams:
    """Pre-drawn randomness of one network's training, so that every learner draws alike.

    Attributes:
        starts: index into the task's start cells per episode, shape ``(episodes,)``, int8.
        actions: the random behaviour's action per episode and move, ``(episodes, max_steps)``.
    """

    starts: np.ndarray
    actions: np.ndarray


def draw_streams(seed: int, episodes: int, max_steps: int, n_starts: int) -> Streams:
    """Random start cells and random actions for one network, from its own generator."""
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n_starts, size=episodes, dtype=np.int8)
    actions = rng.integers(0, 4, size=(episodes, max_steps), dtype=np.int8)
    return Streams(starts=starts, actions=actions)


def network_seed(*parts: int) -> int:
    """A 31-bit seed derived from a tuple of integers (study seed, phase, regime, ...)."""
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0] & 0x7FFFFFFF)


def choose_action(behaviour: str, q_row: np.ndarray, random_action: int, expert_action: int) -> int:
    """The action a behaviour policy takes in one cell.

    Args:
        behaviour: ``"policy"`` (greedy in the current Q, first action on ties), ``"random"``
            (the pre-drawn random action) or ``"expert"`` (the task's optimal action).
        q_row: the network's Q-values in the cell, shape ``(4,)``.
        random_action: the pre-drawn random action for this move.
        expert_action: the expert's action in the cell.
    """
    if behaviour == "policy":
        return int(np.argmax(q_row))
    if behaviour == "random":
        return int(random_action)
    if behaviour == "expert":
        return int(expert_action)
    raise ValueError(f"unknown behaviour {behaviour!r}")
