"""Throughput of stock ``intersection-v0`` against this crossing, side by side in one process.

    python -m intersection_adapt.bench --steps 2000 [--repeats 3] [--json]

Both run the same policy (uniformly random actions from a seeded generator) for the same number
of environment steps, resetting at episode ends. Reported: median steps/s over ``--repeats``
alternating runs of each, and the ratio of the medians. ``--plain`` adds the crossing without
its overrides (highway-env's generic code paths). ``--training`` instead times SB3 DQN
learning (the scenario's network, one torch thread) on a null env with the crossing's spaces and
on the crossing itself, at train_freq 1 and 4. ``--memory`` runs a real adaptation (the harness,
with its evaluations and snapshots; default 200,000 steps from the shipped DQN base on
``--scenario``) and samples the process's resident memory every ``--every`` env steps: after
the replay buffer is full, memory should stay flat (``growth_after_full`` < ``max_growth``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from intersection_adapt.cli import Parser, positive_float, positive_int, run_cli, seed_int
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

    from intersection_adapt.adapt import BASE_GAP_PX, AdaptRun, run_adaptation
    from intersection_adapt.runs import RunDir
    from intersection_adapt.train import shipped_checkpoint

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


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m intersection_adapt.bench", description=__doc__)
    p.add_argument("--steps", type=positive_int, default=2000, help="steps per run")
    p.add_argument("--repeats", type=positive_int, default=3, help="alternating runs of each")
    p.add_argument("--scenario", default="gap80", help="crossing scenario (default gap80)")
    p.add_argument("--plain", action="store_true", help="also time the crossing without overrides")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--training", action="store_true", help="time DQN learning instead (null env vs crossing)"
    )
    p.add_argument(
        "--memory",
        action="store_true",
        help="sample RSS through a long adaptation instead (see --memory-steps)",
    )
    p.add_argument(
        "--memory-steps",
        type=positive_int,
        default=200_000,
        help="env steps of the --memory adaptation (default 200,000)",
    )
    p.add_argument(
        "--every",
        type=positive_int,
        default=10_000,
        help="--memory: env steps between RSS samples (default 10,000)",
    )
    p.add_argument(
        "--max-growth",
        type=positive_float,
        default=0.05,
        help="--memory: allowed RSS growth after the buffer is full (default 0.05)",
    )
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    if args.memory:
        import torch

        torch.set_num_threads(1)
        result = bench_memory(scenario, args.memory_steps, args.every, args.max_growth)
        if args.json:
            print(json.dumps(result))
        else:
            for row in result["rss_mb"]:
                print(f"{row['steps']:>9,} steps  {row['rss_mb']:>8.1f} MiB")
            print(
                f"growth after the buffer filled ({result['buffer_size']:,} steps): "
                f"{result['growth_after_full']:+.2%} (flat: {result['flat']})"
            )
        return 0 if result["flat"] else 1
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
