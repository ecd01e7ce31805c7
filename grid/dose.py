"""The grid's dose-response study (issue 12): many bases with their Q errors, each retrained.

Bases: every Table-1 regime trained on the original task for ``base_seeds`` seeds, plus the
budget ladders of ``ladder_regimes`` (their snapshots after every ``episodes / ladder_points``
episodes, taken inside the run: ``batched.train_batch(snapshots=...)``). Each base has its MSE*
and MSEq against the original task's exact Q-values. Retraining: every base on the swapped task
under each of ``retrain_regimes`` for ``retrain_seeds`` seeds, all in one batched call. The
adaptation cost of a run is its episodes to settle at 100% (the paper's EPI; a run that never
settles counts as the whole budget) and ``1 - AUC`` of its accuracy curve.

The kind of a base is its training regime; ``intersection_adapt.analysis.dose_response`` (via
``python -m intersection_adapt.dose``) tests the within-kind association. Phases 4 and 5 of
``network_seed`` keep every stream disjoint from the Table study's phases 1-3.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grid.batched import train_batch
from grid.dp import true_q
from grid.learning import LearnerConfig, draw_streams, network_seed
from grid.metrics import exact_accuracy, mse_q, mse_star, settling
from grid.network import N_PARAMS, init_rows, q_table
from grid.regimes import BY_NAME, REGIMES, Regime
from grid.world import ORIGINAL, SWAPPED, GridWorld, cell_features
from intersection_adapt.atomic import atomic_path

PHASE_BASE, PHASE_RETRAIN = 4, 5


@dataclass(frozen=True)
class DoseConfig:
    """The dose-response study's design (counts; the learner's settings are Table 1's)."""

    base_seeds: int = 2
    ladder_regimes: tuple[str, ...] = ("policy+expert", "random+policy")
    ladder_points: int = 10  # snapshots per ladder run, the last one the final network
    retrain_seeds: int = 10
    retrain_regimes: tuple[str, ...] = ("policy+expert", "random+expert")
    learner: LearnerConfig = field(default_factory=LearnerConfig)

    def __post_init__(self) -> None:
        unknown = [r for r in (*self.ladder_regimes, *self.retrain_regimes) if r not in BY_NAME]
        if unknown:
            raise ValueError(f"unknown regime(s): {unknown}")
        if min(self.base_seeds, self.ladder_points, self.retrain_seeds) < 1:
            raise ValueError("base_seeds, ladder_points and retrain_seeds must be at least 1")
        if self.learner.episodes % self.ladder_points:
            raise ValueError("ladder_points must divide the training episodes")


@dataclass(frozen=True)
class Base:
    """One base network: its kind (training regime), seed, training episodes and Q errors."""

    index: int
    kind: str
    seed: int
    episodes: int
    mse_star: float
    mse_q: float


def train_bases(cfg: DoseConfig) -> tuple[list[Base], np.ndarray]:
    """Every base and its parameters ``(n_bases, N_PARAMS)``."""
    lc, world = cfg.learner, ORIGINAL
    regimes = [r for _ in range(cfg.base_seeds) for r in REGIMES]
    seeds = [s for s in range(cfg.base_seeds) for _ in REGIMES]
    net_seeds = [network_seed(s, PHASE_BASE, r.number) for s, r in zip(seeds, regimes, strict=True)]
    streams = [draw_streams(n, lc.episodes, world.max_steps, 7) for n in net_seeds]
    snaps = np.zeros((len(regimes), cfg.ladder_points, N_PARAMS), dtype=np.float32)
    train_batch(init_rows(net_seeds), regimes, world, lc, streams, snapshots=snaps)
    every = lc.episodes // cfg.ladder_points
    rows, meta = [], []
    for i, (s, r) in enumerate(zip(seeds, regimes, strict=True)):
        points = range(cfg.ladder_points) if r.name in cfg.ladder_regimes else [-1]
        for k in points:
            rows.append(snaps[i, k])
            meta.append((r.name, s, every * (k + 1) if k >= 0 else lc.episodes))
    params = np.stack(rows)
    q = q_table(params, cell_features())
    star, allq = mse_star(q, true_q(world)), mse_q(q, true_q(world))
    bases = [
        Base(j, kind, seed, episodes, float(star[j]), float(allq[j]))
        for j, (kind, seed, episodes) in enumerate(meta)
    ]
    return bases, params


#: the most memory one batched call's random streams may take [bytes]: a network's actions
#: are drawn as int8 and copied to int64 for the kernel, 9 bytes per step of every episode
STREAM_BYTES = 2 * 1024**3


def part_key(
    rows: np.ndarray,
    regimes: list[Regime],
    net_seeds: list[int],
    lc: LearnerConfig,
    world: GridWorld,
) -> str:
    """A batched call's identity: its start rows, regimes, seeds, learner and world (sha256)."""
    h = hashlib.sha256(np.ascontiguousarray(rows).tobytes())
    h.update(repr((rows.dtype.str, rows.shape, [r.name for r in regimes], net_seeds)).encode())
    h.update(repr((lc, world)).encode())
    return h.hexdigest()


