"""The highway-env adapter: builds and steps a highway-env road, and speaks Frenet numpy arrays.

Everything specific to highway-env lives in this module; :class:`~tendency.scenarios.env.DrivingEnv`
only sees :class:`HighwaySimulator`'s small interface (reset, apply_control or apply_plant_input,
advance, states), so another backend (SUMO, CARLA) can replace it without touching the planner or the
learner.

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
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, Obstacle, RoadObject

from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.control import acceleration_for_speed, plant_steering_for_bicycle

ROAD_START, ROAD_END = "start", "end"  # the single road's nodes in the highway-env network
_SPEED_LIMIT = 40.0  # [m/s] lanes' speed limit: above every desired speed, so IDM never clips them
_CUT_IN_FREE_GAP = 80.0  # [m] bumper gap kept free ahead of the scripted cut-in vehicle at spawn (room to
# shadow an ego that speeds up to ~15 m/s before the cut-in)
_CUT_IN_GAP_GAIN = 0.5  # [1/s] speed correction per metre of gap error while it shadows the ego
_SIDE_CLEARANCE = 1.0  # [m] bumper gap a side lane needs, fore and aft, before traffic merges into it
_JAM_GAP = 5.0  # [m] IDM's bumper-to-bumper jam distance of the traffic (highway-env's 5 m + a car length)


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
    ``vehicle``: each must be ``_SIDE_CLEARANCE`` bumper to bumper ahead or behind (each vehicle's own length)."""
    return all(o is None or abs(float(o.position[0] - vehicle.position[0])) >= (vehicle.LENGTH + o.LENGTH) / 2.0
               + _SIDE_CLEARANCE for o in neighbours)


class TrafficVehicle(IDMVehicle):
    """highway-env IDM (longitudinal) + MOBIL (lane changes) traffic vehicle with a stable id."""

    def __init__(self, road: Road, position: np.ndarray, speed: float, target_speed: float,
                 lane: int, uid: int, length: float, width: float) -> None:
        _sized(self, length, width)
        self.DISTANCE_WANTED = _JAM_GAP + length  # IDM jam distance, centre to centre (highway-env convention)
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
            gap += (ego_vehicle.LENGTH + front_vehicle.LENGTH) / 2.0 - (self.DISTANCE_WANTED - _JAM_GAP)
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

    Before ``cut_in_time`` it keeps ``cut_in_gap`` metres (bumper to bumper) ahead of the ego in its
    own lane (feed-forward of the ego's acceleration plus a gap correction; never closer to its own
    leader than IDM allows). At ``cut_in_time`` it targets the ego's lane with a short lateral time
    constant and from then on drives as IDM at ``speed_ratio`` times its speed at that moment, without
    further lane changes. It never merges into a car: if the target lane is occupied alongside at
    ``cut_in_time`` (e.g. the ego drew level), it holds its speed and cuts in as soon as it is clear.
    """

    def __init__(self, road: Road, position: np.ndarray, speed: float, lane: int, uid: int,
                 length: float, width: float, *, ego: Vehicle, config: ScenarioConfig) -> None:
        super().__init__(road, position, speed, speed, lane, uid, length, width)
        self.enable_lane_change = False
        self.ego = ego
        self.cut_in_time = float(config.cut_in_time_s)
        self.cut_in_gap = config.cut_in_gap_m
        self.speed_ratio = config.cut_in_speed_ratio
        self.lateral_time = config.cut_in_lateral_time_s
        self.fallback_lane = config.ego_start_lane
        self.frequency = config.sim_frequency
        self.substeps = 0
        self.has_cut_in = False

    def _cut_in_lane(self) -> int:
        own, ego_lane = self.lane_index[2], self.ego.lane_index[2]
        return ego_lane if abs(ego_lane - own) == 1 else self.fallback_lane

    def _lane_clear_alongside(self, lane: int) -> bool:
        return _clear_alongside(self, self.road.neighbour_vehicles(self, (ROAD_START, ROAD_END, lane)))

    def _start_cut_in(self) -> None:
        self.target_lane_index = (ROAD_START, ROAD_END, self._cut_in_lane())
        self.target_speed = self.speed_ratio * max(self.speed, 0.0)
        self.KP_LATERAL = 1.0 / self.lateral_time
        self.has_cut_in = True

    def act(self, action: dict | str | None = None) -> None:
        if self.crashed:
            return
        due = self.substeps / self.frequency >= self.cut_in_time - 1e-9
        if due and not self.has_cut_in and self._lane_clear_alongside(self._cut_in_lane()):
            self._start_cut_in()
        if self.has_cut_in:
            super().act()
            return
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        gap = float(self.position[0] - self.ego.position[0]) - (self.LENGTH + self.ego.LENGTH) / 2.0
        v_ref = max(self.ego.speed + _CUT_IN_GAP_GAIN * (gap - self.cut_in_gap), 0.0)
        # Shadow the ego until the cut-in is due; after that hold speed while waiting for a clear lane.
        accel = 0.0 if due else float(self.ego.action["acceleration"]) + self.KP_A * (v_ref - self.speed)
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
# Spawning
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Fixed:
    """A vehicle placed by the scenario (ego, scripted car) that random traffic must fit around."""

    lane: int
    s: float  # [m]
    speed: float  # [m/s]
    free_gap: float  # [m] bumper gap kept free in front of it


def _safe_gap(config: ScenarioConfig, v_follow: float, v_lead: float, follow_length: float | None = None,
              lead_length: float | None = None) -> float:
    """Centre-to-centre spawn gap [m]: ``spawn_gap_factor`` x IDM's desired gap (highway-env IDM params).

    The jam distance is ``5 m`` plus the two vehicles' half lengths (default: ``config.vehicle.length`` each)."""
    default = config.vehicle.length
    half_lengths = ((default if follow_length is None else follow_length)
                    + (default if lead_length is None else lead_length)) / 2.0
    d0 = _JAM_GAP + half_lengths
    ab = -IDMVehicle.COMFORT_ACC_MAX * IDMVehicle.COMFORT_ACC_MIN
    d_star = d0 + v_follow * IDMVehicle.TIME_WANTED + v_follow * (v_follow - v_lead) / (2.0 * math.sqrt(ab))
    return config.spawn_gap_factor * max(d_star, d0)


