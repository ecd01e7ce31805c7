"""The grid study: Table 1 (eight regimes, original task) and Table 2 (retraining on the
swapped task from two base models), over many seeds, with confidence intervals."""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from grid.batched import train_batch
from grid.dp import true_q
from grid.learning import LearnerConfig, draw_streams, network_seed
from grid.metrics import (
    Settling,
    bootstrap_ci,
    exact_accuracy,
    mse_q,
    mse_star,
    sampled_accuracy,
    settling,
)
from grid.network import init_rows, q_table
from grid.regimes import BY_NAME, REGIMES, Regime
from grid.world import ORIGINAL, SWAPPED, cell_features

ACCURACY_MODES: tuple[str, ...] = ("exact", "rollouts")
_PHASE_ORIGINAL, _PHASE_RETRAIN, _PHASE_EVAL = 1, 2, 3


@dataclass(frozen=True)
class StudyConfig:
    """Settings of one grid study.

    Attributes:
        seeds: number of study seeds (each seed trains every network once).
        first_seed: the first study seed; seeds are ``first_seed .. first_seed + seeds - 1``.
        learner: learning settings shared by every network.
        accuracy: ``"exact"`` (mean over the 7 start cells) or ``"rollouts"`` (the paper's
            estimate from ``rollouts`` random-start roll-outs per evaluation).
        rollouts: roll-outs per evaluation in ``"rollouts"`` mode (paper: 250).
        bases: Table 2's base models, by regime name (paper: supervised and the DQN that
            reached 100%, on-policy + expert).
        settle_fraction: final fraction of evaluations that must be constant to "settle" below
            100%.
        bootstrap_resamples: resamples of each confidence interval.
    """

    seeds: int = 10
    first_seed: int = 0
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    accuracy: str = "exact"
    rollouts: int = 250
    bases: tuple[str, ...] = ("supervised", "policy+expert")
    settle_fraction: float = 0.1
    bootstrap_resamples: int = 10_000

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ValueError(f"seeds must be at least 1, not {self.seeds}")
        if self.accuracy not in ACCURACY_MODES:
            raise ValueError(f"accuracy must be one of {ACCURACY_MODES}")
        unknown = [b for b in self.bases if b not in BY_NAME]
        if unknown:
            raise ValueError(f"unknown base regime(s): {unknown}")

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.seeds))

    @property
    def settle_window(self) -> int:
        return max(1, round(self.settle_fraction * self.learner.n_evals))


@dataclass
class Group:
    """Every seed of one (phase, base, regime) cell of a table.

    Attributes:
        regime: the training regime.
        base: the base regime's name (``None`` in Table 1).
        curves: accuracy after each evaluation, shape ``(seeds, n_evals)``.
        q: final Q-values, shape ``(seeds, 9, 4)``.
        mse_star: shape ``(seeds,)``.
        mse_q: shape ``(seeds,)``.
        settling: one ``Settling`` per seed.
    """

    regime: Regime
    base: str | None
    curves: np.ndarray
    q: np.ndarray
    mse_star: np.ndarray
    mse_q: np.ndarray
    settling: list[Settling]


@dataclass
class StudyResult:
    """Both tables' raw results, plus the trained rows needed for figures."""

    config: StudyConfig
    table1: list[Group]
    table2: list[Group]
    wall_seconds: dict[str, float]


