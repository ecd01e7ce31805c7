"""Throughput and memory measurements, side by side in one process (see ``bench.py``).

``steps_per_second`` times the env alone (stock ``intersection-v0`` against this crossing, with
and without its overrides), ``bench_training`` times SB3 DQN learning on a null env with the
crossing's spaces and on the crossing itself, and ``bench_memory`` runs a real adaptation (the
harness, with its evaluations and snapshots) while sampling the resident memory.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.config import Scenario
from intersection_adapt.run.adapt import BASE_GAP_PX, AdaptRun, load_base, run_adaptation
from intersection_adapt.run.folder import RunDir
from intersection_adapt.run.train import shipped_checkpoint
from intersection_adapt.run.vecenv import make_vec_env, n_envs
from intersection_adapt.vocab import Backend, BaseKind
from intersection_adapt.world.batched import BatchedCrossing
from intersection_adapt.world.env import make_env
from intersection_adapt.world.observation import size as observation_size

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


def bench_scenario(scenario, sim: str, learning_starts: int):
    """The scenario on ``sim`` with ``learning_starts`` (a multiple of the scenes) everywhere."""
    sc = scenario.with_sim(sim)
    return dataclasses.replace(
        sc,
        dqn=dataclasses.replace(sc.dqn, learning_starts=learning_starts),
        adapt=dataclasses.replace(sc.adapt, learning_starts=learning_starts),
    )


def past_first_update(scenario, sim: str):
    """``bench_scenario`` on ``sim`` learning from ``BENCH_LEARNING_STARTS`` transitions,
    rounded up to a whole VecEnv step of its scenes."""
    n = n_envs(scenario.with_sim(sim))
    return bench_scenario(scenario, sim, -(-BENCH_LEARNING_STARTS // n) * n)


def training_rate(scenario, kind: str, sim: str, steps: int, seed: int = 0) -> float:
    """Env steps/s of SB3 learning, without evaluations: ``base`` training (a fresh network,
    the ``[train]`` regime) or ``adapt`` (the shipped gap-80 DQN base, the ``[adapt]`` regime
    and exploration), on ``sim``, past the first gradient step (``BENCH_LEARNING_STARTS``)."""

    (model,) = bench_members(past_first_update(scenario, sim), kind, 1, seed)
    start = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - start)


def gradient_step_ms(scenario, steps: int = 200) -> dict[str, float]:
    """Milliseconds per gradient step at batch ``dqn.batch_size``: the learner's ``train()``
    (SB3's update, ``RegimeDQN.train``) on a filled replay buffer, and the bare torch step
    (forward, target pass, Huber loss, backward, clip, Adam) on the same network."""
    import torch as th
    import torch.nn.functional as F

    sc = bench_scenario(scenario, Backend.BATCHED, scenario.dqn.batch_size * 4)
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


def _rates_header(scenario: Scenario, steps: int, repeats: int, med: dict, rates: dict) -> dict:
    """The keys every throughput result opens with: its size, the batched scenes, the median
    env steps/s per path (``med``) and every run's (``rates``)."""
    return {
        "steps": steps,
        "repeats": repeats,
        "n_envs": n_envs(scenario.with_sim(Backend.BATCHED)),
        "env_steps_per_s": med,
        "all_runs": rates,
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
        **_rates_header(scenario, steps, repeats, med, rates),
        "ms_per_gradient_step": ms,
        "limit_env_steps_per_s": limit,
        "speedups": speedups,
        "training_speedup": min(speedups.values()),
        "fraction_of_limit": med["adapt_batched"] / limit,
        "env_alone_steps_per_s": {k: statistics.median(v) for k, v in alone.items()},
    }


ENSEMBLE_SIZES = (1, 4, 8, 16)  # bench --ensemble: members per ensemble


def bench_members(scenario, kind: str, k: int, seed: int) -> list:
    """``k`` models set up for ``kind`` (seeds ``seed + i``): a fresh network with the
    ``[train]`` regime, or the shipped gap-80 DQN base with the ``[adapt]`` regime."""
    gap, out = scenario.rule.gap_px, []
    for i in range(k):
        env = make_vec_env(scenario)
        if kind == "base":
            model = new_dqn(env, scenario, seed + i, stream="dqn_train")
            model.set_regime(scenario.train.regime, gap, scenario)
        else:
            path = shipped_checkpoint(BaseKind.DQN, BASE_GAP_PX, scenario)
            model = load_base(BaseKind.DQN, path, env, scenario, seed + i)
            model.set_regime(scenario.adapt.regime, gap, scenario)
        out.append(model)
    return out


def members_together(scenario, kind: str, k: int, seed: int = 0):
    """``bench_members`` of ``kind`` (seeds ``seed + i``) as one ``EnsembleDQN``, on the
    ``dqn_train`` stream for ``base``, ``adapt`` for adaptation."""
    from intersection_adapt.agents.ensemble import EnsembleDQN

    stream = "dqn_train" if kind == "base" else "adapt"
    members = bench_members(scenario, kind, k, seed)
    return EnsembleDQN(members, scenario, [seed + i for i in range(k)], stream)


def ensemble_rate(scenario, kind: str, k: int, steps: int, seed: int = 0) -> float:
    """Aggregate env steps/s (all members) of ``k`` members learning together on the batched
    simulator: ``base`` training or ``adapt`` (as ``training_rate``), past the first update."""
    ens = members_together(past_first_update(scenario, Backend.BATCHED), kind, k, seed)
    start = time.perf_counter()
    ens.learn(steps)
    return k * steps / (time.perf_counter() - start)


def member_update_ms(scenario, k: int, steps: int = 100) -> float:
    """Milliseconds per member-update of a ``k``-member ensemble at batch ``dqn.batch_size``
    (replay sampling included, as in ``train``), on a buffer of 4 batches of transitions."""
    sc = bench_scenario(scenario, Backend.BATCHED, scenario.dqn.batch_size * 4)
    ens = members_together(sc, "base", k)
    ens.learn(sc.dqn.batch_size * 4)  # fills the buffers, no update yet
    ens.train(5)  # warm-up
    start = time.perf_counter()
    ens.train(steps)
    return (time.perf_counter() - start) / (steps * k) * 1e3


def update_mflop(scenario) -> float:
    """Floating-point work of one DQN update [MFLOP]: the online network's forward and
    backward (no input gradient at the first layer) and the target network's forward."""
    sizes = [observation_size(scenario), *scenario.dqn.net_arch, 2]
    b = scenario.dqn.batch_size
    layers = list(itertools.pairwise(sizes))
    forward = sum(2 * b * i * o for i, o in layers)
    backward = forward + sum(2 * b * i * o for i, o in layers[1:])
    return (2 * forward + backward) / 1e6


def gemm_gflops(size: int = 512, repeats: int = 20) -> float:
    """This core's single-precision matrix-product rate [GFLOP/s] (one thread, square)."""
    import torch as th

    a, b = th.rand(size, size), th.rand(size, size)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.perf_counter() - start) / 1e9