@dataclass(frozen=True)
class Spawned:
    """One random traffic vehicle to place: lane, centre ``s`` [m], desired (= initial) speed [m/s], box [m]."""

    lane: int
    s: float
    speed: float
    length: float
    width: float


def _fill_interval(rng: np.random.Generator, config: ScenarioConfig, low: float, high: float,
                   speeds: np.ndarray, leader: _Fixed | None, follower: _Fixed | None,
                   sizes: list[tuple[float, float]] | None = None) -> list[tuple[float, float, tuple[float, float]]]:
    """Place vehicles (front to back) in ``[low, high]`` with safe gaps; drops the ones that do not fit.

    The slack beyond the required gaps is spread with a flat Dirichlet, so positions are random yet
    every gap is IDM-safe. ``sizes``: each vehicle's ``(length, width)`` (default: the config's vehicle).
    Fixed vehicles have the config's size. Returns ``(s, speed, size)`` triples.
    """
    speeds = list(speeds)
    geo = config.vehicle
    sizes = list(sizes) if sizes is not None else [(geo.length, geo.width)] * len(speeds)
    length = geo.length
    while speeds:
        lengths = [size[0] for size in sizes]
        gaps = [_safe_gap(config, speeds[0], leader.speed, lengths[0], length) if leader else 0.0]
        gaps += [_safe_gap(config, speeds[i], speeds[i - 1], lengths[i], lengths[i - 1]) for i in range(1, len(speeds))]
        if follower:
            gaps.append(max(_safe_gap(config, follower.speed, speeds[-1], length, lengths[-1]),
                            follower.free_gap + (length + lengths[-1]) / 2.0))
        else:
            gaps.append(0.0)
        slack = (high - low) - sum(gaps)
        if slack >= 0:
            break
        speeds.pop()
        sizes.pop()
    if not speeds:
        return []
    extra = rng.dirichlet(np.ones(len(speeds) + 1)) * slack
    placed, s = [], high
    for i, v in enumerate(speeds):
        s -= gaps[i] + extra[i]
        placed.append((s, float(v), sizes[i]))
    return placed


