"""The grid's interventions on the Q error (issue 23): move a base's error on purpose, retrain.

Bases are *exact-Q* networks: fresh networks regressed onto the original task's exact Q-values
at every non-terminal cell, so that each starts near zero error. Every intervention is a change
to a base's flat parameter row (``grid.network``'s layout):

- ``value``, level ``c``: ``c`` added to every output bias (greedy actions unchanged);
- ``advantage``, level ``e``: a fixed random last-layer direction, zero-mean over actions (so
  the value part is untouched), scaled so that its RMS over the cells and actions is ``e``;
- ``head``: the last layer re-initialised;
- ``shrink``, level ``lam``: every parameter ``lam * theta + noise * theta_fresh``.

Each variant is retrained on the swapped task. A base's retraining seed ``t`` draws the same
streams for every variant of the base, so variants of one base differ only by the intervention.
The rules that judge the runs are in docs/dose.md;
``intersection_adapt.analysis.intervention_effects`` applies them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from grid.dose import retrain_rows
from grid.dp import true_q
from grid.learning import LearnerConfig, network_seed
from grid.metrics import decompose, mse_q
from grid.network import HIDDEN, N_INPUTS, N_OUTPUTS, make_torch_net, q_table, to_flat
from grid.regimes import BY_NAME
from grid.world import ORIGINAL, SWAPPED, cell_features

PHASE_BASE, PHASE_DIRECTION, PHASE_FRESH, PHASE_RETRAIN = 6, 7, 8, 9
#: Offsets of the last layer in a flat row: ``W2`` (4 x 512) then ``b2`` (4).
W2 = HIDDEN * N_INPUTS + HIDDEN
B2 = W2 + N_OUTPUTS * HIDDEN
LADDERS: tuple[str, ...] = ("base", "value", "advantage", "head", "shrink")
#: how a run's adaptation cost is read (``InterventionConfig.cost``)
COSTS: tuple[str, ...] = ("1-auc", "episodes")


@dataclass(frozen=True)
class InterventionConfig:
    """The grid intervention study's design (levels in reward units unless stated).

    Attributes:
        base_seeds: exact-Q bases, one per seed.
        fit_steps: full-batch Adam steps of the regression onto the exact Q.
        fit_lr: its learning rate.
        value_levels: value shifts ``c`` (RMS value error of an exact base), both signs
            (docs/statistics.md, rule 5: each sign is read as its own ladder).
        advantage_levels: RMS of the added advantage direction.
        shrink_levels: shrink factors ``lam`` of shrink-and-perturb.
        shrink_noise: the weight of the fresh initialisation in shrink-and-perturb.
        retrain_seeds: retraining seeds per variant and regime.
        retrain_regimes: retraining regimes (the dose study's two cells).
        learner: the learner's settings (Table 1's).
        cost: a run's adaptation cost as the analysis reads it: ``"1-auc"`` (rule 6: it moves
            even when the run never settles) or ``"episodes"`` (episodes to settle, censored at
            the budget: the study's records before rule 6, which carry no ``cost``).
    """

    base_seeds: int = 5
    fit_steps: int = 5000
    fit_lr: float = 3e-3
    value_levels: tuple[float, ...] = (-80.0, -40.0, -20.0, -10.0, 10.0, 20.0, 40.0, 80.0)
    advantage_levels: tuple[float, ...] = (10.0, 20.0, 40.0, 80.0)
    shrink_levels: tuple[float, ...] = (0.8, 0.5, 0.2)
    shrink_noise: float = 0.1
    retrain_seeds: int = 20
    retrain_regimes: tuple[str, ...] = ("policy+expert", "random+expert")
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    cost: str = "1-auc"

    def __post_init__(self) -> None:
        unknown = [r for r in self.retrain_regimes if r not in BY_NAME]
        if unknown:
            raise ValueError(f"unknown regime(s): {unknown}")
        if min(self.base_seeds, self.fit_steps, self.retrain_seeds) < 1:
            raise ValueError("base_seeds, fit_steps and retrain_seeds must be at least 1")
        if any(not 0.0 < lam < 1.0 for lam in self.shrink_levels):
            raise ValueError("shrink levels must lie strictly between 0 and 1")
        if any(level <= 0 for level in self.advantage_levels) or 0.0 in self.value_levels:
            raise ValueError("advantage levels must be positive and value shifts non-zero")
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {COSTS}, not {self.cost!r}")

    def variants(self) -> list[tuple[str, float]]:
        """Every (ladder, level) of one base; the untouched base first, at level 0."""
        return [
            ("base", 0.0),
            *(("value", c) for c in self.value_levels),
            *(("advantage", e) for e in self.advantage_levels),
            ("head", 0.0),
            *(("shrink", lam) for lam in self.shrink_levels),
        ]


def fit_exact_q(seed: int, steps: int, lr: float) -> np.ndarray:
    """A fresh network (``make_torch_net(seed)``) regressed onto the original task's exact Q.

    Full-batch Adam on the MSE over every action of the non-terminal cells.

    Returns:
        its flat parameters, shape ``(N_PARAMS,)``, float32.
    """
    q = true_q(ORIGINAL)
    rows = ~np.isnan(q).all(axis=1)
    x = torch.from_numpy(cell_features()[rows])
    y = torch.from_numpy(q[rows].astype(np.float32))
    net = make_torch_net(seed)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = ((net(x) - y) ** 2).mean()
        loss.backward()
        opt.step()
    return to_flat(net)


def hidden(row: np.ndarray) -> np.ndarray:
    """The hidden layer's activations at every cell, shape ``(9, HIDDEN)``."""
    w1 = row[: HIDDEN * N_INPUTS].reshape(HIDDEN, N_INPUTS).astype(np.float64)
    b1 = row[HIDDEN * N_INPUTS : W2].astype(np.float64)
    return np.maximum(cell_features() @ w1.T + b1, 0.0)


def value_shift(row: np.ndarray, c: float) -> np.ndarray:
    """``row`` with ``c`` added to every output bias."""
    out = row.copy()
    out[B2:] += np.float32(c)
    return out


def advantage_perturbation(row: np.ndarray, rms: float, seed: int) -> np.ndarray:
    """``row`` plus a last-layer direction with zero mean over actions and output RMS ``rms``.

    The direction is one Gaussian draw (``seed``) in ``W2`` and ``b2``, centred over the 4
    actions for every hidden unit and for the bias, so the added output has zero mean over
    actions at every cell. It is scaled so that the added output's RMS over the non-terminal
    cells and all actions is ``rms``.
    """
    rng = np.random.default_rng(seed)
    dw = rng.standard_normal((N_OUTPUTS, HIDDEN)) / np.sqrt(HIDDEN)
    db = rng.standard_normal(N_OUTPUTS)
    dw -= dw.mean(axis=0, keepdims=True)
    db -= db.mean()
    cells = ~np.isnan(true_q(ORIGINAL)).all(axis=1)
    added = hidden(row)[cells] @ dw.T + db
    scale = rms / np.sqrt((added**2).mean())
    out = row.astype(np.float64)
    out[W2:B2] += scale * dw.ravel()
    out[B2:] += scale * db
    return out.astype(np.float32)


def head_reset(row: np.ndarray, seed: int) -> np.ndarray:
    """``row`` with its last layer replaced by a fresh initialisation's (``seed``)."""
    out = row.copy()
    out[W2:] = to_flat(make_torch_net(seed))[W2:]
    return out


def shrink_perturb(row: np.ndarray, lam: float, noise: float, seed: int) -> np.ndarray:
    """``lam * row + noise * fresh`` (Ash and Adams, 2020), ``fresh`` a new init (``seed``)."""
    fresh = to_flat(make_torch_net(seed)).astype(np.float64)
    return (lam * row.astype(np.float64) + noise * fresh).astype(np.float32)


def make_variant(row: np.ndarray, ladder: str, level: float, base_seed: int, cfg) -> np.ndarray:
    """One intervention on a base row; the seeds of its random parts depend on the base only."""
    if ladder == "base":
        return row.copy()
    if ladder == "value":
        return value_shift(row, level)
    if ladder == "advantage":
        return advantage_perturbation(row, level, network_seed(base_seed, PHASE_DIRECTION))
    if ladder == "head":
        return head_reset(row, network_seed(base_seed, PHASE_FRESH))
    if ladder == "shrink":
        return shrink_perturb(row, level, cfg.shrink_noise, network_seed(base_seed, PHASE_FRESH))
    raise ValueError(f"unknown ladder {ladder!r}; expected one of {LADDERS}")


def variant_rows(cfg: InterventionConfig) -> tuple[list[dict[str, object]], np.ndarray]:
    """Every base's variants with their decomposed errors, and their parameters.

    Returns:
        one record per variant (base seed, ladder, level, and per task ``original`` and
        ``swapped``: ``value``, ``advantage``, ``mse_q``, ``agreement``), and the rows
        ``(n_variants, N_PARAMS)``.
    """
    records, rows = [], []
    for s in range(cfg.base_seeds):
        base = fit_exact_q(network_seed(s, PHASE_BASE), cfg.fit_steps, cfg.fit_lr)
        for ladder, level in cfg.variants():
            rows.append(make_variant(base, ladder, level, s, cfg))
            records.append({"variant": len(records), "base": s, "ladder": ladder, "level": level})
    params = np.stack(rows)
    q = q_table(params, cell_features())
    for task, world in (("original", ORIGINAL), ("swapped", SWAPPED)):
        truth = true_q(world)
        parts = decompose(q, truth) | {"mse_q": mse_q(q, truth)}
        for i, rec in enumerate(records):
            rec.update({f"{task}_{k}": float(v[i]) for k, v in parts.items()})
    return records, params


def run_interventions(cfg: InterventionConfig, parts: Path | None = None) -> dict[str, object]:
    """The whole study: variants, then every variant x regime x seed retrained (in batched
    calls, kept in ``parts`` as they end so that a rerun resumes)."""
    t0 = time.perf_counter()
    variants, params = variant_rows(cfg)
    t1 = time.perf_counter()
    jobs = [
        (v, BY_NAME[name], t)
        for v in variants
        for name in cfg.retrain_regimes
        for t in range(cfg.retrain_seeds)
    ]
    seeds = [network_seed(v["base"], PHASE_RETRAIN, r.number, t) for v, r, t in jobs]
    rows = np.stack([params[v["variant"]] for v, _, _ in jobs])
    runs = retrain_rows(rows, [r for _, r, _ in jobs], seeds, cfg.learner, parts)
    t2 = time.perf_counter()
    out = [
        {"variant": v["variant"], "regime": r.name, "retrain_seed": t, **run}
        for (v, r, t), run in zip(jobs, runs, strict=True)
    ]
    return {
        "variants": variants,
        "runs": out,
        "wall_seconds": {"variants": t1 - t0, "retrain": t2 - t1, "total": t2 - t0},
    }
