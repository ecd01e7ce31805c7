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

from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.harness.adapt import BASE_GAP_PX, AdaptRun, load_base, run_adaptation
from intersection_adapt.harness.runs import RunDir
from intersection_adapt.harness.train import shipped_checkpoint
from intersection_adapt.harness.vecenv import make_vec_env, n_envs
from intersection_adapt.vocab import Backend, BaseKind
from intersection_adapt.world.batched import BatchedCrossing
from intersection_adapt.world.env import make_env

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


def _bench_scenario(scenario, sim: str, learning_starts: int):
    """The scenario on ``sim`` with ``learning_starts`` (a multiple of the scenes) everywhere."""
    sc = scenario.with_sim(sim)
    return dataclasses.replace(
        sc,
        dqn=dataclasses.replace(sc.dqn, learning_starts=learning_starts),
        adapt=dataclasses.replace(sc.adapt, learning_starts=learning_starts),
    )


def training_rate(scenario, kind: str, sim: str, steps: int, seed: int = 0) -> float:
    """Env steps/s of SB3 learning, without evaluations: ``base`` training (a fresh network,
    the ``[train]`` regime) or ``adapt`` (the shipped gap-80 DQN base, the ``[adapt]`` regime
    and exploration), on ``sim``, past the first gradient step (``BENCH_LEARNING_STARTS``)."""

    n = n_envs(scenario.with_sim(sim))
    sc = _bench_scenario(scenario, sim, -(-BENCH_LEARNING_STARTS // n) * n)
    env, gap = make_vec_env(sc), sc.rule.gap_px
    if kind == "base":
        model = new_dqn(env, sc, seed, stream="dqn_train")
        model.set_regime(sc.train.regime, gap, sc)
    else:
        model = load_base(
            BaseKind.DQN, shipped_checkpoint(BaseKind.DQN, BASE_GAP_PX, sc), env, sc, seed
        )
        model.set_regime(sc.adapt.regime, gap, sc)
    start = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - start)


def gradient_step_ms(scenario, steps: int = 200) -> dict[str, float]:
    """Milliseconds per gradient step at batch ``dqn.batch_size``: the learner's ``train()``
    (SB3's update, ``RegimeDQN.train``) on a filled replay buffer, and the bare torch step
    (forward, target pass, Huber loss, backward, clip, Adam) on the same network."""
    import torch as th
    import torch.nn.functional as F

    sc = _bench_scenario(scenario, Backend.BATCHED, scenario.dqn.batch_size * 4)
    model = new_dqn(make_vec_env(sc), sc, 0, stream="dqn_train")
    model.set_regime(sc.train.regime, sc.rule.gap_px, sc)
    model.learn(sc.dqn.batch_size * 8)
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=sc.dqn.batch_size)
    ours = (time.perf_counter() - start) / steps * 1e3
    q, target, opt = model.q_net, model.q_net_target, model.policy.optimizer
    data = model.replay_buffer.sample(sc.dqn.batch_size)
    start = time.perf_counter()
    for _ in range(steps):
        with th.no_grad():
            next_q = target(data.next_observations).max(dim=1).values.reshape(-1, 1)
            y = data.rewards + (1 - data.dones) * sc.dqn.gamma * next_q
        current = th.gather(q(data.observations), 1, data.actions.long())
        loss = F.smooth_l1_loss(current, y)
        opt.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(q.parameters(), sc.dqn.max_grad_norm)
        opt.step()
    raw = (time.perf_counter() - start) / steps * 1e3
    return {"train": ours, "raw_torch": raw}


def env_alone_rates(scenario, steps: int, seed: int, n: int = 64) -> dict[str, float]:
    """Env steps/s without learning: the highway-env env, and ``n`` batched scenes (uniformly
    random actions, auto-resetting)."""

    highway = steps_per_second(make_env(scenario), steps, seed)
    sim = BatchedCrossing(scenario, n)
    for i in range(n):
        sim.reset_scene(i, seed + i)
    rng = np.random.default_rng(seed)
    start, done = time.perf_counter(), 0
    while done < steps * 10:
        out = sim.step(rng.integers(0, 2, n))
        for i in np.flatnonzero(out["terminated"]):
            sim.reset_scene(int(i))
        done += n
    return {
        Backend.HIGHWAY: highway,
        f"{Backend.BATCHED}_n{n}": done / (time.perf_counter() - start),
    }


def bench_training(scenario, steps: int, repeats: int, seed: int = 0) -> dict[str, object]:
    """Everything ``bench --training`` reports, measured side by side in alternating repeats
    (medians): both paths for base training and for adaptation, the gradient step alone, the
    limit it sets (``train_freq / gradient_steps`` env steps per gradient step), the speedup
    and the share of the limit reached, and the env alone."""
    import torch

    torch.set_num_threads(1)
    rates: dict[str, list[float]] = {}
    grads: dict[str, list[float]] = {}
    alone: dict[str, list[float]] = {}
    for _ in range(repeats):
        for kind in ("base", "adapt"):
            for sim in (Backend.HIGHWAY, Backend.BATCHED):
                rates.setdefault(f"{kind}_{sim}", []).append(
                    training_rate(scenario, kind, sim, steps, seed)
                )
        for k, v in gradient_step_ms(scenario).items():
            grads.setdefault(k, []).append(v)
        for k, v in env_alone_rates(scenario, steps, seed).items():
            alone.setdefault(k, []).append(v)
    med = {k: statistics.median(v) for k, v in rates.items()}
    ms = {k: statistics.median(v) for k, v in grads.items()}
    per_gradient = scenario.dqn.train_freq / scenario.dqn.gradient_steps
    limit = per_gradient / (ms["train"] / 1e3)
    speedups = {k: med[f"{k}_batched"] / med[f"{k}_highway"] for k in ("base", "adapt")}
    return {
        "steps": steps,
        "repeats": repeats,
        "n_envs": n_envs(scenario.with_sim(Backend.BATCHED)),
        "env_steps_per_s": med,
        "all_runs": rates,
        "ms_per_gradient_step": ms,
        "limit_env_steps_per_s": limit,
        "speedups": speedups,
        "training_speedup": min(speedups.values()),
        "fraction_of_limit": med["adapt_batched"] / limit,
        "env_alone_steps_per_s": {k: statistics.median(v) for k, v in alone.items()},
    }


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

    samples: list[tuple[int, float]] = []

    class Sample(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0:
                samples.append((self.num_timesteps, rss_mb()))
            return True

    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir(Path(tmp) / "run")
        run.prepare()
        path = shipped_checkpoint(BaseKind.DQN, BASE_GAP_PX, scenario)
        job = AdaptRun(
            BaseKind.DQN, path, scenario, scenario.adapt.regime, steps, 0, run, command="bench"
        )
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
