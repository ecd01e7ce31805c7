"""Training envs for SB3: the batched crossing as a ``VecEnv``, or highway-env's env in a
``DummyVecEnv``; one factory picks by the scenario's ``[sim]`` table.

``BatchedVecEnv`` behaves as SB3's ``DummyVecEnv`` of ``Monitor``-wrapped crossing envs: the
same spaces, rewards (scaled by ``rewards.scale``), ``info`` keys (``crossed``, ``crashed``,
``frozen``, ``gap_px``, ``progress``, ``in_crossing``, ``is_success``, ``outcome``,
``reward_unscaled``, ``episode`` at an episode's end), auto-reset with
``terminal_observation``, and ``seed(s)`` giving env ``i`` the seed ``s + i`` at the next
reset. ``env_method("expert_action", G)`` answers for every scene in one vectorised call.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from intersection_adapt.config import Scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.vocab import Backend
from intersection_adapt.world import observation
from intersection_adapt.world.batched import OUTCOMES, BatchedCrossing
from intersection_adapt.world.env import make_env


class BatchedVecEnv(VecEnv):
    """``n`` crossing scenes of ``scenario`` as one SB3 ``VecEnv`` (numpy, no highway-env)."""

    def __init__(self, scenario: Scenario, n: int):
        self.sim = BatchedCrossing(scenario, n)
        self.scenario = scenario
        super().__init__(n, *self.spaces_of(scenario))
        self._seeds: list[int | None] = [None] * n
        self._actions = np.zeros(n, dtype=np.int64)
        self._returns = np.zeros(n)
        self._lengths = np.zeros(n, dtype=np.int64)
        self.render_mode = None

    @staticmethod
    def spaces_of(scenario: Scenario) -> tuple[spaces.Box, spaces.Discrete]:
        """The crossing's observation and action spaces (as ``CrossingEnv`` defines them)."""
        low, high = observation.bounds(scenario)
        box = spaces.Box(low=low, high=high, shape=(observation.size(scenario),), dtype=np.float32)
        return box, spaces.Discrete(2)

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Every scene mid-episode as data (what a resumable snapshot stores): the arrays of
        ``BatchedCrossing.PER_SCENE`` and the episode tallies, and as JSON the generators'
        states and the seeds pending for the next resets."""
        arrays = {name: getattr(owner, attr) for name, owner, attr in self._state_arrays()}
        rngs = [r.bit_generator.state for r in self.sim.rngs]
        return arrays, {"n": self.num_envs, "rngs": rngs, "seeds": list(self._seeds)}

    @classmethod
    def from_state(
        cls, scenario: Scenario, arrays: dict[str, np.ndarray], meta: dict[str, Any]
    ) -> BatchedVecEnv:
        """The env ``state`` described, on ``scenario``; it goes on exactly as the saved one.

        Raises:
            UsageError: the arrays do not fit the scenario's scenes (shape or type).
        """
        venv = cls(scenario, int(meta["n"]))
        for name, owner, attr in venv._state_arrays():
            want, got = getattr(owner, attr), arrays.get(name)
            if got is None or got.shape != want.shape or got.dtype != want.dtype:
                raise UsageError(f"the snapshot's env {name} does not fit the scenario's scenes")
            setattr(owner, attr, got.copy())
        for rng, saved in zip(venv.sim.rngs, meta["rngs"], strict=True):
            rng.bit_generator.state = saved
        venv._seeds = list(meta["seeds"])
        return venv

    def _state_arrays(self) -> list[tuple[str, Any, str]]:
        """(name in a snapshot, owner, attribute) of every array ``state`` stores."""
        scenes = [(f"sim.{k}", self.sim, k) for k in BatchedCrossing.PER_SCENE]
        tallies = [(name, self, f"_{name}") for name in ("actions", "returns", "lengths")]
        return scenes + tallies

    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            self.sim.reset_scene(i, self._seeds[i])
        self._seeds = [None] * self.num_envs
        self._returns[:], self._lengths[:] = 0.0, 0
        return self.sim.observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self):
        out = self.sim.step(self._actions)
        scale = self.scenario.rewards.scale
        rewards = (out["reward"] * scale).astype(np.float32)
        self._returns += rewards
        self._lengths += 1
        dones = out["terminated"].copy()
        in_crossing = self.sim.in_crossing()
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            gap = out["gap_px"][i]
            info = {
                "crossed": bool(out["crossed"][i]),
                "crashed": bool(out["crashed"][i]),
                "frozen": bool(out["frozen"][i]),
                "gap_px": None if np.isnan(gap) else float(gap),
                "progress": bool(out["progress"][i]),
                "in_crossing": bool(in_crossing[i]),
                "is_success": bool(out["success"][i]),
                "outcome": OUTCOMES[out["outcome"][i]],
                "reward_unscaled": float(out["reward"][i]),
                "TimeLimit.truncated": False,
            }
            if dones[i]:
                info["terminal_observation"] = out["obs"][i]
                info["episode"] = {"r": float(self._returns[i]), "l": int(self._lengths[i])}
                self._returns[i], self._lengths[i] = 0.0, 0
                self.sim.reset_scene(i, self._seeds[i])
                self._seeds[i] = None
            infos.append(info)
        obs = self.sim.observe() if dones.any() else out["obs"]
        return obs, rewards, dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            return [None] * self.num_envs
        self._seeds = [seed + i for i in range(self.num_envs)]
        return list(self._seeds)

    def close(self) -> None:
        return None

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        if method_name != "expert_action":
            raise AttributeError(f"BatchedVecEnv has no env method {method_name!r}")
        actions = self.sim.expert_actions(*args, **kwargs)
        return [int(actions[i]) for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._get_indices(indices)]
        raise AttributeError(f"BatchedVecEnv has no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"BatchedVecEnv cannot set {attr_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def n_envs(scenario: Scenario) -> int:
    """Transitions per VecEnv step on the scenario's simulator: ``sim.n_envs`` batched, else 1."""
    return scenario.sim.n_envs if scenario.sim.backend == Backend.BATCHED else 1


def make_vec_env(scenario: Scenario):
    """The training env: a ``BatchedVecEnv`` of ``sim.n_envs`` scenes, or (``sim.backend =
    "highway"``) one highway-env crossing, which SB3 wraps in ``Monitor`` and ``DummyVecEnv``
    exactly as before the batched simulator existed (the reference path)."""
    if scenario.sim.backend == Backend.HIGHWAY:
        return make_env(scenario)
    return BatchedVecEnv(scenario, scenario.sim.n_envs)