def spawn_traffic(rng: np.random.Generator, config: ScenarioConfig, fixed: list[_Fixed]) -> list[Spawned]:
    """Random traffic in ``[-traffic_behind_m, traffic_ahead_m]`` around fixed vehicles.

    Desired (and initial) speeds are uniform in ``traffic_speed_range``. Vehicles are shared out to the
    free stretches of all lanes in proportion to their length, then placed with :func:`_fill_interval`.
    With ``n_trucks``, that many of them (a random choice) are long vehicles: length uniform in
    ``truck_length_range``, ``truck_width`` wide, speeds uniform in ``truck_speed_range``.
    """
    n = config.n_traffic
    if n == 0:
        return []
    geo = config.vehicle
    length = geo.length
    window_low, window_high = -config.traffic_behind_m, config.traffic_ahead_m
    intervals: list[tuple[int, float, float, _Fixed | None, _Fixed | None]] = []
    for lane in range(config.n_lanes):
        in_lane = sorted((f for f in fixed if f.lane == lane), key=lambda f: -f.s)
        upper, leader = window_high, None
        for f in in_lane:
            intervals.append((lane, f.s, upper, leader, f))
            upper, leader = f.s, f
        intervals.append((lane, window_low, upper, leader, None))
    # Usable length: minus what a fixed follower keeps free in front of itself.
    usable = np.array([max(hi - lo - (fo.free_gap + length if fo else 0.0), 0.0) for _, lo, hi, _, fo in intervals])
    if usable.sum() <= 0:
        return []
    share = n * usable / usable.sum()
    counts = np.floor(share).astype(int)
    remainder = n - counts.sum()
    if remainder > 0:
        frac = share - counts
        extra = rng.choice(len(intervals), size=remainder, replace=False, p=frac / frac.sum())
        counts[extra] += 1
    lo_v, hi_v = config.traffic_speed_range
    # Which of the n vehicles (in interval order) are trucks; drawn only when there are trucks, so that
    # traffic without them is the same for a seed as before trucks existed.
    trucks = np.zeros(n, dtype=bool)
    if config.n_trucks:
        trucks[rng.choice(n, size=config.n_trucks, replace=False)] = True
    placed: list[Spawned] = []
    first = 0
    for (lane, lo, hi, leader, follower), k in zip(intervals, counts):
        speeds = rng.uniform(lo_v, hi_v, size=int(k))
        sizes = [(length, geo.width)] * int(k)
        if config.n_trucks:
            is_truck = trucks[first:first + int(k)]
            speeds[is_truck] = rng.uniform(*config.truck_speed_range, size=int(is_truck.sum()))
            truck_lengths = iter(rng.uniform(*config.truck_length_range, size=int(is_truck.sum())))
            sizes = [(float(next(truck_lengths)), config.truck_width) if t else size for t, size in zip(is_truck, sizes)]
        first += int(k)
        placed += [Spawned(lane, s, v, *size)
                   for s, v, size in _fill_interval(rng, config, lo, hi, speeds, leader, follower, sizes)]
    return placed