def stored_part(parts: Path | None, key: str, shape: tuple[int, int]) -> np.ndarray | None:
    """A finished call's curves, ``shape``, read from ``parts/KEY.npy`` (None: not there, or
    not a plain float array of that shape: then the call is trained again)."""
    if parts is None:
        return None
    try:
        curves = np.load(parts / f"{key}.npy", allow_pickle=False)
    except (OSError, ValueError):
        return None
    ok = curves.shape == shape and curves.dtype.kind == "f" and np.isfinite(curves).all()
    return curves if ok else None


def retrain_curves(
    rows: np.ndarray,
    regimes: list[Regime],
    net_seeds: list[int],
    lc: LearnerConfig,
    parts: Path | None = None,
) -> list[np.ndarray]:
    """Each network's exact accuracy curve on the swapped task, ``(lc.n_evals,)``, trained in
    batched calls of as many networks as ``STREAM_BYTES`` holds (see ``retrain_rows``).

    With ``parts``, each call's curves are kept in ``parts/KEY.npy`` (``part_key``) as it
    ends, and a call already kept there is read instead of trained: an interrupted study
    resumes where it stopped, with the same numbers (runs do not depend on the batching).
    """
    world = SWAPPED
    size = max(1, STREAM_BYTES // (9 * lc.episodes * world.max_steps))
    curves: list[np.ndarray] = []
    for lo in range(0, len(rows), size):
        part = slice(lo, lo + size)
        key = part_key(rows[part], regimes[part], net_seeds[part], lc, world)
        done = stored_part(parts, key, (len(rows[part]), lc.n_evals))
        if done is None:
            streams = [draw_streams(n, lc.episodes, world.max_steps, 7) for n in net_seeds[part]]
            _, success = train_batch(rows[part], regimes[part], world, lc, streams)
            done = exact_accuracy(success)
            if parts is not None:
                parts.mkdir(parents=True, exist_ok=True)
                with atomic_path(parts / f"{key}.npy") as tmp:
                    np.save(tmp, done, allow_pickle=False)
        curves += list(done)
    return curves


def retrain_rows(
    rows: np.ndarray,
    regimes: list[Regime],
    net_seeds: list[int],
    lc: LearnerConfig,
    parts: Path | None = None,
) -> list[dict[str, object]]:
    """Retrain networks on the swapped task, in batched calls of as many networks as fit
    ``STREAM_BYTES``; each run's cost and curve. Networks are independent in the kernel (own
    streams, own Adam), so a run's numbers do not depend on how the networks are batched.

    Args:
        rows: start parameters, shape ``(n, N_PARAMS)``.
        regimes: the retraining regime of each network.
        net_seeds: each network's stream seed.
        lc: the learner's settings.
        parts: where finished batched calls are kept (see ``retrain_curves``).

    Returns:
        Per network: ``epi`` (episodes to settle at 100%, None if never), ``epi_censored``
        (the budget if never), ``final_accuracy`` and ``auc`` (the mean of its curve).
    """
    window = max(1, round(0.1 * lc.n_evals))
    out = []
    for curve in retrain_curves(rows, regimes, net_seeds, lc, parts):
        settled = settling(curve, lc.eval_every, window)
        out.append(
            {
                "epi": settled.episodes,
                "epi_censored": lc.episodes if settled.episodes is None else settled.episodes,
                "final_accuracy": float(curve[-1]),
                "auc": float(curve.mean()),
            }
        )
    return out


def retrain(
    cfg: DoseConfig, bases: list[Base], params: np.ndarray, parts: Path | None = None
) -> list[dict[str, object]]:
    """Every base under every retraining regime and seed, on the swapped task: one row each."""
    jobs = [
        (b, BY_NAME[name], t)
        for b in bases
        for name in cfg.retrain_regimes
        for t in range(cfg.retrain_seeds)
    ]
    net_seeds = [network_seed(b.seed, PHASE_RETRAIN, b.index, r.number, t) for b, r, t in jobs]
    rows = np.stack([params[b.index] for b, _, _ in jobs])
    runs = retrain_rows(rows, [r for _, r, _ in jobs], net_seeds, cfg.learner, parts)
    return [
        {"base": b.index, "regime": r.name, "retrain_seed": t, **run}
        for (b, r, t), run in zip(jobs, runs, strict=True)
    ]


def run_dose(cfg: DoseConfig, parts: Path | None = None) -> dict[str, object]:
    """The whole study: bases, retraining (resumable through ``parts``), wall times."""
    t0 = time.perf_counter()
    bases, params = train_bases(cfg)
    t1 = time.perf_counter()
    runs = retrain(cfg, bases, params, parts)
    t2 = time.perf_counter()
    return {
        "bases": bases,
        "runs": runs,
        "wall_seconds": {"bases": t1 - t0, "retrain": t2 - t1, "total": t2 - t0},
    }
