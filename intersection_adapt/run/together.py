"""Runs of one configuration trained together as an ensemble (``agents/ensemble.py``).

``train_together`` takes DQN base-training runs and ``adapt_together`` adaptation runs that
share a scenario, a budget and a regime and differ in seed (and, for adaptations, possibly in
the base checkpoint). Each member's run folder, model and record are exactly those of a single
run (``run/train.finish_base``, ``run/adapt.finish_adaptation``), with the record's
``ensemble`` naming the member's index and its ensemble's seeds. The curve evaluations run
batched across members (``evaluate_members``), on the same fixed episodes a single run uses.

An ensemble is not resumed mid-run: a study reruns an interrupted ensemble whole, and skips
the members whose records are complete.
"""

from __future__ import annotations

import time

import numpy as np
import torch as th

from intersection_adapt.agents.dqn import new_dqn
from intersection_adapt.agents.ensemble import EnsembleDQN, StackedQ
from intersection_adapt.config import Scenario, as_dict
from intersection_adapt.records.curves import CurvePoint
from intersection_adapt.records.summaries import BaseRecord, RunSummary
from intersection_adapt.run.adapt import AdaptRun, finish_adaptation, load_base
from intersection_adapt.run.callbacks import BestNetwork
from intersection_adapt.run.evaluate import EvalResult, play_batched, tally
from intersection_adapt.run.train import TrainRun, curve_seeds, finish_base
from intersection_adapt.run.vecenv import make_vec_env
from intersection_adapt.vocab import BaseKind
from intersection_adapt.world.batched import BatchedCrossing


def evaluate_members(q: StackedQ, scenario: Scenario, seeds: list[int]) -> list[EvalResult]:
    """Each member's greedy policy for one episode per seed, all ``K * len(seeds)`` episodes
    in one ``BatchedCrossing`` (cut down as episodes end): member ``k``'s result equals
    ``evaluate_batched`` of its network alone on ``seeds``."""
    k, e = q.k, len(seeds)

    def act(obs: np.ndarray, sim: BatchedCrossing, active: np.ndarray, rows) -> np.ndarray:
        member = rows // e  # episodes are member-major
        if len(rows) == k * e:
            x = th.from_numpy(obs.reshape(k, e, -1))
            with th.no_grad():
                return q(x).argmax(dim=2).numpy().reshape(-1)
        # the scenes left, padded per member to one (k, b, d) batch
        counts = np.bincount(member, minlength=k)
        slot = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
        x = np.zeros((k, max(int(counts.max()), 1), obs.shape[1]), np.float32)
        x[member, slot] = obs
        with th.no_grad():
            best = q(th.from_numpy(x)).argmax(dim=2).numpy()
        return best[member, slot]

    episodes = play_batched(scenario, list(seeds) * k, act)  # member-major
    return [tally(episodes[m * e : (m + 1) * e]) for m in range(k)]


class EnsembleCurve:
    """Test-while-train for every member (``callbacks.CurveCallback``'s schedule): at the start
    and at the first VecEnv step at or after every ``every_steps`` env steps.

    Attributes:
        points: per member, its curve points.
    """

    def __init__(self, scenario: Scenario, every_steps: int, k: int, keep_best: bool = False):
        self.scenario, self.every_steps = scenario, every_steps
        self.seeds = curve_seeds(scenario)
        self.points: list[list[CurvePoint]] = [[] for _ in range(k)]
        self.best = [BestNetwork() for _ in range(k)] if keep_best else None
        self.start = time.perf_counter()

    def evaluate_now(self, ens: EnsembleDQN) -> None:
        results = evaluate_members(ens.evaluated, self.scenario, self.seeds)
        wall = time.perf_counter() - self.start
        for k, r in enumerate(results):
            episodes = int(ens.episodes[k].sum())
            point = CurvePoint.of(ens.num_timesteps, episodes, wall, r)
            self.points[k].append(point)
            if self.best is not None and self.best[k].is_best(point):
                m = ens.models[k]  # member k's networks now, written into its own modules
                ens.evaluated.write(k, m.q_net)
                ens.target.write(k, m.q_net_target)
                self.best[k].offer(point, m.q_net, m.q_net_target)

    def finish(self, models: list) -> list[int]:
        """After ``ens.sync()``: each member's networks restored to its best point if kept;
        the steps of the point each model's networks come from."""
        if self.best is None:
            return [p[-1].steps for p in self.points]
        for m, best in zip(models, self.best, strict=True):
            best.restore(m)
        return [b.steps for b in self.best]

    def __call__(self, ens: EnsembleDQN) -> bool:
        if ens.num_timesteps - self.points[0][-1].steps >= self.every_steps:
            self.evaluate_now(ens)
        return True

    def learn(self, ens: EnsembleDQN, steps: int) -> float:
        """Evaluate, learn ``steps`` per member, evaluate at the end if due; wall seconds."""
        self.start = time.perf_counter()
        self.evaluate_now(ens)
        ens.learn(steps, callback=self)
        if self.points[0][-1].steps < ens.num_timesteps:
            self.evaluate_now(ens)
        return time.perf_counter() - self.start


