"""Pure metrics of the grid study: accuracy, Q-value errors, settling, confidence intervals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grid.dp import optimal_mask


def exact_accuracy(success: np.ndarray) -> np.ndarray:
    """Task accuracy as the mean over the start cells.

    Args:
        success: bool, shape ``(..., n_starts)``.

    Returns:
        float array of shape ``(...)``: the exact expectation of uniform-start roll-outs.
    """
    return success.mean(axis=-1)


def sampled_accuracy(success: np.ndarray, rollouts: int, rng: np.random.Generator) -> np.ndarray:
    """The paper's estimate: ``rollouts`` uniformly random starts per evaluation.

    Args:
        success: bool, shape ``(..., n_starts)``.
        rollouts: roll-outs per evaluation (paper: 250).
        rng: source of the random starts.

    Returns:
        float array of shape ``(...)``.
    """
    n_starts = success.shape[-1]
    counts = rng.multinomial(rollouts, np.full(n_starts, 1.0 / n_starts), size=success.shape[:-1])
    return (counts * success).sum(axis=-1) / rollouts


def mse_star(q_hat: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """MSE over the optimal (s, a) pairs of every non-terminal cell (ties all included).

    Args:
        q_hat: learned Q, shape ``(n, 9, 4)``.
        q_true: exact Q, shape ``(9, 4)`` with NaN rows at terminal cells.

    Returns:
        shape ``(n,)``.
    """
    mask = optimal_mask(q_true)
    return ((q_hat[:, mask] - q_true[mask]) ** 2).mean(axis=1)


def mse_q(q_hat: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """MSE over every (s, a) of the non-terminal cells; shapes as in ``mse_star``."""
    mask = ~np.isnan(q_true)
    return ((q_hat[:, mask] - q_true[mask]) ** 2).mean(axis=1)


def decompose(q_hat: np.ndarray, q_true: np.ndarray) -> dict[str, np.ndarray]:
    """The Q error split into its value and advantage parts (docs/dose.md, issue 23).

    With ``V = mean_a Q`` and the centred advantage ``Q - V`` per cell, over the non-terminal
    cells: ``value`` is the mean of ``(V - V*)^2``, ``advantage`` the mean over cells and
    actions of the squared centred-advantage error, and ``value + advantage`` equals
    ``mse_q`` exactly. ``agreement`` is the share of cells with a unique best true action
    where the greedy action (first on ties, as the learners act) is that action.

    Args:
        q_hat: learned Q, shape ``(n, 9, 4)``.
        q_true: exact Q, shape ``(9, 4)`` with NaN rows at terminal cells.

    Returns:
        ``value``, ``advantage``, ``agreement``, each of shape ``(n,)``.
    """
    rows = ~np.isnan(q_true).all(axis=1)
    qh, qt = np.asarray(q_hat, dtype=np.float64)[:, rows], q_true[rows]
    vh, vt = qh.mean(axis=2), qt.mean(axis=1)
    centred = (qh - vh[..., None]) - (qt - vt[:, None])
    best = optimal_mask(q_true)[rows]
    clear = best.sum(axis=1) == 1
    greedy = np.argmax(qh, axis=2)
    hits = np.take_along_axis(np.broadcast_to(best, qh.shape), greedy[..., None], axis=2)[..., 0]
    return {
        "value": ((vh - vt) ** 2).mean(axis=1),
        "advantage": (centred**2).mean(axis=(1, 2)),
        "agreement": hits[:, clear].mean(axis=1),
    }


@dataclass(frozen=True)
class Settling:
    """How an accuracy curve ends.

    Attributes:
        episodes: episodes after which accuracy stays at 100% to the end (None if it does not).
        final: the last accuracy.
        label: the paper's wording: ``"3320"``, ``"settles at 23%"`` or ``"does not settle"``.
    """

    episodes: int | None
    final: float
    label: str


def settling(curve: np.ndarray, eval_every: int, window: int) -> Settling:
    """Read the paper's EPI from one accuracy curve.

    Args:
        curve: accuracy at each evaluation, shape ``(n_evals,)``; index ``k`` is after
            ``k * eval_every`` episodes.
        eval_every: episodes between evaluations.
        window: evaluations at the end that must be constant to "settle" below 100%.
    """
    curve = np.asarray(curve, dtype=float)
    final = float(curve[-1])
    if final >= 1.0:
        below = np.flatnonzero(curve < 1.0)
        k = int(below[-1]) + 1 if below.size else 0
        return Settling(episodes=k * eval_every, final=final, label=str(k * eval_every))
    tail = curve[-window:]
    if np.all(tail == tail[0]):
        return Settling(episodes=None, final=final, label=f"settles at {round(100 * final)}%")
    return Settling(episodes=None, final=final, label="does not settle")


def bootstrap_ci(
    values: np.ndarray, rng: np.random.Generator, resamples: int = 10_000, level: float = 0.95
) -> tuple[float, float, float]:
    """Mean and percentile-bootstrap confidence interval of ``values`` (shape ``(n,)``).

    The grid keeps this small copy of ``intersection_adapt.analysis.stats.bootstrap_ci`` on
    purpose: it shares only the foundation of ``intersection_adapt``, not its analysis.

    Returns:
        (mean, low, high); NaNs for an empty input.
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan"), float("nan"), float("nan")
    idx = rng.integers(0, values.size, size=(resamples, values.size))
    means = values[idx].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(values.mean()), float(lo), float(hi)