def _run_networks(
    rows: np.ndarray,
    regimes: list[Regime],
    seeds: list[int],
    world,
    cfg: LearnerConfig,
    on_progress: Callable[[int], None] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Train networks in a worker thread while reporting finished episodes."""
    streams = [
        draw_streams(s, cfg.episodes, world.max_steps, len(world.start_cells())) for s in seeds
    ]
    progress = np.zeros(len(seeds), dtype=np.int64)
    out: dict[str, tuple[np.ndarray, np.ndarray] | BaseException] = {}

    def work() -> None:
        try:
            out["result"] = train_batch(rows, regimes, world, cfg, streams, progress)
        except BaseException as err:  # re-raised in the calling thread
            out["result"] = err

    thread = threading.Thread(target=work, daemon=True)
    thread.start()
    reported = 0
    while thread.is_alive():
        thread.join(timeout=0.25)
        done = int(progress.sum())
        if on_progress is not None and done > reported:
            on_progress(done - reported)
            reported = done
    result = out["result"]
    if isinstance(result, BaseException):
        raise result
    if on_progress is not None and int(progress.sum()) > reported:
        on_progress(int(progress.sum()) - reported)
    return result


def _accuracy(success: np.ndarray, cfg: StudyConfig, seed_ids: list[int]) -> np.ndarray:
    if cfg.accuracy == "exact":
        return exact_accuracy(success)
    return np.stack(
        [
            sampled_accuracy(success[i], cfg.rollouts, np.random.default_rng(s))
            for i, s in enumerate(seed_ids)
        ]
    )


def _groups(
    cfg: StudyConfig,
    world,
    regimes: list[Regime],
    bases: list[str | None],
    study_seeds: list[int],
    params: np.ndarray,
    success: np.ndarray,
    eval_seeds: list[int],
) -> list[Group]:
    """Collect per-network results into one Group per (base, regime)."""
    q_all = q_table(params, cell_features())
    q_star = true_q(world)
    acc = _accuracy(success, cfg, eval_seeds)
    keys: dict[tuple[str | None, str], list[int]] = {}
    for i, (base, regime) in enumerate(zip(bases, regimes, strict=True)):
        keys.setdefault((base, regime.name), []).append(i)
    groups = []
    for (base, name), idx in keys.items():
        assert [study_seeds[i] for i in idx] == cfg.seed_list
        groups.append(
            Group(
                regime=BY_NAME[name],
                base=base,
                curves=acc[idx],
                q=q_all[idx],
                mse_star=mse_star(q_all[idx], q_star),
                mse_q=mse_q(q_all[idx], q_star),
                settling=[settling(acc[i], cfg.learner.eval_every, cfg.settle_window) for i in idx],
            )
        )
    return groups


def run_study(cfg: StudyConfig, on_progress: Callable[[int], None] | None = None) -> StudyResult:
    """Train every network of both tables and collect their results.

    Args:
        cfg: the study settings.
        on_progress: called with the number of newly finished training episodes.
    """
    lc = cfg.learner
    walls: dict[str, float] = {}

    # Table 1: every regime, every seed, from a fresh network, on the original task.
    t0 = time.perf_counter()
    regimes1 = [r for _ in cfg.seed_list for r in REGIMES]
    seeds1 = [s for s in cfg.seed_list for _ in REGIMES]
    net_seeds1 = [
        network_seed(s, _PHASE_ORIGINAL, r.number) for s, r in zip(seeds1, regimes1, strict=True)
    ]
    params1, success1 = _run_networks(
        init_rows(net_seeds1), regimes1, net_seeds1, ORIGINAL, lc, on_progress
    )
    eval1 = [network_seed(n, _PHASE_EVAL) for n in net_seeds1]
    table1 = _groups(
        cfg, ORIGINAL, regimes1, [None] * len(regimes1), seeds1, params1, success1, eval1
    )
    walls["table1"] = time.perf_counter() - t0

    # Table 2: from each seed's base networks, every regime, on the swapped task.
    t0 = time.perf_counter()
    base_row = {
        (s, r.name): params1[i] for i, (s, r) in enumerate(zip(seeds1, regimes1, strict=True))
    }
    rows2, regimes2, seeds2, bases2, net_seeds2 = [], [], [], [], []
    for s in cfg.seed_list:
        for b_i, base in enumerate(cfg.bases):
            for r in REGIMES:
                rows2.append(base_row[(s, base)])
                regimes2.append(r)
                seeds2.append(s)
                bases2.append(base)
                net_seeds2.append(network_seed(s, _PHASE_RETRAIN, b_i, r.number))
    params2, success2 = _run_networks(
        np.stack(rows2), regimes2, net_seeds2, SWAPPED, lc, on_progress
    )
    eval2 = [network_seed(n, _PHASE_EVAL) for n in net_seeds2]
    table2 = _groups(cfg, SWAPPED, regimes2, bases2, seeds2, params2, success2, eval2)
    walls["table2"] = time.perf_counter() - t0
    return StudyResult(config=cfg, table1=table1, table2=table2, wall_seconds=walls)


def total_episodes(cfg: StudyConfig) -> int:
    """Training episodes of the whole study (for a progress bar)."""
    per_seed = len(REGIMES) * (1 + len(cfg.bases))
    return per_seed * cfg.seeds * cfg.learner.episodes


def epi_summary(settlings: list[Settling]) -> str:
    """How the seeds ended, most common first: ``"3320 median (8/10); settles at 0% (2/10)"``."""
    n = len(settlings)
    settled = [s.episodes for s in settlings if s.episodes is not None]
    parts = []
    if settled:
        parts.append(f"settled at 100% ({len(settled)}/{n})")
    for label, count in Counter(s.label for s in settlings if s.episodes is None).most_common():
        parts.append(f"{label} ({count}/{n})")
    return "; ".join(parts)


def ci(values: np.ndarray, cfg: StudyConfig, *key: int) -> tuple[float, float, float]:
    """Bootstrap CI with a generator seeded from the cell's identity (reproducible)."""
    rng = np.random.default_rng(network_seed(cfg.first_seed, 99, *key))
    return bootstrap_ci(values, rng, cfg.bootstrap_resamples)
