"""Throughput of stock ``intersection-v0`` against this crossing, side by side in one process.

    python -m intersection_adapt.bench --steps 2000 [--repeats 3] [--json]

Both run the same policy (uniformly random actions from a seeded generator) for the same number
of environment steps, resetting at episode ends. Reported: median steps/s over ``--repeats``
alternating runs of each, and the ratio of the medians. ``--plain`` adds the crossing without
its overrides (highway-env's generic code paths). ``--training`` instead times SB3 DQN
learning (the scenario's network, one torch thread) on a null env with the crossing's spaces and
on the crossing itself, at train_freq 1 and 4.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

from intersection_adapt.cli import Parser, positive_int, run_cli
from intersection_adapt.config import load_scenario
from intersection_adapt.env import make_env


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

    def __init__(self, like: gym.Env, episode_steps: int = 20):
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

    from intersection_adapt.agents import dqn_kwargs

    kwargs = dqn_kwargs(scenario.dqn) | {"train_freq": train_freq, "learning_starts": 100}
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
        for freq in (1, 4):
            for name, env in (("null_env", NullEnv(crossing)), ("crossing", crossing)):
                key = f"{name}_train_freq_{freq}"
                rates.setdefault(key, []).append(
                    training_steps_per_second(scenario, env, steps, freq)
                )
    return {k: statistics.median(v) for k, v in rates.items()}


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m intersection_adapt.bench", description=__doc__)
    p.add_argument("--steps", type=positive_int, default=2000, help="steps per run")
    p.add_argument("--repeats", type=positive_int, default=3, help="alternating runs of each")
    p.add_argument("--scenario", default="gap80", help="crossing scenario (default gap80)")
    p.add_argument("--plain", action="store_true", help="also time the crossing without overrides")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--training", action="store_true",
                   help="time DQN learning instead (null env vs crossing)")  # fmt: skip
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    if args.training:
        rates = bench_training(scenario, args.steps, args.repeats)
        if args.json:
            print(json.dumps({"steps": args.steps, "repeats": args.repeats, "steps_per_s": rates}))
        else:
            for name, rate in rates.items():
                print(f"{name:<28} {rate:>8,.0f} steps/s (median of {args.repeats})")
        return 0
    envs = {"stock_intersection_v0": make_stock(), "crossing": make_env(scenario)}
    if args.plain:
        plain = dataclasses.replace(scenario, scene=dataclasses.replace(scenario.scene, fast=False))
        envs["crossing_plain"] = make_env(plain)
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for rep in range(args.repeats):
        for name, env in envs.items():
            rates[name].append(steps_per_second(env, args.steps, args.seed + 1000 * rep))
    medians = {name: statistics.median(r) for name, r in rates.items()}
    result = {
        "steps": args.steps,
        "repeats": args.repeats,
        "steps_per_s": medians,
        "all_runs": rates,
        "ratio_crossing_vs_stock": medians["crossing"] / medians["stock_intersection_v0"],
    }
    if args.json:
        print(json.dumps(result))
    else:
        for name, rate in medians.items():
            print(f"{name:<24} {rate:>10,.0f} steps/s (median of {args.repeats})")
        print(f"{'ratio crossing / stock':<24} {result['ratio_crossing_vs_stock']:>10.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
