"""Monte-Carlo ground truth of the expert's Q-values in the crossing, on the batched simulator.

``Q_r(s, a)`` is the discounted return (the learner's rewards: the rule's, times
``rewards.scale``, discount ``dqn.gamma``) of taking ``a`` in state ``s`` and then following the
expert of rule ``r`` to the episode's end. A state is a whole simulator scene (every car, the
ego, the clock and the already drawn next headway), sampled from the episodes of a *source*
policy: the expert of either rule, a uniformly random policy, or a base's greedy policy.

Futures: given the scene *and its traffic generator*, the future is deterministic (the expert
and the dynamics are deterministic; ``determinism_check`` replays pairs with copies of the
scene's own generator and finds them equal). The traffic still to spawn is not part of what the
ego can know, so every roll-out re-seeds the scene's generator (stream ``monte_carlo``), and a
pair's value is the mean over its roll-outs, with the standard error of that mean. Roll-outs are
doubled (32, 64, ...) for the pairs whose standard error is not yet below a share of the rule's
spread of values (the standard deviation of all its pairs' values), up to a cap.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from intersection_adapt.config import Scenario
from intersection_adapt.seeds import stream_seed
from intersection_adapt.world.batched import BatchedCrossing

Policy = Callable[[BatchedCrossing, np.ndarray], np.ndarray]  # (scenes, observations) -> actions
CHUNK_ROWS = 4096  # roll-outs simulated together (bounds memory; larger batches run slower)


def rollout_seeds(mc_seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """Roll-out index -> its traffic seed in stream ``monte_carlo`` of run ``mc_seed``
    (``estimate``'s ``seed_of``)."""
    return lambda idx: np.array([stream_seed("monte_carlo", mc_seed, int(i)) for i in idx])


def expert_policy(gap_px: float) -> Policy:
    """The rule-based expert of a ``gap_px`` rule."""
    return lambda sim, obs: sim.expert_actions(gap_px)


def random_policy(rng: np.random.Generator) -> Policy:
    """Uniformly random stop/go actions."""
    return lambda sim, obs: rng.integers(2, size=sim.n)


def perturbed_expert(gap_px: float, prob: float, rng: np.random.Generator) -> Policy:
    """The expert, with each action replaced by a random one with probability ``prob``."""

    def act(sim: BatchedCrossing, obs: np.ndarray) -> np.ndarray:
        a = sim.expert_actions(gap_px)
        flip = rng.random(sim.n) < prob
        return np.where(flip, rng.integers(2, size=sim.n), a)

    return act


def model_policy(model) -> Policy:
    """A model's greedy policy on the observations (its ``q_net``)."""
    import torch as th

    def act(sim: BatchedCrossing, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return model.q_net(th.as_tensor(obs)).argmax(dim=1).numpy()

    return act


def sample_states(
    scenario: Scenario,
    policy: Policy,
    seeds: list[int],
    n_states: int,
    keep_prob: float,
    rng: np.random.Generator,
    batch: int = 64,
) -> BatchedCrossing:
    """``n_states`` live (not yet terminal) scenes visited by ``policy`` in the episodes of
    ``seeds`` (``batch`` episodes at a time, in order), each kept with probability
    ``keep_prob``; every kept scene keeps a copy of its generator.

    Raises:
        ValueError: the episodes of ``seeds`` visit fewer than ``n_states`` kept states.
    """
    parts, count, used = [], 0, 0
    while count < n_states:
        if used >= len(seeds):
            raise ValueError(f"{len(seeds)} episodes gave {count} of {n_states} states")
        chunk = seeds[used : used + batch]
        used += len(chunk)
        sim = BatchedCrossing(scenario, len(chunk))
        for i, s in enumerate(chunk):
            sim.reset_scene(i, seed=int(s))
        live, obs = np.ones(sim.n, bool), sim.observe()
        while live.any() and count < n_states:
            rows = np.flatnonzero(live & (rng.random(sim.n) < keep_prob))[: n_states - count]
            if rows.size:
                part = sim.take(rows)
                part.rngs = [copy.deepcopy(g) for g in part.rngs]
                parts.append(part)
                count += rows.size
            out = sim.step(policy(sim, obs), live)
            obs = out["obs"]
            live &= ~out["terminated"]
    return BatchedCrossing.concat(parts)


def returns(
    states: BatchedCrossing,
    rows: np.ndarray,
    actions: np.ndarray,
    seeds: np.ndarray | None,
    gap_px: float,
    gamma: float,
    compact_share: float = 0.1,
) -> np.ndarray:
    """Discounted scaled returns of ``actions[i]`` in scene ``rows[i]``, then the rule's expert.

    Args:
        states: the scenes.
        rows: one scene index per roll-out (repeats allowed), ``(m,)``.
        actions: the first action per roll-out, ``(m,)``.
        seeds: one traffic seed per roll-out, ``(m,)``; None keeps a copy of each scene's own
            generator (the exact replay of ``determinism_check``).
        gap_px: the rule: its rewards and its expert.
        gamma: the discount.
        compact_share: drop finished roll-outs from the batch once this share of it is done.

    Returns:
        ``(m,)`` returns in the learner's scaled reward units.
    """
    sim = states.take(np.asarray(rows, dtype=np.int64))
    sim.scenario = states.scenario.with_gap(gap_px)
    if seeds is None:
        sim.rngs = [copy.deepcopy(g) for g in sim.rngs]
    else:
        sim.rngs = [np.random.default_rng(int(s)) for s in seeds]
    scale = sim.scenario.rewards.scale
    total = np.zeros(sim.n)
    ids, discount = np.arange(sim.n), np.ones(sim.n)
    active, a = np.ones(sim.n, bool), np.asarray(actions, dtype=np.int64)
    while True:
        out = sim.step(a, active)
        total[ids[active]] += discount[active] * out["reward"][active] * scale
        discount *= gamma
        active &= ~out["terminated"]
        if not active.any():
            return total
        if (~active).mean() > compact_share:
            keep = np.flatnonzero(active)
            sim, ids, discount = sim.take(keep), ids[keep], discount[keep]
            active = np.ones(keep.size, bool)
        a = sim.expert_actions(gap_px)


@dataclass(frozen=True)
class RuleEstimate:
    """One rule's Monte-Carlo Q: ``q``, ``se`` and ``rollouts`` ``(n, 2)``; ``spread`` is the
    standard deviation of all values; ``converged`` is True where ``se < share * spread``."""

    q: np.ndarray
    se: np.ndarray
    rollouts: np.ndarray
    spread: float
    converged: np.ndarray


def estimate(
    states: BatchedCrossing,
    gap_px: float,
    gamma: float,
    seed_of: Callable[[np.ndarray], np.ndarray],
    initial: int,
    maximum: int,
    se_share: float,
    pairs: np.ndarray | None = None,
) -> RuleEstimate:
    """Adaptive Monte-Carlo Q of both actions at every scene of ``states`` under one rule.

    Args:
        states: the scenes, ``n`` of them.
        gap_px: the rule.
        gamma: the discount.
        seed_of: traffic seed per roll-out from its index ``pair * maximum + j`` (``j``: the
            pair's ``j``-th roll-out), so that a pair's futures do not depend on the others'.
        initial: roll-outs per pair in the first round; then doubled for unconverged pairs.
        maximum: the cap per pair.
        se_share: the target standard error, as a share of the spread.
        pairs: (scene, action) pairs to estimate, ``(p, 2)`` (default: every scene, both).
    """
    n = states.n
    pair_of = np.array([(i, a) for i in range(n) for a in (0, 1)]) if pairs is None else pairs
    p = len(pair_of)
    sums, squares, k = np.zeros(p), np.zeros(p), np.zeros(p, np.int64)
    todo, add = np.arange(p), initial
    while todo.size:
        batch = np.repeat(todo, add)
        j = np.tile(np.arange(add), todo.size) + k[batch]
        seeds = seed_of(batch * maximum + j)
        ret = np.empty(batch.size)
        for lo in range(0, batch.size, CHUNK_ROWS):
            sl = slice(lo, lo + CHUNK_ROWS)
            ret[sl] = returns(
                states, pair_of[batch[sl], 0], pair_of[batch[sl], 1], seeds[sl], gap_px, gamma
            )
        ret = ret.reshape(todo.size, add)
        sums[todo] += ret.sum(axis=1)
        squares[todo] += (ret**2).sum(axis=1)
        k[todo] += add
        mean, se = _mean_se(sums, squares, k)
        spread = float(mean.std())
        todo = np.flatnonzero((se >= se_share * spread) & (k < maximum))
        add = int(k[todo[0]]) if todo.size else 0
    mean, se = _mean_se(sums, squares, k)
    spread = float(mean.std())
    shape = (-1, 2) if pairs is None else (-1,)
    return RuleEstimate(
        mean.reshape(shape),
        se.reshape(shape),
        k.reshape(shape),
        spread,
        (se < se_share * spread).reshape(shape),
    )


def _mean_se(sums: np.ndarray, squares: np.ndarray, k: np.ndarray):
    mean = sums / k
    var = np.maximum(squares - k * mean**2, 0.0) / np.maximum(k - 1, 1)
    return mean, np.sqrt(var / k)


def determinism_check(
    states: BatchedCrossing, gap_px: float, gamma: float, n_pairs: int
) -> dict[str, float]:
    """Replays the first ``n_pairs`` scenes' two actions twice with copies of each scene's own
    generator: the largest difference (0 if the future is deterministic given scene and
    generator), and, for contrast, the largest difference between two re-seeded futures."""
    rows = np.repeat(np.arange(min(n_pairs, states.n)), 2)
    acts = np.tile([0, 1], rows.size // 2)
    first = returns(states, rows, acts, None, gap_px, gamma)
    second = returns(states, rows, acts, None, gap_px, gamma)
    reseeded = returns(states, rows, acts, np.arange(rows.size) + 1, gap_px, gamma)
    return {
        "pairs": int(rows.size),
        "max_abs_replay_difference": float(np.abs(first - second).max()),
        "max_abs_reseeded_difference": float(np.abs(first - reseeded).max()),
    }


@dataclass(frozen=True)
class GroundTruth:
    """The Monte-Carlo Q table: ``n`` states, ``r`` rules.

    Attributes:
        obs: each state's observation, ``(n, obs_dim)`` float32.
        source: the policy whose episodes it came from, ``(n,)`` str.
        rules_px: the rules, ``(r,)``.
        q, se: the value and its standard error per (rule, state, action), ``(r, n, 2)``.
        rollouts: roll-outs behind each, ``(r, n, 2)``.
        expert_action: each rule's expert action per state, ``(r, n)``.
        spread: each rule's standard deviation of values, ``(r,)``.
    """

    obs: np.ndarray
    source: np.ndarray
    rules_px: np.ndarray
    q: np.ndarray
    se: np.ndarray
    rollouts: np.ndarray
    expert_action: np.ndarray
    spread: np.ndarray

    def save(self, path: Path) -> None:
        with open(path, "wb") as f:
            np.savez_compressed(f, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @classmethod
    def load(cls, path: Path) -> GroundTruth:
        d = np.load(path, allow_pickle=False)
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})

    def rule(self, gap_px: float) -> int:
        """The index of a rule."""
        (idx,) = np.flatnonzero(np.isclose(self.rules_px, gap_px))
        return int(idx)

    def describe(self, share: float) -> dict[str, object]:
        """What the record says about the table: states per source, and per rule the spread,
        the standard errors (and how many are below ``share`` of the spread) and roll-outs."""
        sources, counts = np.unique(self.source, return_counts=True)
        per_rule = {}
        for j, gap in enumerate(self.rules_px):
            se, spread = self.se[j], float(self.spread[j])
            per_rule[f"{gap:g}"] = {
                "spread": spread,
                "max_se": float(se.max()),
                "median_se": float(np.median(se)),
                "max_se_share_of_spread": float(se.max() / spread),
                "pairs_below_share": int((se < share * spread).sum()),
                "pairs": int(se.size),
                "rollouts_min": int(self.rollouts[j].min()),
                "rollouts_median": float(np.median(self.rollouts[j])),
                "rollouts_max": int(self.rollouts[j].max()),
                "rollouts_total": int(self.rollouts[j].sum()),
                "q_min": float(self.q[j].min()),
                "q_max": float(self.q[j].max()),
            }
        return {
            "states": len(self.obs),
            "states_per_source": {str(s): int(c) for s, c in zip(sources, counts, strict=True)},
            "rules_px": [float(g) for g in self.rules_px],
            "per_rule": per_rule,
        }


def decompose(q_hat: np.ndarray, q: np.ndarray, se: np.ndarray) -> dict[str, float]:
    """The Q error's value and advantage parts, and the greedy agreement (docs/dose.md).

    ``value`` is the mean over states of ``(V - V*)^2`` with ``V`` the mean over actions;
    ``advantage`` the mean over states and actions of the squared error of ``Q - V`` (with two
    actions, ``(dQ - dQ*)^2 / 4`` for ``dQ = Q(go) - Q(stop)``); the two sum to the MSE over
    actions. ``agreement`` is the share of argmax matches over the states whose true go-minus-
    stop exceeds twice its standard error (NaN if there is none). The grid keeps its own copy
    with an exact truth (``grid.metrics.decompose``).

    Args:
        q_hat, q, se: the model's values, the truth and its standard errors, ``(n, 2)``.
    """
    v_hat, v = q_hat.mean(axis=1), q.mean(axis=1)
    centred = (q_hat - v_hat[:, None]) - (q - v[:, None])
    gap, gap_se = q[:, 1] - q[:, 0], np.sqrt(se[:, 0] ** 2 + se[:, 1] ** 2)
    clear = np.abs(gap) > 2 * gap_se
    hits = np.argmax(q_hat, axis=1) == np.argmax(q, axis=1)
    return {
        "value": float(((v_hat - v) ** 2).mean()),
        "advantage": float((centred**2).mean()),
        "agreement": float(hits[clear].mean()) if clear.any() else float("nan"),
        "clear_states": int(clear.sum()),
    }


def q_errors(model, gt: GroundTruth) -> dict[str, float]:
    """A model's squared Q error against the table, per rule: over both actions
    (``mse_rG``), on the rule's expert action (``mse_expert_rG``), per source
    (``mse_rG_from_SOURCE``), and split (``value_rG``, ``advantage_rG``, ``agreement_rG``,
    ``clear_states_rG``: ``decompose``)."""
    import torch as th

    with th.no_grad():
        q_hat = model.q_net(th.as_tensor(gt.obs, dtype=th.float32)).numpy().astype(float)
    out: dict[str, float] = {}
    for j, gap in enumerate(gt.rules_px):
        sq = (q_hat - gt.q[j]) ** 2
        tag = f"r{gap:g}"
        out[f"mse_{tag}"] = float(sq.mean())
        out[f"mse_expert_{tag}"] = float(sq[np.arange(len(sq)), gt.expert_action[j]].mean())
        for source in dict.fromkeys(gt.source.tolist()):
            out[f"mse_{tag}_from_{source}"] = float(sq[gt.source == source].mean())
        out |= {f"{k}_{tag}": v for k, v in decompose(q_hat, gt.q[j], gt.se[j]).items()}
    return out