# --------------------------------------------------------------------------------------------------
# The simulator adapter
# --------------------------------------------------------------------------------------------------
class HighwaySimulator:
    """A highway-env world for one :class:`ScenarioConfig`, seen in Frenet coordinates.

    Traffic rows are ordered by id: moving traffic first (spawn order), then static obstacles.
    """

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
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
    def reset(self, rng: np.random.Generator) -> None:
        c = self.config
        self._rng = rng
        # highway-env's own randomness (MOBIL timers are deterministic; lane choice at road ends etc.).
        road_rng = np.random.default_rng(int(rng.integers(2**63 - 1)))
        network = StraightRoadNetwork(c.n_lanes, c.lane_width, self.x_start, self.x_end)
        self.road = road = StraightRoad(network, road_rng)
        length, width = c.vehicle.length, c.vehicle.width
        self.ego = EgoVehicle(road, self._xy(0.0, c.ego_start_lane), c.ego_initial_speed,
                              c.ego_desired_speed, length, width)
        fixed = [_Fixed(c.ego_start_lane, 0.0, c.ego_initial_speed, c.ego_free_gap_m)]
        if c.cut_in_time_s is not None:
            fixed.append(_Fixed(c.cut_in_lane, length + c.cut_in_gap_m, c.ego_initial_speed, _CUT_IN_FREE_GAP))
        if c.lead_gap_m is not None:
            lead_s = length + c.lead_gap_m
            # a cut-out leader keeps its lane free up to the stopped car it will reveal
            ahead = [s_row - lead_s - length for s_row, lanes in c.obstacle_rows
                     if c.ego_start_lane in lanes and s_row > lead_s]
            free_gap = min(ahead) if c.lead_cut_out_gap_m is not None and ahead else c.lead_free_gap_m
            fixed.append(_Fixed(c.ego_start_lane, lead_s, c.lead_speed, free_gap))
        if c.n_traffic:  # random traffic is placed around the stationary obstacles too
            fixed += [_Fixed(lane, s_row, 0.0, 0.0) for s_row, lanes in c.obstacle_rows for lane in lanes]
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

    def apply_control(self, v_command: float, delta_f: float) -> None:
        """Set the ego's plant inputs for the next policy step from the planner's ``[v, delta_f]``."""
        c, ego = self.config, self.ego
        accel = acceleration_for_speed(v_command, ego.speed, c.dt, c.max_accel, c.max_decel)
        # Our heading is highway-env's negated, so is the steering angle.
        steering = -plant_steering_for_bicycle(delta_f, c.vehicle.wheelbase, ego.LENGTH)
        ego.act({"acceleration": accel, "steering": steering})

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        """Set the ego's raw plant inputs for the next policy step (no planner command in between).

        ``accel`` [m/s^2] is clipped to ``[-max_decel, max_accel]`` and, as a brake holds a car at a
        standstill (no reverse gear), to ``>= -speed / dt``; ``steering`` [rad] is the plant's wheel angle
        in our frame (positive = turn left), clipped to the angle with the same yaw rate as the bicycle's
        ``max_steer``, and negated for highway-env. Returns the ``(accel, steering)`` applied, our frame.
        """
        c, ego = self.config, self.ego
        accel = float(np.clip(accel, max(-c.max_decel, -max(ego.speed, 0.0) / c.dt), c.max_accel))
        bound = plant_steering_for_bicycle(c.max_steer, c.vehicle.wheelbase, ego.LENGTH)
        steering = float(np.clip(steering, -bound, bound))
        ego.act({"acceleration": accel, "steering": -steering})
        return accel, steering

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
        """A random ``(lane, s)`` in ``[s_low, s_high]`` where a vehicle at speed ``v`` has IDM-safe gaps.

        For each lane the feasible stretches between its occupants (any vehicle overlapping the lane,
        or changing into it, and obstacles) are computed exactly; one point is drawn uniformly from
        their union.
        """
        c = self.config
        lateral_reach = (c.lane_width + c.vehicle.width) / 2.0  # any overlap with the lane counts
        others = [o for o in self.road.vehicles + self.road.objects if o is not moving]
        stretches: list[tuple[int, float, float]] = []
        for lane in range(c.n_lanes):
            y_lane = -lane * c.lane_width
            occupants = sorted(
                (float(o.position[0]), float(o.speed)) for o in others
                if abs(float(o.position[1]) - y_lane) < lateral_reach
                or getattr(o, "target_lane_index", (None, None, None))[2] == lane)
            # Stretch between consecutive occupants (None = open end), clipped to the slot window.
            bounds = [None, *occupants, None]
            for follow, lead in zip(bounds[:-1], bounds[1:]):
                lo = s_low if follow is None else max(s_low, follow[0] + _safe_gap(c, follow[1], v))
                hi = s_high if lead is None else min(s_high, lead[0] - _safe_gap(c, v, lead[1]))
                if lo <= hi:
                    stretches.append((lane, lo, hi))
        if not stretches:
            return None
        widths = np.array([hi - lo for _, lo, hi in stretches])
        pick = int(self._rng.choice(len(stretches), p=widths / widths.sum())) if widths.sum() > 0 else \
            int(self._rng.integers(len(stretches)))
        lane, lo, hi = stretches[pick]
        return lane, float(self._rng.uniform(lo, hi)) if hi > lo else lo
