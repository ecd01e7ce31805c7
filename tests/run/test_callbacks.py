"""The test-while-train callback's schedule."""

from __future__ import annotations

import numpy as np

from intersection_adapt.run.callbacks import CurveCallback
from intersection_adapt.run.evaluate import evaluate, greedy
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import GO, make_env


def test_callback_evaluates_at_start_then_every_k_steps() -> None:
    env, seeds = make_env("smoke"), eval_seeds(1_000_000, 4, 3)
    cb = CurveCallback(lambda m: evaluate(greedy(m), env, seeds), every_steps=250)
    model = _AlwaysGo()
    cb.init_callback(model)
    cb.on_training_start({}, {})
    for t in range(1, 1001):
        model.num_timesteps = t
        cb.on_step()
    assert [p.steps for p in cb.points] == [0, 250, 500, 750, 1000]
    assert all(p.episodes == 3 for p in cb.points)
    # the same fixed episodes each time: an unchanged policy scores the same
    assert len({(p.accuracy, p.unsafe, p.collision) for p in cb.points}) == 1


class _AlwaysGo:
    """The least a callback needs of a model: a step count and a greedy action."""

    num_timesteps = 0
    episodes_started = np.array([3])

    def predict(self, obs, deterministic=True):
        return np.int64(GO), None
