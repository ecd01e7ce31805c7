"""The crossing's road and vehicles: highway-env classes with targeted overrides.

With ``fast=True`` four generic code paths that this two-lane scene does not need are replaced:
lane search for vehicles that cannot change lane (their lane is fixed at spawn), the lateral
controller of cars that stay on a straight lane's centre line, the neighbour search over every
vehicle (each ado car keeps a reference to the car ahead of it in its single-file column), and
all-pairs collision checks (only the ego can collide). With
``fast=False`` highway-env's own code runs; a test checks that both give the same trajectories.
Vehicles, IDM behaviour, kinematics, collision geometry and rendering are highway-env's.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from intersection_adapt.config import SceneConfig
from intersection_adapt.world.gaps import Geometry, gap_at_crossing

EGO_COLOUR = (220, 40, 40)
ADO_COLOURS = ((50, 110, 230), (40, 170, 90), (240, 170, 30), (150, 80, 200), (30, 180, 200))
ADO_LANE = ("ado_in", "ado_out", 0)
EGO_LANE = ("ego_in", "ego_out", 0)


def build_network(scene: SceneConfig) -> RoadNetwork:
    """Two perpendicular one-way lanes crossing at the origin."""
    net = RoadNetwork()
    half_a, half_e = scene.ado_lane_length_m / 2, scene.ego_lane_length_m / 2
    lines = (LineType.CONTINUOUS, LineType.CONTINUOUS)
    w = scene.lane_width_m
    net.add_lane(*ADO_LANE[:2], StraightLane([0, -half_a], [0, half_a], w, lines))
    net.add_lane(*EGO_LANE[:2], StraightLane([-half_e, 0], [half_e, 0], w, lines))
    return net


class EgoVehicle(Vehicle):
    """The ego: no controller; the stop/go action sets its speed directly."""

    def __init__(self, road: CrossingRoad, position, heading: float = 0.0, speed: float = 0.0):
        super().__init__(road, position, heading, speed)
        self.color = EGO_COLOUR

    def on_state_update(self) -> None:
        if not self.road.fast:
            super().on_state_update()


class AdoVehicle(IDMVehicle):
    """An ado car: highway-env's IDM, in single file, never changing lane, blind to the ego."""

    def __init__(self, road: CrossingRoad, position, speed: float, scene: SceneConfig, colour):
        super().__init__(
            road,
            position,
            heading=np.pi / 2,
            speed=speed,
            target_speed=scene.ado_speed_mps,
            enable_lane_change=False,
        )
        # Per-instance IDM parameters (never the class attributes, which every IDM car shares).
        self.DISTANCE_WANTED = scene.idm_distance_wanted_m
        self.TIME_WANTED = scene.idm_time_wanted_s
        self.color = colour
        self.leader: AdoVehicle | None = None  # the car ahead in the column (fast path)
        self.follower: AdoVehicle | None = None

    def on_state_update(self) -> None:
        if not self.road.fast:
            super().on_state_update()

    def steering_control(self, target_lane_index) -> float:
        """Fast path: 0. The car is on the centre line of a straight lane it never leaves, where
        highway-env's lateral controller returns 0 up to rounding (the fidelity test checks
        the trajectories stay equal)."""
        if self.road.fast:
            return 0.0
        return super().steering_control(target_lane_index)