def _same(runs, *names: str) -> None:
    for name in names:
        values = {repr(getattr(r, name)) for r in runs}
        if len(values) != 1:
            raise ValueError(f"an ensemble's runs must share {name}: {sorted(values)}")


def _membership(k: int, seeds: list[int]) -> dict[str, object]:
    return {"members": len(seeds), "index": k, "seeds": list(seeds)}


def train_together(runs: list[TrainRun]) -> list[BaseRecord]:
    """DQN base-training runs of one scenario and budget, trained as one ensemble; each
    member's run folder and record as ``train_base`` writes them."""
    if not runs or any(r.base != BaseKind.DQN for r in runs):
        raise ValueError("train_together trains DQN bases (BC bases train one at a time)")
    _same(runs, "scenario", "steps")
    scenario, seeds = runs[0].scenario, [r.seed for r in runs]
    gap = scenario.rule.gap_px
    models = []
    for r in runs:
        model = new_dqn(make_vec_env(scenario), scenario, r.seed, stream="dqn_train")
        model.set_regime(scenario.train.regime, gap, scenario)
        models.append(model)
        r.out.write_json("scenario.json", as_dict(scenario))
    ens = EnsembleDQN(models, scenario, seeds, "dqn_train")
    every, keep = scenario.train.eval_every_steps, scenario.train.keep_best
    curve = EnsembleCurve(scenario, every, len(runs), keep)
    wall = curve.learn(ens, runs[0].steps)
    synced = ens.sync()
    selected = curve.finish(synced)
    return [
        finish_base(r, m, curve.points[k], wall, _membership(k, seeds), selected[k])
        for k, (r, m) in enumerate(zip(runs, synced, strict=True))
    ]


def adapt_together(runs: list[AdaptRun]) -> list[RunSummary]:
    """Adaptation runs of one scenario, base kind, regime and budget, retrained as one
    ensemble; each member's run folder and record as ``run_adaptation`` writes them."""
    if not runs or any(r.resume for r in runs):
        raise ValueError("adapt_together starts runs afresh (an ensemble is rerun whole)")
    _same(runs, "scenario", "base", "regime", "steps")
    scenario, seeds = runs[0].scenario, [r.seed for r in runs]
    gap, regime = scenario.rule.gap_px, runs[0].regime
    models = []
    for r in runs:
        model = load_base(r.base, r.base_path, make_vec_env(scenario), scenario, r.seed)
        model.set_regime(regime, gap, scenario)
        models.append(model)
        r.out.write_json("scenario.json", as_dict(scenario))
        r.out.write("command.txt", r.command + "\n")
    ens = EnsembleDQN(models, scenario, seeds, "adapt")
    curve = EnsembleCurve(scenario, scenario.adapt.eval_every_steps, len(runs))
    wall = curve.learn(ens, runs[0].steps)
    return [
        finish_adaptation(r, m, curve.points[k], regime, wall, _membership(k, seeds))
        for k, (r, m) in enumerate(zip(runs, ens.sync(), strict=True))
    ]
