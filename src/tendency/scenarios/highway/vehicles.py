"""The vehicles on the highway-env road: IDM/MOBIL traffic, the scripted cut-in and braking leaders, the ego
(driven by the planner's commands or raw plant inputs) and static obstacles."""
from __future__ import annotations

import numpy as np
from highway_env.road.road import LaneIndex, Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle, RoadObject

from tendency.scenarios import cut_in
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import curve_step
from tendency.scenarios.highway.road import ROAD_END, ROAD_START
from tendency.scenarios.placement import SPAWN_JAM_GAP


def _sized(obj: RoadObject, length: float, width: float) -> None:
    """Give a highway-env object our box size (instance attributes shadow the class constants)."""
    obj.LENGTH, obj.WIDTH = length, width


LANE_END_MERGE_M = 300.0  # [m] traffic in a lane that ends takes any safe gap out of it from this far before its end
LANE_CHANGE_ROOM_S, LANE_CHANGE_ROOM_M = 3.0, 20.0  # ... up to where a change still fits: 3 s at its speed, >= 20 m


def follow_curvature(vehicle: RoadObject, x_before: float, y_before: float, *, turn: bool) -> None:
    """:func:`~tendency.scenarios.ego.curve_step` with the curvature of ``vehicle``'s road (none: straight)."""
    curvature_at = getattr(vehicle.road, "curvature_at", None)
    if curvature_at is not None:
        curve_step(vehicle, x_before, y_before, curvature_at(x_before), turn=turn)


def _clear_alongside(vehicle: RoadObject, neighbours) -> bool:
    """Whether none of ``neighbours`` (a side lane's nearest front and rear, None where absent) is alongside
    ``vehicle`` (:func:`tendency.scenarios.cut_in.lane_clear_alongside`, each vehicle's own length)."""
    others = [(float(o.position[0]), float(o.LENGTH)) for o in neighbours if o is not None]
    return cut_in.lane_clear_alongside(float(vehicle.position[0]), float(vehicle.LENGTH), others)