class CrossingRoad(Road):
    """The road, its ado stream (spawned upstream, removed downstream) and the gap log.

    Attributes:
        ego: the ego vehicle (first in ``vehicles``).
        ado: ado cars, most downstream first.
        entry_gap_m: the gap the ego entered, once its front bumper has entered the ado lane.
    """

    def __init__(self, scene: SceneConfig, geometry: Geometry, np_random: np.random.Generator):
        super().__init__(
            network=build_network(scene), vehicles=[], np_random=np_random, record_history=False
        )
        self.scene = scene
        self.geometry = geometry
        self.fast = scene.fast
        self.ego: EgoVehicle | None = None
        self.ado: list[AdoVehicle] = []
        self.entry_gap_m: float | None = None
        self._spawn_y = -scene.ado_lane_length_m / 2 + geometry.car_length_m
        self._despawn_y = scene.ado_lane_length_m / 2 - geometry.car_length_m
        self._next_headway = 0.0
        self._colour_index = 0

    # --- scene set-up -------------------------------------------------------------------------
    def place_ego(self) -> EgoVehicle:
        self.ego = EgoVehicle(self, [self.geometry.ego_start_x_m, 0.0])
        self.vehicles.insert(0, self.ego)
        return self.ego

    def _headway(self) -> float:
        return self.scene.draw_headway(self.np_random)

    def _spawn(self, y: float) -> AdoVehicle:
        colour = ADO_COLOURS[self._colour_index % len(ADO_COLOURS)]
        self._colour_index += 1
        car = AdoVehicle(self, [0.0, y], self.scene.ado_speed_mps, self.scene, colour)
        if self.ado:
            car.leader = self.ado[-1]
            self.ado[-1].follower = car
        self.ado.append(car)
        self.vehicles.append(car)
        return car

    def fill_ado_lane(self) -> None:
        """Populate the whole ado lane, downstream first, with random headways."""
        y = self._despawn_y - self.np_random.uniform(0, self.scene.headway_max_m)
        ys = []
        while y >= self._spawn_y:
            ys.append(y)
            y -= self._headway()
        for y in ys:
            self._spawn(y)
        self._next_headway = self._headway()

    def place_ado(self, ys: list[float], speed_mps: float, next_headway_m: float = np.inf) -> None:
        """Replace the ado cars by cars at ``ys`` (any order) at ``speed_mps``, for hand-built
        scenes; no new car spawns until the last one has advanced ``next_headway_m``."""
        for car in self.ado:
            self.vehicles.remove(car)
        self.ado = []
        for y in sorted(ys, reverse=True):
            car = self._spawn(float(y))
            car.speed = car.target_speed = float(speed_mps)
        self._next_headway = next_headway_m

    def update_traffic(self) -> None:
        """After each simulation frame: log the entry gap, remove and spawn ado cars."""
        ego = self.ego
        if self.entry_gap_m is None and ego.position[0] >= self.geometry.entry_x_m:
            self.entry_gap_m = gap_at_crossing(np.array([c.position[1] for c in self.ado]))
        while self.ado and self.ado[0].position[1] > self._despawn_y:
            gone = self.ado.pop(0)
            self.vehicles.remove(gone)
            if gone.follower is not None:
                gone.follower.leader = None
        last = self.ado[-1].position[1] if self.ado else -np.inf
        if last - self._spawn_y >= self._next_headway:
            self._spawn(self._spawn_y)
            self._next_headway = self._headway()

    # --- overrides ----------------------------------------------------------------------------
    def neighbour_vehicles(self, vehicle, lane_index=None):
        """Front and rear vehicles of an ado car in its column; the ego is never one of them."""
        if self.fast and isinstance(vehicle, AdoVehicle):
            return vehicle.leader, vehicle.follower
        everyone = self.vehicles
        self.vehicles = [v for v in everyone if v is not self.ego]
        try:
            return super().neighbour_vehicles(vehicle, lane_index)
        finally:
            self.vehicles = everyone

    def step(self, dt: float) -> None:
        """Step every vehicle, check collisions, then update the ado stream."""
        if not self.fast:
            super().step(dt)
        else:
            for vehicle in self.vehicles:
                vehicle.step(dt)
            ego = self.ego
            reach = self.geometry.conflict_y_m + 2.0 + ego.speed * dt
            for car in self.ado:
                if abs(car.position[1]) < reach:
                    ego.handle_collisions(car, dt)
        self.update_traffic()

    def ado_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [m], speeds [m/s] and current accelerations [m/s^2] of the ado cars."""
        y = np.array([c.position[1] for c in self.ado])
        v = np.array([c.speed for c in self.ado])
        a = np.array([c.action.get("acceleration", 0.0) for c in self.ado])
        return y, v, a
