"""The straight road: highway-env's ``Road`` / ``RoadNetwork`` behaviour on one straight road of parallel
lanes, only faster (frames: :mod:`tendency.scenarios.highway`)."""
from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, RoadObject

ROAD_START, ROAD_END = "start", "end"  # the single road's nodes in the highway-env network
_SPEED_LIMIT = 40.0  # [m/s] lanes' speed limit: above every desired speed, so IDM never clips them


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


class StraightRoadNetwork(RoadNetwork):
    """One straight road of parallel lanes along +x; lane ``j`` centred at ``y = -j * lane_width``."""

    def __init__(self, n_lanes: int, lane_width: float, x_start: float, x_end: float) -> None:
        super().__init__()
        self.n_lanes, self.lane_width = n_lanes, lane_width
        for j in range(n_lanes):
            y = -j * lane_width
            # Line types only matter for highway-env's own renderer; edges are continuous.
            lines = (LineType.CONTINUOUS_LINE if j == 0 else LineType.STRIPED,
                     LineType.CONTINUOUS_LINE if j == n_lanes - 1 else LineType.NONE)
            self.add_lane(ROAD_START, ROAD_END, StraightLane([x_start, y], [x_end, y], width=lane_width,
                                                             line_types=lines, speed_limit=_SPEED_LIMIT))

    def lane_index(self, j: int) -> LaneIndex:
        return (ROAD_START, ROAD_END, j)

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        # Parallel straight lanes share the longitudinal and heading terms of highway-env's
        # lane distance, so the closest lane is the one with the nearest centre line.
        # (ceil(x - 1/2) rounds ties down, like argmin picking the first of equal distances.)
        j = math.ceil(-float(position[1]) / self.lane_width - 0.5)
        return (ROAD_START, ROAD_END, min(max(j, 0), self.n_lanes - 1))


class StraightRoad(Road):
    """``Road`` on a :class:`StraightRoadNetwork`, with the same results and two speed-ups.

    - ``neighbour_vehicles`` works on plain floats (positions are frozen while vehicles decide).
    - ``step`` skips, with a vectorised bounding-circle test, the pairs ``handle_collisions`` would
      reject by its own circle test anyway.
    """

    def __init__(self, network: StraightRoadNetwork, np_random: np.random.Generator) -> None:
        super().__init__(network=network, np_random=np_random, record_history=False)
        # s -> curvature [1/m] of a curved road (the vehicles' steps follow it, vehicles.follow_curvature);
        # None: straight
        self.curvature_at = None
        self.lane_ends: dict[int, float] = {}  # lane -> s [m] where it ends (the traffic in it merges out)
        self._frozen: list[tuple[RoadObject, float, float]] | None = None

    def _snapshot(self) -> list[tuple[RoadObject, float, float]]:
        return [(o, float(o.position[0]), float(o.position[1]))
                for o in self.vehicles + self.objects if not isinstance(o, Landmark)]

    def act(self) -> None:
        self._frozen = self._snapshot()
        try:
            for vehicle in self.vehicles:
                vehicle.act()
        finally:
            self._frozen = None

    def neighbour_vehicles(self, vehicle: Vehicle, lane_index: LaneIndex | None = None
                           ) -> tuple[RoadObject | None, RoadObject | None]:
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        x0, y_lane = float(lane.start[0]), float(lane.start[1])
        half_width = lane.width / 2.0 + 1.0  # highway-env's on_lane margin of 1 m
        s_min, s_max = -lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH
        s = float(vehicle.position[0]) - x0
        s_front = s_rear = None
        v_front = v_rear = None
        for other, x, y in (self._frozen if self._frozen is not None else self._snapshot()):
            if other is vehicle:
                continue
            s_v = x - x0
            if not (abs(y - y_lane) <= half_width and s_min <= s_v < s_max):
                continue
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front, v_front = s_v, other
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear, v_rear = s_v, other
        return v_front, v_rear

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        vehicles, objects = self.vehicles, self.objects
        n = len(vehicles)
        if n == 0:
            return
        pos = np.array([v.position for v in vehicles])
        reach = np.array([v.diagonal / 2.0 + abs(v.speed) * dt for v in vehicles])
        # handle_collisions rejects a pair when centres are farther apart than the half diagonals plus
        # one vehicle's travel; the symmetric margin below keeps a superset of the pairs it accepts.
        close = np.triu(np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
                        <= reach[:, None] + reach[None, :], 1)
        if objects:
            opos = np.array([o.position for o in objects])
            oreach = np.array([o.diagonal / 2.0 for o in objects])
            close_objects = np.linalg.norm(pos[:, None, :] - opos[None, :, :], axis=-1) <= reach[:, None] + oreach[None, :]
        # Same order as Road.step (impacts are overwritten, so order matters in multi-body contacts).
        for i in np.flatnonzero(close.any(axis=1) | (close_objects.any(axis=1) if objects else False)):
            for j in np.flatnonzero(close[i]):
                vehicles[i].handle_collisions(vehicles[j], dt)
            if objects:
                for j in np.flatnonzero(close_objects[i]):
                    vehicles[i].handle_collisions(objects[j], dt)
