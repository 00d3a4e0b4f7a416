"""The highway-env adapter: builds and steps a highway-env road, and speaks Frenet numpy arrays.

Everything specific to highway-env lives in this module; :class:`~tendency.scenarios.env.DrivingEnv`
only sees the :class:`~tendency.scenarios.simulator.Simulator` interface (reset, apply_control or
apply_plant_input, advance, states), which the SUMO and replay backends implement too.

Frames. Our Frenet ``(s, d)`` has ``d`` positive to the left; highway-env's world frame has ``y``
pointing to the right of the driving direction. The mapping is ``x = s``, ``y = -d``,
``heading_he = -heading``. Lane ``j`` (0 = rightmost) is highway-env lane index ``j`` with centre
``y = -j * lane_width``, so highway-env's side lanes (index +-1) are the geometric neighbours and
MOBIL works unchanged.

The road is stepped directly (``road.act(); road.step(1 / f)``); highway-env's ``AbstractEnv`` and its
pandas observation are not used. :class:`StraightRoad` and :class:`StraightRoadNetwork` reproduce
``Road``/``RoadNetwork`` behaviour exactly on one straight road, only faster.
"""
from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, Obstacle, RoadObject

from tendency.scenarios import cut_in
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import act_on_command, act_on_plant_input
from tendency.scenarios.placement import CUT_IN_FREE_GAP, SPAWN_JAM_GAP, FixedVehicle, free_slot, spawn_traffic
from tendency.scenarios.simulator import uniform_lane_map

ROAD_START, ROAD_END = "start", "end"  # the single road's nodes in the highway-env network
_SPEED_LIMIT = 40.0  # [m/s] lanes' speed limit: above every desired speed, so IDM never clips them


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------------------------------
# Road
# --------------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------------
# Vehicles
# --------------------------------------------------------------------------------------------------
def _sized(obj: RoadObject, length: float, width: float) -> None:
    """Give a highway-env object our box size (instance attributes shadow the class constants)."""
    obj.LENGTH, obj.WIDTH = length, width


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
        return super().mobil(lane_index)

    def step(self, dt: float) -> None:
        # highway-env lets a vehicle brake through a standstill into reverse (its minimum speed is -40 m/s): a car
        # stopped closer behind another than IDM wants, or a scripted car shadowing a stopped ego, would then
        # back into whatever is behind it. There is no reverse gear on a highway: braking ends at a standstill.
        self.clip_actions()
        self.action["acceleration"] = max(self.action["acceleration"], -max(self.speed, 0.0) / dt)
        super().step(dt)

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


class StaticObstacle(Obstacle):
    """A stationary, vehicle-sized obstacle (never moves; traffic and the ego must avoid it)."""

    def __init__(self, road: Road, position: np.ndarray, uid: int, length: float, width: float) -> None:
        _sized(self, length, width)
        super().__init__(road, position, heading=0.0, speed=0.0)
        self.uid = uid


