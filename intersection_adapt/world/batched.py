"""N crossing scenes advanced together in numpy: the highway-env scene's dynamics, batched.

The highway-env env (``world/env.py``) stays the reference, the registered gymnasium id and the
renderer; this is its twin for training, with every scene's state held as arrays of shape
``(n,)`` (the ego) or ``(n, capacity)`` (the ado car slots). It reproduces, frame by frame and in
highway-env's order of operations:

- the action: the ego's speed is set at the first frame of each policy step;
- ``Road.act``: every ado car's IDM acceleration from the frame's start (highway-env's
  ``IDMVehicle.acceleration`` and ``desired_gap`` with the scene's per-car jam distance and time
  headway; the car ahead in its column is its front vehicle), clipped to +-6 m/s^2;
- ``Vehicle.step``: ``clip_actions`` (a crashed car brakes with ``-speed``), the kinematic update
  with zero steering, a pending collision impact, then the speed update;
- ``handle_collisions`` of the ego with each ado car near it: highway-env's separating-axis test
  on the two rotated rectangles with their displacements, setting ``crashed`` and the impacts
  applied at the next frame;
- ``CrossingRoad.update_traffic``: the entry gap, despawning past the end, spawning upstream with
  the scene's own generator (``np.random.default_rng(seed)``, as gymnasium seeds an env).

The observation, the rule's rewards, the termination flags and ``gap_px`` are computed as
``CrossingEnv`` and ``GapRule`` compute them. ``tests/world/test_batched.py`` plays the same
seeds and actions in both and requires agreement within 1e-9. A frame's dynamics and collision
check run compiled, scene by scene (``world/frame.py``); the traffic, with its generators, and
the observation stay numpy.
"""

from __future__ import annotations

import math

import numpy as np

from intersection_adapt.config import Scenario
from intersection_adapt.world import frame, observation
from intersection_adapt.world.env import GO
from intersection_adapt.world.gaps import Geometry
from intersection_adapt.world.kinematics import (
    NOT_ZERO_EPS,
    _gap_at_crossing,
    _not_zero,
    predict_go_batch,
)
from intersection_adapt.world.observation import EGO_X, EGO_Y, IN_CROSSING, TO_FAR_SIDE

COMFORT_ACC_MAX = 3.0  # [m/s^2]
COMFORT_ACC_MIN = -5.0  # [m/s^2]
ACC_MAX = 6.0  # [m/s^2]
IDM_DELTA = 4.0
LANE_SPEED_LIMIT = 20.0  # StraightLane's default [m/s]
ADO_HEADING = np.pi / 2
OUTCOMES = ("safe", "unsafe", "collision", "frozen", "progress", "waiting")
#: the ``[rewards]`` field each outcome of ``OUTCOMES`` pays
REWARD_OF_OUTCOME = (
    "safe_crossing",
    "unsafe_crossing",
    "collision",
    "frozen",
    "progress_step",
    "no_progress_step",
)