class TrafficVehicle(IDMVehicle):
    """highway-env IDM (longitudinal) + MOBIL (lane changes) traffic vehicle with a stable id."""

    def __init__(self, road: Road, position: np.ndarray, speed: float, target_speed: float,
                 lane: int, uid: int, length: float, width: float) -> None:
        _sized(self, length, width)
        self.DISTANCE_WANTED = SPAWN_JAM_GAP + length  # IDM jam distance, centre to centre (highway-env convention)
        super().__init__(road, position, heading=0.0, speed=speed,
                         target_lane_index=(ROAD_START, ROAD_END, lane), target_speed=target_speed)
        self.uid = uid

    def desired_gap(self, ego_vehicle: Vehicle, front_vehicle: Vehicle | None = None, projected: bool = True) -> float:
        """highway-env's IDM desired gap (centre to centre), its jam distance taken from both vehicles' lengths.

        highway-env's jam distance ``5 m + length`` is centre to centre for two vehicles of this vehicle's length;
        behind a truck a car would then drive into it. Here it is ``5 m`` plus the two half lengths, the same
        number (and the same float) when every vehicle has the default size.
        """
        gap = super().desired_gap(ego_vehicle, front_vehicle, projected)
        if front_vehicle is not None:
            gap += (ego_vehicle.LENGTH + front_vehicle.LENGTH) / 2.0 - (self.DISTANCE_WANTED - SPAWN_JAM_GAP)
        return gap

    def mobil(self, lane_index: LaneIndex) -> bool:
        """highway-env's MOBIL, refusing a lane change into a side lane occupied alongside.

        MOBIL compares IDM accelerations; when the current leader is (almost) touching, e.g. an ego
        that drives through traffic with ``end_on_collision=False``, the current lane looks so bad
        that a change into a neighbour just alongside "wins". A real driver never merges into a car.
        """
        preceding, following = self.road.neighbour_vehicles(self, lane_index)
        if not _clear_alongside(self, (preceding, following)):
            return False
        leaving = self._leaving_lane_that_ends(lane_index)
        if leaving == "too late":
            return False
        if leaving == "merge":
            # out of a lane that ends ahead: any change that is safe for the new follower and for itself, as
            # highway-env's MOBIL does for a vehicle whose route needs the lane (no acceleration advantage asked)
            limit = -self.LANE_CHANGE_MAX_BRAKING_IMPOSED
            return (self.acceleration(ego_vehicle=following, front_vehicle=self) >= limit
                    and self.acceleration(ego_vehicle=self, front_vehicle=preceding) >= limit)
        return super().mobil(lane_index)

    def _leaving_lane_that_ends(self, lane_index: LaneIndex) -> str | None:
        """For a change from this vehicle's lane, if it ends ahead, into ``lane_index``, if it does not:
        ``"merge"`` within ``LANE_END_MERGE_M`` of the end and while the change still fits before it
        (``LANE_CHANGE_ROOM_S`` at its speed, at least ``LANE_CHANGE_ROOM_M``); ``"too late"`` closer than that:
        a change begun there could stop half-way, across both lanes, behind the lane's end; None otherwise."""
        ends = getattr(self.road, "lane_ends", None)
        if not ends:
            return None
        end = ends.get(self.lane_index[2])
        if end is None or lane_index[2] in ends:
            return None
        left = end - float(self.position[0])
        if left < 0.0 or left > LANE_END_MERGE_M:
            return None
        return "merge" if left >= max(LANE_CHANGE_ROOM_M, LANE_CHANGE_ROOM_S * float(self.speed)) else "too late"

    def step(self, dt: float) -> None:
        # highway-env lets a vehicle brake through a standstill into reverse (its minimum speed is -40 m/s): a car
        # stopped closer behind another than IDM wants, or a scripted car shadowing a stopped ego, would then
        # back into whatever is behind it. There is no reverse gear on a highway: braking ends at a standstill.
        self.clip_actions()
        self.action["acceleration"] = max(self.action["acceleration"], -max(self.speed, 0.0) / dt)
        x, y = float(self.position[0]), float(self.position[1])
        super().step(dt)
        follow_curvature(self, x, y, turn=False)

    def respawn(self, x: float, y: float, lane: int, speed: float) -> None:
        """Move to a new place and start afresh there (recycling), keeping the id."""
        self.position = np.array([x, y], dtype=float)
        self.heading = 0.0
        self.speed = self.target_speed = float(speed)
        self.target_lane_index = (ROAD_START, ROAD_END, lane)
        self.action = {"steering": 0.0, "acceleration": 0.0}
        self.crashed, self.impact = False, None
        self.on_state_update()