def ensemble_rss_mb(scenario, k: int = 16) -> dict[str, float]:
    """Resident memory [MiB] before and after building ``k`` members with full replay buffers
    (``dqn.buffer_size`` transitions each, every page written), and the buffers' own size
    (``replay_mib``; in a process that freed memory before, RSS may grow by less)."""
    before = rss_mb()
    ens = members_together(scenario.with_sim(Backend.BATCHED), "base", k)
    replay = ens.replay
    names = ("obs", "next_obs", "actions", "rewards", "dones")
    for name in names:
        getattr(replay, name).fill(1)
    replay.size = replay.capacity
    arrays = sum(getattr(replay, name).nbytes for name in names)
    return {
        "k": k,
        "buffer_size": replay.capacity,
        "replay_mib": arrays / 2**20,
        "before": before,
        "after": rss_mb(),
    }


def bench_ensemble(scenario, steps: int, repeats: int, seed: int = 0) -> dict[str, object]:
    """Everything ``bench --ensemble`` reports, side by side in alternating repeats
    (medians): the single-run batched path and ensembles of ``ENSEMBLE_SIZES`` members, for
    base training and adaptation (aggregate env steps/s on one core); ms per member-update
    against ``train()`` and the bare torch step; the speedup (per K the lower of training and
    adaptation over the single path, then the best K); the FLOP floor; RSS at K = 16; and the
    rate of a study cell with its evaluations (``study_rate``)."""
    import torch

    from intersection_adapt.studies import profile

    torch.set_num_threads(1)
    rates: dict[str, list[float]] = {}
    ms: dict[str, list[float]] = {}
    for _ in range(repeats):
        for kind in ("base", "adapt"):
            rates.setdefault(f"{kind}_single", []).append(
                training_rate(scenario, kind, Backend.BATCHED, steps, seed)
            )
            for k in ENSEMBLE_SIZES:
                rates.setdefault(f"{kind}_k{k}", []).append(
                    ensemble_rate(scenario, kind, k, steps, seed)
                )
        for name, v in gradient_step_ms(scenario).items():
            ms.setdefault(name, []).append(v)
        for k in ENSEMBLE_SIZES:
            ms.setdefault(f"member_k{k}", []).append(member_update_ms(scenario, k))
    med = {name: statistics.median(v) for name, v in rates.items()}
    ms_med = {name: statistics.median(v) for name, v in ms.items()}
    by_k = {
        k: min(med[f"{kind}_k{k}"] / med[f"{kind}_single"] for kind in ("base", "adapt"))
        for k in ENSEMBLE_SIZES
    }
    best = max(by_k, key=by_k.get)
    gflops = gemm_gflops()
    floor_ms = update_mflop(scenario) / gflops  # MFLOP / (GFLOP/s) = ms
    best_ms = min(ms_med[f"member_k{k}"] for k in ENSEMBLE_SIZES)
    return {
        **_rates_header(scenario, steps, repeats, med, rates),
        "ms_per_update": ms_med,
        "speedup_by_k": by_k,
        "best_k": best,
        "ensemble_speedup": by_k[best],
        "best_aggregate_env_steps_per_s": min(med[f"{kind}_k{best}"] for kind in ("base", "adapt")),
        "update_mflop": update_mflop(scenario),
        "gemm_gflops": gflops,
        "flop_floor_ms": floor_ms,
        "fraction_of_floor": floor_ms / best_ms,
        "rss_mb_k16_full_buffers": ensemble_rss_mb(scenario, 16),
        "study_rate": profile.study_rate(scenario),
    }