class BatchedCrossing:
    """``n`` independent crossing scenes of one scenario, stepped together.

    Args:
        scenario: the scenario (its scene, rule, rewards, expert and flag thresholds).
        n: number of scenes.
    """

    def __init__(self, scenario: Scenario, n: int):
        scene = scenario.scene
        self.scenario, self.n = scenario, int(n)
        self.g = g = Geometry.from_scene(scene)
        self.dt = 1 / scene.simulation_hz
        self.frames = int(scene.simulation_hz // scene.policy_hz)
        self.spawn_y = -scene.ado_lane_length_m / 2 + g.car_length_m
        self.despawn_y = scene.ado_lane_length_m / 2 - g.car_length_m
        self.lane_start_y = -scene.ado_lane_length_m / 2
        jam = min(scene.idm_distance_wanted_m, scene.headway_min_m)
        self.capacity = math.ceil(scene.ado_lane_length_m / max(jam, 1.0)) + 4
        self.obs_size = observation.size(scenario)
        self.crossing_length = g.crossed_x_m - g.ego_start_x_m
        self.diagonal = math.sqrt(g.car_length_m**2 + g.car_width_m**2)
        self.cos_ado, self.sin_ado = np.cos(ADO_HEADING), np.sin(ADO_HEADING)
        self.consts = self._frame_constants()
        n, c = self.n, self.capacity
        self.rngs = [np.random.default_rng() for _ in range(n)]
        self.y, self.x = np.zeros((n, c)), np.zeros((n, c))
        self.v, self.acc = np.zeros((n, c)), np.zeros((n, c))
        self.alive, self.crashed = np.zeros((n, c), bool), np.zeros((n, c), bool)
        self.impact = np.full((n, c, 2), np.nan)
        self.leader = np.full((n, c), -1)
        self.order = np.zeros((n, c), np.int64)  # spawn counter: highway-env's list order
        self.ego_x, self.ego_y, self.ego_v = np.zeros(n), np.zeros(n), np.zeros(n)
        self.ego_acc, self.ego_crashed = np.zeros(n), np.zeros(n, bool)
        self.ego_impact = np.full((n, 2), np.nan)
        self.entry_gap = np.full(n, np.nan)  # NaN: not logged yet
        self.next_headway = np.zeros(n)
        self.last = np.full(n, -1)  # the most upstream car's slot
        self.spawned = np.zeros(n, np.int64)
        self.time = np.zeros(n)
        self.rejected = np.zeros(n, np.int64)  # acceptable gaps let pass (GapRule's count)
        self.waited = np.zeros(n, np.int64)  # policy steps waited at the line
        self._prediction = None  # predict_go of the current state, once computed

    #: Every attribute holding one row per scene (the rest is shared by all scenes).
    PER_SCENE = (
        "y",
        "x",
        "v",
        "acc",
        "alive",
        "crashed",
        "impact",
        "leader",
        "order",
        "ego_x",
        "ego_y",
        "ego_v",
        "ego_acc",
        "ego_crashed",
        "ego_impact",
        "entry_gap",
        "next_headway",
        "last",
        "spawned",
        "time",
        "rejected",
        "waited",
    )

    def take(self, rows: np.ndarray) -> BatchedCrossing:
        """A simulator of scenes ``rows`` only, in their current state: each scene goes on
        exactly as it would have here (scenes never interact), at the cost of ``len(rows)``."""
        rows = np.asarray(rows, dtype=np.int64)
        new = object.__new__(BatchedCrossing)
        new.__dict__.update(self.__dict__)
        for name in self.PER_SCENE:
            setattr(new, name, getattr(self, name)[rows].copy())
        new.rngs = [self.rngs[int(i)] for i in rows]
        new.n, new._prediction = len(rows), None
        return new

    @classmethod
    def concat(cls, parts: list[BatchedCrossing]) -> BatchedCrossing:
        """One simulator holding the scenes of ``parts`` (of one scenario), in order, each in
        its current state and with its own generator."""
        if not parts:
            raise ValueError("concat needs at least one simulator")
        new = object.__new__(cls)
        new.__dict__.update(parts[0].__dict__)
        for name in cls.PER_SCENE:
            setattr(new, name, np.concatenate([getattr(p, name) for p in parts]))
        new.rngs = [rng for p in parts for rng in p.rngs]
        new.n, new._prediction = sum(p.n for p in parts), None
        return new

    # --- scene set-up -------------------------------------------------------------------------
    def _place(self, i: int, ys: list[float]) -> None:
        """New ado cars at ``ys`` (downstream first) in free slots of scene ``i``, each
        following the one before it (``CrossingRoad._spawn``, once per car)."""
        free = np.flatnonzero(~self.alive[i])
        m = len(ys)
        if m > free.size:
            raise RuntimeError(f"scene {i}: more than {self.capacity} ado cars")
        slots = free[:m]
        leaders = np.concatenate([[self.last[i]], slots[:-1]])
        self._new_cars(i, slots, ys, leaders, self.spawned[i] + np.arange(m))
        self.spawned[i] += m
        self.last[i] = slots[-1]

    def _place_one(self, scenes: np.ndarray, y: float) -> None:
        """``_place(i, [y])`` for every scene ``i`` of ``scenes`` at once: one new car each,
        in its first free slot, following the scene's last car."""
        free = ~self.alive[scenes]
        full = ~free.any(axis=1)
        if full.any():
            raise RuntimeError(f"scene {scenes[full][0]}: more than {self.capacity} ado cars")
        slots = free.argmax(axis=1)
        self._new_cars(scenes, slots, y, self.last[scenes], self.spawned[scenes])
        self.spawned[scenes] += 1
        self.last[scenes] = slots

    def _new_cars(self, rows, slots: np.ndarray, ys, leaders, orders) -> None:
        """A new car's state in slots ``slots`` of scenes ``rows``: alive at ``ys``, at the
        scene's speed, following ``leaders``, in highway-env's list order ``orders``."""
        self.alive[rows, slots], self.crashed[rows, slots] = True, False
        self.y[rows, slots], self.x[rows, slots] = ys, 0.0
        self.v[rows, slots], self.acc[rows, slots] = self.scenario.scene.ado_speed_mps, 0.0
        self.impact[rows, slots] = np.nan
        self.leader[rows, slots], self.order[rows, slots] = leaders, orders

    def _headway(self, i: int) -> float:
        return self.scenario.scene.draw_headway(self.rngs[i])

    def reset_scene(self, i: int, seed: int | None = None) -> None:
        """A new episode in scene ``i`` (re-seeded if ``seed`` is given, as ``env.reset``)."""
        self._prediction = None
        if seed is not None:
            self.rngs[i] = np.random.default_rng(seed)
        self.alive[i] = False
        self.leader[i], self.last[i], self.spawned[i] = -1, -1, 0
        self.ego_x[i], self.ego_v[i], self.ego_acc[i] = self.g.ego_start_x_m, 0.0, 0.0
        self.ego_y[i] = 0.0
        self.ego_crashed[i], self.ego_impact[i] = False, np.nan
        self.entry_gap[i], self.time[i] = np.nan, 0.0
        self.rejected[i], self.waited[i] = 0, 0
        scene = self.scenario.scene
        y = self.despawn_y - self.rngs[i].uniform(0, scene.headway_max_m)
        ys = []
        while y >= self.spawn_y:
            ys.append(y)
            y -= self._headway(i)
        if ys:
            self._place(i, ys)
        self.next_headway[i] = self._headway(i)

    # --- one simulation frame -------------------------------------------------------------------
    def _frame_constants(self) -> np.ndarray:
        """What ``world/frame.py`` reads of the scenario and geometry, each as numpy computes
        it, in the order of its ``C_*`` indices (float64 ``(15,)``; the IDM exponent is
        ``_powered``'s, computed by numpy)."""
        scene, g = self.scenario.scene, self.g
        target = abs(_not_zero(np.asarray(np.clip(scene.ado_speed_mps, 0, LANE_SPEED_LIMIT))))
        ab = -COMFORT_ACC_MAX * COMFORT_ACC_MIN
        values = [ACC_MAX, NOT_ZERO_EPS, self.lane_start_y]
        values += [scene.idm_distance_wanted_m, scene.idm_time_wanted_s, 2 * np.sqrt(ab)]
        values += [target, COMFORT_ACC_MAX, self.cos_ado, self.sin_ado, self.dt, g.conflict_y_m]
        values += [self.diagonal, g.car_length_m / 2, g.car_width_m / 2]
        return np.array(values, dtype=np.float64)

    def _powered(self) -> np.ndarray:
        """``(max(v, 0) / target) ** delta`` of every car, by numpy's ``pow`` (``frame.idm``)."""
        return np.power(np.maximum(self.v, 0) / self.consts[frame.C_TARGET], IDM_DELTA)

    def _idm(self) -> np.ndarray:
        """Every car's IDM acceleration from the frame's start (``IDMVehicle.act``)."""
        return frame.idm(self.y, self.v, self.leader, self._powered(), self.consts)

    def _frame(self, first: bool, speed_cmd: np.ndarray, active: np.ndarray) -> None:
        ado = (self.y, self.x, self.v, self.acc)
        ego = (self.ego_x, self.ego_y, self.ego_v, self.ego_acc, self.ego_crashed, self.ego_impact)
        state = (self.alive, self.crashed, self.impact, self.leader, self.order)
        frame.step_frame(first, speed_cmd, active, ado, *state, ego, self.consts, self._powered())
        self._traffic(active)

    def _traffic(self, active: np.ndarray) -> None:
        """``CrossingRoad.update_traffic``: entry gap, despawn, spawn."""
        log = active & np.isnan(self.entry_gap) & (self.ego_x >= self.g.entry_x_m)
        if log.any():
            self.entry_gap[log] = _gap_at_crossing(self.y[log], self.alive[log])
        gone = self.alive & (self.y > self.despawn_y)
        if gone.any():
            self.alive &= ~gone
            lead = np.where(self.leader >= 0, self.leader, 0)
            lost = (self.leader >= 0) & np.take_along_axis(gone, lead, axis=1)
            self.leader[lost] = -1
            self.last[gone[np.arange(self.n), np.maximum(self.last, 0)] & (self.last >= 0)] = -1
        rows = np.arange(self.n)
        last_y = np.where(self.last >= 0, self.y[rows, np.maximum(self.last, 0)], -np.inf)
        spawn = np.flatnonzero((last_y - self.spawn_y >= self.next_headway) & active)
        if spawn.size:
            self._place_one(spawn, self.spawn_y)
            for i in spawn:
                self.next_headway[i] = self._headway(int(i))

    # --- the env step ---------------------------------------------------------------------------
    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One policy step of every ``active`` scene (default all).

        Returns:
            ``obs`` ``(n, d)`` float32, ``reward`` (the rule's, unscaled) ``(n,)``, ``success``,
            ``crossed``, ``crashed``, ``frozen``, ``terminated``, ``progress`` (bool ``(n,)``),
            ``gap_px`` (NaN until logged), ``outcome`` (indices into ``OUTCOMES``),
            ``rejected_gaps`` (int ``(n,)``, so far) and ``wait_s`` (``(n,)``, so far [s]), as
            ``GapRule`` counts them.
        """
        active = np.ones(self.n, bool) if active is None else np.asarray(active, bool)
        was_waiting = self.waiting()
        window = was_waiting & self.gap_open(self.scenario.rule.gap_px)
        self._prediction = None
        scene = self.scenario.scene
        self.time = np.where(active, self.time + 1 / scene.policy_hz, self.time)
        last_x = self.ego_x.copy()
        go = np.asarray(actions) == GO
        speed_cmd = np.where(go, scene.ego_go_speed_mps, 0.0)
        for f in range(self.frames):
            self._frame(f == 0, speed_cmd, active)
        self._count_gaps(active, was_waiting, window)
        return self._outcome(last_x)

    def _count_gaps(self, active: np.ndarray, was_waiting: np.ndarray, window: np.ndarray) -> None:
        """``GapRule``'s counts after a step: a step that started and ended waiting is waited;
        an acceptable gap open before it and closed after it, the ego still waiting, is
        rejected."""
        waiting = self.waiting()
        still_open = waiting & self.gap_open(self.scenario.rule.gap_px)
        self.waited += active & was_waiting & waiting
        self.rejected += active & window & waiting & ~still_open

    def waiting(self) -> np.ndarray:
        """``CrossingEnv.waiting`` for every scene, ``(n,)`` bool."""
        return self.ego_x <= self.g.ego_start_x_m + 1e-6

    def _outcome(self, last_x: np.ndarray) -> dict[str, np.ndarray]:
        g, scenario = self.g, self.scenario
        crossed = self.ego_x >= g.crossed_x_m
        crashed = self.ego_crashed.copy()
        k = scenario.rule.patience_gaps
        impatient = (self.rejected >= k) if k > 0 else np.zeros(self.n, bool)
        timed_out = self.time >= scenario.scene.max_duration_s - 1e-9
        frozen = (timed_out | impatient) & ~crossed & ~crashed
        progress = self.ego_x > last_x + 1e-9
        gap_px = self.entry_gap * scenario.scene.px_per_m
        rule, r = scenario.rule.gap_px, scenario.rewards
        safe = crossed & ~crashed & (gap_px >= rule)
        outcome = np.select(
            [crashed, crossed & safe, crossed, frozen, progress], [2, 0, 1, 3, 4], default=5
        )
        table = np.array([getattr(r, name) for name in REWARD_OF_OUTCOME])
        return {
            "obs": self.observe(),
            "reward": table[outcome],
            "success": outcome == 0,
            "crossed": crossed,
            "crashed": crashed,
            "frozen": frozen,
            "terminated": crossed | crashed | frozen,
            "progress": progress,
            "gap_px": gap_px,
            "outcome": outcome,
            "rejected_gaps": self.rejected.copy(),
            "wait_s": self.waited / scenario.scene.policy_hz,
        }

    # --- what the ego sees and what the expert does ------------------------------------------
    def in_crossing(self) -> np.ndarray:
        return np.abs(self.ego_x) < self.g.half_lane_m + self.g.car_length_m / 2

    def predict_go(self) -> tuple[np.ndarray, np.ndarray]:
        """``world.gaps.predict_go`` for every scene: (gap the ego would enter [m], fits).

        Computed once per state (the observation and the expert share it)."""
        if self._prediction is None:
            self._prediction = self._predict_go()
        return self._prediction

    def _predict_go(self) -> tuple[np.ndarray, np.ndarray]:
        return predict_go_batch(
            self.ego_x, self.y, self.v, self.acc, self.alive, self.scenario, self.g
        )

    def gap_open(self, gap_px: float, prediction=None) -> np.ndarray:
        gap, fits = prediction or self.predict_go()
        return fits & (gap * self.scenario.scene.px_per_m >= gap_px)

    def expert_actions(self, gap_px: float) -> np.ndarray:
        """``CrossingEnv.expert_action`` for every scene, ``(n,)`` int64."""
        go = ~self.waiting() | self.in_crossing() | self.gap_open(gap_px)
        return go.astype(np.int64) * GO

    def observe(self) -> np.ndarray:
        """``CrossingEnv.features`` for every scene, ``(n, obs_size)`` float32."""
        scene = self.scenario.scene
        k, r = scene.observed_ado, scene.observation_range_m
        out = np.ones((self.n, self.obs_size))
        # the k cars nearest the crossing (in highway-env's list order for ties), ascending y
        key = np.where(self.alive, np.abs(self.y), np.inf)
        rank = np.lexsort((self.order, key), axis=1)[:, :k]
        rows = np.arange(self.n)[:, None]
        near = np.where(np.isfinite(key[rows, rank]), self.y[rows, rank], np.inf)
        near = np.sort(near, axis=1)
        out[:, :k] = np.where(np.isfinite(near), np.clip(near / r, -1.0, 1.0), 1.0)
        out[:, k + EGO_X] = np.clip(self.ego_x / r, -1.0, 1.0)
        out[:, k + EGO_Y] = np.clip(self.ego_y / r, -1.0, 1.0)
        left = np.maximum(0.0, self.g.crossed_x_m - self.ego_x) / self.crossing_length
        out[:, k + TO_FAR_SIDE] = np.minimum(1.0, left)
        out[:, k + IN_CROSSING] = self.in_crossing()
        observation.write_flags(out, self.scenario, self._oracle_flag, self.gap_now_px)
        return observation.standardise(out.astype(np.float32), self.scenario)

    def _oracle_flag(self):
        """``gap -> (n,)`` going now enters a gap of at least gap and fits (one prediction)."""
        prediction = self.predict_go()
        return lambda g: self.gap_open(g, prediction)

    def gap_now_px(self) -> np.ndarray:
        """``CrossingEnv.gap_now_px`` for every scene, ``(n,)`` [px]."""
        return _gap_at_crossing(self.y, self.alive) * self.scenario.scene.px_per_m