class CutInVehicle(TrafficVehicle):
    """A scripted vehicle that shadows the ego in the next lane, then cuts in sharply at a set time.

    Its decisions (when, into which lane, whether the lane is clear, the speed after) are the backend-free
    ones of :mod:`tendency.scenarios.cut_in`; the shadowing law and the lateral motion are highway-env's.
    Before ``cut_in_time`` it keeps ``cut_in_gap`` metres (bumper to bumper) ahead of the ego in its
    own lane (feed-forward of the ego's acceleration plus a gap correction; never closer to its own
    leader than IDM allows). At ``cut_in_time`` it targets the ego's lane with a short lateral time
    constant and from then on drives as IDM at ``cut_in_speed_ratio`` times its speed at that moment, without
    further lane changes. It never merges into a car: if the target lane is occupied alongside at
    ``cut_in_time`` (e.g. the ego drew level), it holds its speed and cuts in as soon as it is clear.
    """

    def __init__(self, road: Road, position: np.ndarray, speed: float, lane: int, uid: int,
                 length: float, width: float, *, ego: Vehicle, config: ScenarioConfig) -> None:
        super().__init__(road, position, speed, speed, lane, uid, length, width)
        self.enable_lane_change = False
        self.ego = ego
        self.config = config
        self.lateral_time = config.cut_in_lateral_time_s
        self.frequency = config.sim_frequency
        self.substeps = 0
        self.has_cut_in = False
        self.cut_in_event: dict[str, float] | None = None  # when, from which gap and closing speed it cut in

    def _cut_in_lane(self) -> int:
        return cut_in.cut_in_lane(self.lane_index[2], self.ego.lane_index[2], self.config)

    def _lane_clear_alongside(self, lane: int) -> bool:
        return _clear_alongside(self, self.road.neighbour_vehicles(self, (ROAD_START, ROAD_END, lane)))

    def _start_cut_in(self, gap: float) -> None:
        self.target_lane_index = (ROAD_START, ROAD_END, self._cut_in_lane())
        self.target_speed = cut_in.settled_speed(self.speed, self.config)
        self.KP_LATERAL = 1.0 / self.lateral_time
        self.has_cut_in = True
        self.cut_in_event = {"time_s": self.substeps / self.frequency, "gap_m": gap,
                             "closing_speed_mps": float(self.ego.speed - self.speed)}

    def act(self, action: dict | str | None = None) -> None:
        if self.crashed:
            return
        gap = float(self.position[0] - self.ego.position[0]) - (self.LENGTH + self.ego.LENGTH) / 2.0
        in_position = cut_in.may_start(self.substeps / self.frequency, gap, self.speed, self.ego.speed, self.config)
        if in_position and not self.has_cut_in and self._lane_clear_alongside(self._cut_in_lane()):
            self._start_cut_in(gap)
        if self.has_cut_in:
            super().act()
            return
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        v_ref = cut_in.shadow_speed(self.ego.speed, gap, self.config)
        # Shadow the ego until the cut-in is due and it is in position; in position, hold speed while waiting
        # for a clear lane.
        accel = 0.0 if in_position else float(self.ego.action["acceleration"]) + self.KP_A * (v_ref - self.speed)
        front, _ = self.road.neighbour_vehicles(self, self.lane_index)
        if front is not None:
            # IDM's interaction term only (no desired-speed cap: it is matching the ego's speed).
            gap_ratio = self.desired_gap(self, front) / max(self.lane_distance_to(front), 1e-2)
            accel = min(accel, self.COMFORT_ACC_MAX * (1.0 - gap_ratio**2))
        Vehicle.act(self, {"steering": steering, "acceleration": float(np.clip(accel, -self.ACC_MAX, self.ACC_MAX))})

    def step(self, dt: float) -> None:
        self.substeps += 1
        super().step(dt)

    def respawn(self, x: float, y: float, lane: int, speed: float) -> None:
        # Once recycled it is ordinary traffic.
        super().respawn(x, y, lane, speed)
        self.has_cut_in, self.enable_lane_change = True, True
        self.__dict__.pop("KP_LATERAL", None)


