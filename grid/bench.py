"""Benchmark: updates/s of the naive single-network torch loop against the compiled
many-network learner, measured side by side in one run.

    python -m grid.bench [--single-episodes 300] [--batch-episodes 2000] [--repeats 3]

An update is one gradient step on one transition. Medians over ``--repeats`` are printed,
because this machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from grid import batched, reference
from grid.learning import LearnerConfig, draw_streams, network_seed
from grid.network import init_rows
from grid.regimes import REGIMES
from grid.world import ORIGINAL


def bench_single(episodes: int, seed: int) -> tuple[int, float]:
    """(updates, seconds) of the reference loop over all eight regimes, ``episodes`` each."""
    cfg = LearnerConfig(episodes=episodes)
    updates, seconds = 0, 0.0
    for regime in REGIMES:
        s = network_seed(seed, regime.number)
        streams = draw_streams(s, episodes, ORIGINAL.max_steps, 7)
        row = init_rows([s])[0]
        t0 = time.perf_counter()
        reference.train_single(row, regime, ORIGINAL, cfg, streams)
        seconds += time.perf_counter() - t0
        # the reference's update count: replay the same episodes' lengths from the batched run
        counts = np.zeros(1, dtype=np.int64)
        batched.train_batch(row[None], [regime], ORIGINAL, cfg, [streams], updates=counts)
        updates += int(counts[0])
    return updates, seconds


def bench_batched(episodes: int, seeds: int, seed: int) -> tuple[int, float]:
    """(updates, seconds) of ``8 * seeds`` networks trained at once for ``episodes`` each."""
    cfg = LearnerConfig(episodes=episodes)
    regimes = [r for _ in range(seeds) for r in REGIMES]
    net_seeds = [network_seed(seed, k, r.number) for k in range(seeds) for r in REGIMES]
    streams = [draw_streams(s, episodes, ORIGINAL.max_steps, 7) for s in net_seeds]
    rows = init_rows(net_seeds)
    counts = np.zeros(len(rows), dtype=np.int64)
    t0 = time.perf_counter()
    batched.train_batch(rows, regimes, ORIGINAL, cfg, streams, updates=counts)
    return int(counts.sum()), time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grid.bench", description=__doc__.split("\n")[0])
    p.add_argument("--single-episodes", type=int, default=300)
    p.add_argument("--batch-episodes", type=int, default=2000)
    p.add_argument("--batch-seeds", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    bench_batched(10, 1, seed=99)  # compile (or load the kernel cache) outside the timing
    single, many = [], []
    for rep in range(args.repeats):
        u, s = bench_single(args.single_episodes, seed=rep)
        single.append(u / s)
        u, s = bench_batched(args.batch_episodes, args.batch_seeds, seed=rep)
        many.append(u / s)
    result = {
        "single_updates_per_s": statistics.median(single),
        "batched_updates_per_s": statistics.median(many),
        "speedup": statistics.median(many) / statistics.median(single),
        "repeats": args.repeats,
        "batched_networks": 8 * args.batch_seeds,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"single-network torch loop : {result['single_updates_per_s']:>12,.0f} updates/s")
        print(
            f"compiled, {result['batched_networks']} networks  : "
            f"{result['batched_updates_per_s']:>12,.0f} updates/s"
        )
        print(f"speed-up (median ratio)   : {result['speedup']:>12.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