# --------------------------------------------------------------------------------------------------
# The simulator adapter
# --------------------------------------------------------------------------------------------------
class HighwaySimulator:
    """A highway-env world for one :class:`ScenarioConfig`, seen in Frenet coordinates.

    Traffic rows are ordered by id: moving traffic first (spawn order), then static obstacles.
    """

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        self.lane_map = uniform_lane_map(config)
        self.x_start = -(config.traffic_behind_m + config.recycle_behind_m + 500.0)
        # Long enough that no vehicle reaches the end within the episode (highway-env would look for a
        # next road): route, traffic window and the farthest anyone can drive at 40 m/s.
        self.x_end = config.route_length + config.recycle_ahead_m + 40.0 * config.duration_s + 500.0
        self.road: StraightRoad | None = None
        self.ego: EgoVehicle | None = None
        self.traffic: list[RoadObject] = []
        self.traffic_ids = np.zeros(0, dtype=int)
        self.traffic_static = np.zeros(0, dtype=bool)
        self.traffic_crashes = 0
        self._rng: np.random.Generator | None = None
        self._substeps = 0
        self._crashed: set[int] = set()

    # --- episode -----------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, options: dict | None = None) -> None:
        """A new episode drawn from ``rng`` (``options`` are not used by this backend)."""
        c = self.config
        self._rng = rng
        # highway-env's own randomness (MOBIL timers are deterministic; lane choice at road ends etc.).
        road_rng = np.random.default_rng(int(rng.integers(2**63 - 1)))
        network = StraightRoadNetwork(c.n_lanes, c.lane_width, self.x_start, self.x_end)
        self.road = road = StraightRoad(network, road_rng)
        length, width = c.vehicle.length, c.vehicle.width
        self.ego = EgoVehicle(road, self._xy(0.0, c.ego_start_lane), c.ego_initial_speed,
                              c.ego_desired_speed, length, width)
        fixed = [FixedVehicle(c.ego_start_lane, 0.0, c.ego_initial_speed, c.ego_free_gap_m)]
        if c.cut_in_time_s is not None:
            fixed.append(FixedVehicle(c.cut_in_lane, length + c.cut_in_gap_m, c.ego_initial_speed, CUT_IN_FREE_GAP))
        if c.lead_gap_m is not None:
            lead_s = length + c.lead_gap_m
            # a cut-out leader keeps its lane free up to the stopped car it will reveal
            ahead = [s_row - lead_s - length for s_row, lanes in c.obstacle_rows
                     if c.ego_start_lane in lanes and s_row > lead_s]
            free_gap = min(ahead) if c.lead_cut_out_gap_m is not None and ahead else c.lead_free_gap_m
            fixed.append(FixedVehicle(c.ego_start_lane, lead_s, c.lead_speed, free_gap))
        if c.n_traffic:  # random traffic is placed around the stationary obstacles too
            fixed += [FixedVehicle(lane, s_row, 0.0, 0.0) for s_row, lanes in c.obstacle_rows for lane in lanes]
        road.vehicles.append(self.ego)
        traffic: list[RoadObject] = []
        uid = 0
        if c.cut_in_time_s is not None:
            cut = fixed[1]
            traffic.append(CutInVehicle(road, self._xy(cut.s, cut.lane), cut.speed, cut.lane, uid,
                                        length, width, ego=self.ego, config=c))
            uid += 1
        if c.lead_gap_m is not None:
            lead = fixed[1]
            traffic.append(ScriptedLeader(road, self._xy(lead.s, lead.lane), lead.speed, lead.lane, uid,
                                          length, width, config=c))
            uid += 1
        for v in spawn_traffic(rng, c, fixed):
            vehicle = TrafficVehicle(road, self._xy(v.s, v.lane), v.speed, v.speed, v.lane, uid, v.length, v.width)
            # Long vehicles keep their lane: highway-env's lane-change steering is tuned for cars, and a 15 m
            # vehicle swings its tail into the next lane.
            vehicle.enable_lane_change = v.length <= c.vehicle.length
            traffic.append(vehicle)
            uid += 1
        road.vehicles.extend(traffic)
        obstacles = []
        for s_row, lanes in c.obstacle_rows:
            shift = rng.uniform(-c.obstacle_jitter_m, c.obstacle_jitter_m) if c.obstacle_jitter_m > 0 else 0.0
            for lane in lanes:
                obstacles.append(StaticObstacle(road, self._xy(s_row + shift, lane), uid, length, width))
                uid += 1
        road.objects.extend(obstacles)
        self.traffic = traffic + obstacles
        self.traffic_ids = np.array([o.uid for o in self.traffic], dtype=int)
        self.traffic_static = np.array([isinstance(o, StaticObstacle) for o in self.traffic], dtype=bool)
        self.traffic_crashes = 0
        self._crashed = set()
        self._substeps = 0

    @property
    def time(self) -> float:
        """[s] simulated since reset."""
        return self._substeps / self.config.sim_frequency

    def cut_in_event(self) -> dict[str, float] | None:
        """When, from which bumper gap and at which closing speed the scripted cut-in started (None: not yet,
        or no cut-in vehicle)."""
        scripted = [v for v in self.traffic if isinstance(v, CutInVehicle)]
        return scripted[0].cut_in_event if scripted else None

    def close(self) -> None:
        """Nothing to release (the road lives in Python)."""

    def apply_control(self, v_command: float, delta_f: float) -> None:
        """Set the ego's plant inputs for the next policy step from the planner's ``[v, delta_f]``."""
        act_on_command(self.config, self.ego, v_command, delta_f)

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        """Set the ego's raw plant inputs for the next policy step (:func:`~tendency.scenarios.ego.act_on_plant_input`);
        returns the ``(accel, steering)`` applied, our frame."""
        return act_on_plant_input(self.config, self.ego, accel, steering)

    def advance(self) -> None:
        """One policy step: ``substeps`` physics steps, then recycling of far-away traffic."""
        c, road = self.config, self.road
        dt = 1.0 / c.sim_frequency
        for _ in range(c.substeps):
            road.act()
            road.step(dt)
            self._substeps += 1
        for o in self.traffic:
            if o.crashed and o.uid not in self._crashed:
                self._crashed.add(o.uid)
                self.traffic_crashes += 1
        if c.recycle:
            self._recycle()

    # --- states ------------------------------------------------------------------------------------
    def ego_state(self) -> np.ndarray:
        """(4,) ego ``[s, d, heading, speed]``."""
        e = self.ego
        return np.array([e.position[0], 0.0 - e.position[1], wrap_angle(-e.heading), e.speed])

    def traffic_states(self) -> np.ndarray:
        """(n, 4) traffic ``[s, d, heading, speed]`` in id order."""
        if not self.traffic:
            return np.zeros((0, 4))
        out = np.empty((len(self.traffic), 4))
        out[:, :2] = [o.position for o in self.traffic]
        out[:, 1] = 0.0 - out[:, 1]  # (0.0 - y avoids printing -0.0)
        out[:, 2] = wrap_angle(-np.array([o.heading for o in self.traffic]))
        out[:, 3] = [o.speed for o in self.traffic]
        return out

    def traffic_sizes(self) -> np.ndarray:
        """(n, 2) traffic ``[length, width]`` [m] in id order (aligned with :meth:`traffic_states`)."""
        if not self.traffic:
            return np.zeros((0, 2))
        return np.array([[o.LENGTH, o.WIDTH] for o in self.traffic], dtype=float)

    # --- internals ---------------------------------------------------------------------------------
    def _xy(self, s: float, lane: int) -> np.ndarray:
        return np.array([s, -lane * self.config.lane_width], dtype=float)

    def _recycle(self) -> None:
        """Move moving traffic that is far behind (or far ahead) to a safe slot ahead of the ego."""
        c, rng = self.config, self._rng
        ego_s = float(self.ego.position[0])
        for veh in self.traffic:
            if isinstance(veh, StaticObstacle):
                continue
            rel = float(veh.position[0]) - ego_s
            if -c.recycle_behind_m <= rel <= c.recycle_ahead_m:
                continue
            v = float(rng.uniform(*c.traffic_speed_range))
            slot = self._free_slot(veh, v, ego_s + c.recycle_slot_m[0], ego_s + c.recycle_slot_m[1])
            if slot is not None:  # else it waits and tries again next step, with a new speed
                lane, s = slot
                veh.respawn(s, -lane * c.lane_width, lane, v)
                self._crashed.discard(veh.uid)

    def _free_slot(self, moving: RoadObject, v: float, s_low: float, s_high: float) -> tuple[int, float] | None:
        """A random ``(lane, s)`` in ``[s_low, s_high]`` where a vehicle at speed ``v`` has IDM-safe gaps
        (:func:`~tendency.scenarios.placement.free_slot`); a lane's occupants are the vehicles overlapping it,
        or changing into it, and obstacles."""
        c = self.config
        lateral_reach = (c.lane_width + c.vehicle.width) / 2.0  # any overlap with the lane counts
        others = [o for o in self.road.vehicles + self.road.objects if o is not moving]
        occupants = []
        for lane in range(c.n_lanes):
            y_lane = -lane * c.lane_width
            occupants.append(sorted(
                (float(o.position[0]), float(o.speed)) for o in others
                if abs(float(o.position[1]) - y_lane) < lateral_reach
                or getattr(o, "target_lane_index", (None, None, None))[2] == lane))
        return free_slot(self._rng, c, occupants, v, s_low, s_high)