class ScriptedLeader(TrafficVehicle):
    """The ego's leader in the stress suite: holds ``lead_speed`` in the ego's lane, then has its event.

    - hard brake (``lead_brake_time_s``): from that time on it decelerates at exactly ``lead_brake_decel`` down
      to a standstill and stays there;
    - cut-out (``lead_cut_out_gap_m``): it drives on at its speed toward a stopped car in its lane (it does not
      brake for it) and, when its bumper gap to that car falls to ``lead_cut_out_gap_m``, changes into a side
      lane that is clear alongside (left first) with a short lateral time constant, revealing the stopped car.
      If neither side lane is clear it stays and IDM brakes it for the stopped car.

    Before its event it follows a slower moving car ahead as IDM would (never faster than IDM allows), so it
    never drives into traffic.
    """

    def __init__(self, road: Road, position: np.ndarray, speed: float, lane: int, uid: int,
                 length: float, width: float, *, config: ScenarioConfig) -> None:
        super().__init__(road, position, speed, speed, lane, uid, length, width)
        self.enable_lane_change = False
        self.brake_time = config.lead_brake_time_s
        self.brake_decel = float(config.lead_brake_decel)
        self.cut_out_gap = config.lead_cut_out_gap_m
        self.lateral_time = float(config.lead_cut_out_lateral_time_s)
        self.frequency = config.sim_frequency
        self.substeps = 0
        self.braking = False
        self.has_cut_out = False

    def _gap_to_stopped_car(self) -> float | None:
        """[m] bumper gap to the nearest stationary obstacle ahead in its own lane, None without one."""
        y_lane = float(self.lane.start[1])
        gaps = [float(o.position[0] - self.position[0]) - (o.LENGTH + self.LENGTH) / 2.0
                for o in self.road.objects if isinstance(o, StaticObstacle)
                and abs(float(o.position[1]) - y_lane) < self.lane.width / 2.0 and o.position[0] > self.position[0]]
        return min(gaps) if gaps else None

    def _clear_side_lane(self) -> int | None:
        """A side lane (left first) it may change into: nobody alongside, and the car behind in that lane (the ego
        included) would not have to brake harder than MOBIL's safety limit for it (highway-env's 2 m/s^2); it
        reveals the stopped car, it does not cut in front of a faster car."""
        own = self.lane_index[2]
        for lane in (own + 1, own - 1):  # lane ids grow to the left
            if not 0 <= lane < self.road.network.n_lanes:
                continue
            front, rear = self.road.neighbour_vehicles(self, (ROAD_START, ROAD_END, lane))
            if not _clear_alongside(self, (front, rear)):
                continue
            if rear is None or self.acceleration(ego_vehicle=rear, front_vehicle=self) >= -self.LANE_CHANGE_MAX_BRAKING_IMPOSED:
                return lane
        return None

    def act(self, action: dict | str | None = None) -> None:
        if self.crashed:
            return
        if self.brake_time is not None and self.substeps / self.frequency >= self.brake_time - 1e-9:
            self.braking = True
        if self.cut_out_gap is not None and not self.has_cut_out and not self.braking:
            gap = self._gap_to_stopped_car()
            if gap is not None and gap <= self.cut_out_gap:
                lane = self._clear_side_lane()
                if lane is not None:
                    self.target_lane_index = (ROAD_START, ROAD_END, lane)
                    self.KP_LATERAL = 1.0 / self.lateral_time
                    self.has_cut_out = True
                else:
                    self.cut_out_gap = None  # boxed in: from now on it is IDM and stops for the car
        if self.has_cut_out or (self.cut_out_gap is None and self.brake_time is None):
            super().act()
            return
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        if self.braking:
            # exactly the set deceleration, and no further than a standstill within this substep
            accel = -min(self.brake_decel, max(self.speed, 0.0) * self.frequency)
        else:
            accel = self.KP_A * (self.target_speed - self.speed)
            front, _ = self.road.neighbour_vehicles(self, self.lane_index)
            if front is not None and not isinstance(front, StaticObstacle):
                accel = min(accel, self.acceleration(self, front))
        Vehicle.act(self, {"steering": steering, "acceleration": float(accel)})

    def step(self, dt: float) -> None:
        self.substeps += 1
        super().step(dt)


class EgoVehicle(Vehicle):
    """The ego: highway-env's kinematic bicycle with slip, driven by converted ``[v, delta_f]`` commands.

    It is not ``collidable`` for highway-env: the env detects the ego's collisions itself with exact
    geometry and highway-env's predictive impact handling must not push the ego around. Traffic still
    sees it (IDM and MOBIL use ``road.vehicles``) and MOBIL assumes it wants ``target_speed``.
    """

    def __init__(self, road: Road, position: np.ndarray, speed: float, desired_speed: float,
                 length: float, width: float) -> None:
        _sized(self, length, width)
        super().__init__(road, position, heading=0.0, speed=speed)
        self.collidable = False
        self.target_speed = desired_speed

    def step(self, dt: float) -> None:
        x, y = float(self.position[0]), float(self.position[1])
        super().step(dt)
        follow_curvature(self, x, y, turn=True)


class StaticObstacle(Obstacle):
    """A stationary obstacle (never moves; traffic and the ego must avoid it): a vehicle-sized one, or the barrier
    across a lane where it ends."""

    def __init__(self, road: Road, position: np.ndarray, uid: int, length: float, width: float) -> None:
        _sized(self, length, width)
        super().__init__(road, position, heading=0.0, speed=0.0)
        self.uid = uid