def memory_rows(result: dict[str, object]) -> dict[str, object]:
    """``bench --memory``'s table: RSS at each sample, and its growth once the buffer filled."""
    rows: dict[str, object] = {
        f"rss at {r['steps']:,} steps [MiB]": r["rss_mb"] for r in result["rss_mb"]
    }
    rows["growth after the buffer filled"] = f"{result['growth_after_full']:+.2%}"
    return rows


def env_rows(result: dict[str, object]) -> dict[str, str]:
    """``bench``'s default table: env steps/s of each env, and the crossing's ratio to stock."""
    rows = {f"{k} [steps/s]": f"{v:,.0f}" for k, v in result["steps_per_s"].items()}
    rows["ratio crossing / stock"] = f"{result['ratio_crossing_vs_stock']:.1f}x"
    return rows


def training_rows(result: dict[str, object]) -> dict[str, str]:
    """``bench --training``'s table: label -> formatted value."""
    rows = {f"{k} [env steps/s]": f"{v:,.0f}" for k, v in result["env_steps_per_s"].items()}
    rows |= {
        f"{k} [ms/gradient step]": f"{v:.3f}" for k, v in result["ms_per_gradient_step"].items()
    }
    for key in ("limit_env_steps_per_s", "training_speedup", "fraction_of_limit"):
        rows[key] = f"{result[key]:,.2f}"
    return rows


def ensemble_rows(result: dict[str, object]) -> dict[str, str]:
    """``bench --ensemble``'s table: label -> formatted value."""
    rows = {f"{k} [env steps/s]": f"{v:,.0f}" for k, v in result["env_steps_per_s"].items()}
    rows |= {f"{k} [ms/update]": f"{v:.3f}" for k, v in result["ms_per_update"].items()}
    for key in ("best_k", "ensemble_speedup", "fraction_of_floor", "flop_floor_ms"):
        rows[key] = f"{result[key]:,.3f}"
    rss = result["rss_mb_k16_full_buffers"]
    rows["RSS, 16 members, full buffers [MiB]"] = f"{rss['after']:,.0f}"
    cell = result["study_rate"]
    rows[f"study cell, K = {cell['k']} [env steps/s]"] = f"{cell['env_steps_per_s']:,.0f}"
    rows["study cell, evaluation share"] = f"{cell['evaluation_share']:.1%}"
    return rows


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
