"""Throughput and memory measurements, side by side in one process (see ``bench.py``).

``steps_per_second`` times the env alone (stock ``intersection-v0`` against this crossing, with
and without its overrides), ``bench_training`` times SB3 DQN learning on a null env with the
crossing's spaces and on the crossing itself, and ``bench_memory`` runs a real adaptation (the
harness, with its evaluations and snapshots) while sampling the resident memory.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from intersection_adapt.world.env import make_env

NULL_EPISODE_STEPS = 20  # the null env's episode length [steps]
TRAIN_FREQS = (1, 4)  # train_freq values --training compares [env steps per gradient step]
BENCH_LEARNING_STARTS = 100  # --training: transitions before the first gradient step


def steps_per_second(env: gym.Env, steps: int, seed: int) -> float:
    """Run ``steps`` random-action steps and return the rate."""
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    episode = 0
    start = time.perf_counter()
    for _ in range(steps):
        action = int(rng.integers(env.action_space.n))
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            episode += 1
            env.reset(seed=seed + episode)
    return steps / (time.perf_counter() - start)


def make_stock() -> gym.Env:
    import highway_env  # noqa: F401  (registers the stock environments)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make("intersection-v0")


class NullEnv(gym.Env):
    """The crossing's spaces with no simulation: what SB3 alone costs."""

    def __init__(self, like: gym.Env, episode_steps: int = NULL_EPISODE_STEPS):
        self.observation_space = like.observation_space
        self.action_space = like.action_space
        self._obs = np.zeros(like.observation_space.shape, dtype=np.float32)
        self._episode_steps = episode_steps
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs, {}

    def step(self, action):
        self._t += 1
        return self._obs, 0.0, self._t >= self._episode_steps, False, {}


def training_steps_per_second(scenario, env: gym.Env, steps: int, train_freq: int) -> float:
    """SB3 DQN (the scenario's network) learning on ``env`` for ``steps`` steps."""
    from stable_baselines3 import DQN

    from intersection_adapt.agents.dqn import dqn_kwargs

    kwargs = dqn_kwargs(scenario.dqn) | {
        "train_freq": train_freq,
        "learning_starts": BENCH_LEARNING_STARTS,
    }
    model = DQN("MlpPolicy", env, seed=0, device="cpu", **kwargs)
    start = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - start)


def bench_training(scenario, steps: int, repeats: int) -> dict[str, float]:
    """Median steps/s of DQN learning: on a null env and on the crossing, train_freq 1 and 4."""
    import torch

    torch.set_num_threads(1)
    crossing = make_env(scenario)
    rates: dict[str, list[float]] = {}
    for _ in range(repeats):
        for freq in TRAIN_FREQS:
            for name, env in (("null_env", NullEnv(crossing)), ("crossing", crossing)):
                key = f"{name}_train_freq_{freq}"
                rates.setdefault(key, []).append(
                    training_steps_per_second(scenario, env, steps, freq)
                )
    return {k: statistics.median(v) for k, v in rates.items()}


def rss_mb() -> float:
    """This process's resident memory [MiB] (``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def bench_memory(scenario, steps: int, every: int, max_growth: float) -> dict[str, object]:
    """Adapt the shipped DQN base for ``steps`` env steps, sampling RSS every ``every`` steps.

    Returns:
        The series, the step the replay buffer filled at, and the relative growth of RSS from
        the first sample at or after that step to the last one.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    from intersection_adapt.harness.adapt import BASE_GAP_PX, AdaptRun, run_adaptation
    from intersection_adapt.harness.runs import RunDir
    from intersection_adapt.harness.train import shipped_checkpoint

    samples: list[tuple[int, float]] = []

    class Sample(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0:
                samples.append((self.num_timesteps, rss_mb()))
            return True

    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir(Path(tmp) / "run")
        run.prepare()
        path = shipped_checkpoint("dqn", BASE_GAP_PX)
        job = AdaptRun("dqn", path, scenario, scenario.adapt.regime, steps, 0, run, command="bench")
        samples.append((0, rss_mb()))
        start = time.perf_counter()
        run_adaptation(job, [Sample()])
        wall = time.perf_counter() - start
    full_at = scenario.dqn.buffer_size
    after = [mb for s, mb in samples if s >= full_at]
    growth = (after[-1] - after[0]) / after[0] if len(after) > 1 else float("nan")
    return {
        "steps": steps,
        "every": every,
        "wall_s": wall,
        "buffer_size": full_at,
        "rss_mb": [{"steps": s, "rss_mb": round(mb, 1)} for s, mb in samples],
        "growth_after_full": growth,
        "max_growth": max_growth,
        "flat": bool(growth < max_growth),
    }


def bench_env(scenario, steps: int, repeats: int, seed: int, plain: bool) -> dict[str, object]:
    """Median env steps/s of stock ``intersection-v0`` and of the crossing (and, with
    ``plain``, of the crossing without its overrides), in alternating runs."""
    envs = {"stock_intersection_v0": make_stock(), "crossing": make_env(scenario)}
    if plain:
        slow = dataclasses.replace(scenario, scene=dataclasses.replace(scenario.scene, fast=False))
        envs["crossing_plain"] = make_env(slow)
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for rep in range(repeats):
        for name, env in envs.items():
            rates[name].append(steps_per_second(env, steps, seed + 1000 * rep))
    medians = {name: statistics.median(r) for name, r in rates.items()}
    return {
        "steps": steps,
        "repeats": repeats,
        "steps_per_s": medians,
        "all_runs": rates,
        "ratio_crossing_vs_stock": medians["crossing"] / medians["stock_intersection_v0"],
    }
