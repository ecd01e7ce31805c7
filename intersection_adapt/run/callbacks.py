"""Test-while-train: the greedy policy's evaluation every K steps while SB3 trains, and the
best network so far (``[train] keep_best``). The curve itself is ``records/curves.py``."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from intersection_adapt.records.curves import CurvePoint
from intersection_adapt.run.evaluate import EvalResult


class BestNetwork:
    """The online and target networks of the curve point with the highest accuracy so far,
    the latest among ties (``[train] keep_best``), as state dicts.

    Attributes:
        steps: that point's env steps (None: nothing offered yet).
    """

    def __init__(self) -> None:
        self.accuracy, self.steps = -1.0, None
        self.q: dict | None = None
        self.target: dict | None = None

    def is_best(self, point: CurvePoint) -> bool:
        """Whether ``point`` is the best so far (a tie with the best counts: the latest wins)."""
        return point.accuracy >= self.accuracy

    def offer(self, point: CurvePoint, q_net, q_net_target) -> None:
        """Keep copies of ``q_net`` and ``q_net_target`` (modules) if ``point`` is the best."""
        if self.is_best(point):
            self.accuracy, self.steps = point.accuracy, point.steps
            self.q = {k: v.detach().clone() for k, v in q_net.state_dict().items()}
            self.target = {k: v.detach().clone() for k, v in q_net_target.state_dict().items()}

    def restore(self, model) -> None:
        """Load the kept networks into ``model`` (an SB3 DQN); its optimizer state, counters
        and replay buffer stay those of the end of training."""
        model.q_net.load_state_dict(self.q)
        model.q_net_target.load_state_dict(self.target)


class CurveCallback(BaseCallback):
    """Evaluate the greedy policy at the start and every ``every_steps`` env steps.

    Args:
        evaluator: ``model -> EvalResult`` on the fixed evaluation episodes
            (``run.evaluate.model_evaluator``).
        every_steps: env steps between evaluations (with ``n`` envs, at the first VecEnv step
            at or after each multiple).
        points: curve points so far (continued on resume).
        wall_offset_s: wall time already spent before this ``learn`` call (resume).
        best: offered the model's networks at every point (``[train] keep_best``).
    """

    def __init__(
        self,
        evaluator: Callable[[object], EvalResult],
        every_steps: int,
        points: list[CurvePoint] | None = None,
        wall_offset_s: float = 0.0,
        best: BestNetwork | None = None,
    ):
        super().__init__()
        self.evaluator = evaluator
        self.every_steps = every_steps
        self.points = list(points or [])
        self.wall_offset_s = wall_offset_s
        self.best = best
        self._start = time.perf_counter()

    def evaluate_now(self) -> CurvePoint:
        result = self.evaluator(self.model)
        episodes = int(np.sum(getattr(self.model, "episodes_started", 0)))
        wall = self.wall_offset_s + time.perf_counter() - self._start
        point = CurvePoint.of(self.model.num_timesteps, episodes, wall, result)
        self.points.append(point)
        if self.best is not None:
            self.best.offer(point, self.model.q_net, self.model.q_net_target)
        return point

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        if not self.points:
            self.evaluate_now()

    def _on_step(self) -> bool:
        last = self.points[-1].steps if self.points else 0
        if self.model.num_timesteps - last >= self.every_steps:
            self.evaluate_now()
        return True
