"""The highway-env backend: a :class:`~tendency.scenarios.simulator.Simulator` over the straight road and its
vehicles, in Frenet numpy arrays."""
from __future__ import annotations

import numpy as np
from highway_env.vehicle.objects import RoadObject

from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import act_on_command, act_on_plant_input
from tendency.scenarios.highway.road import StraightRoad, StraightRoadNetwork, wrap_angle
from tendency.scenarios.highway.vehicles import CutInVehicle, EgoVehicle, ScriptedLeader, StaticObstacle, TrafficVehicle
from tendency.scenarios.placement import CUT_IN_FREE_GAP, FixedVehicle, free_slot, lane_end_barriers, spawn_traffic
from tendency.scenarios.simulator import uniform_lane_map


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
        if self.lane_map.curved:  # the road's own coordinates are curvilinear: steps follow its curvature
            road.curvature_at = self.lane_map.curvature_at
        road.lane_ends = dict(c.lane_ends)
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
            fixed += [FixedVehicle(lane, s_end, 0.0, 0.0) for lane, s_end in c.lane_ends]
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
        for lane, s, length, width in lane_end_barriers(c):  # a barrier across the lane where it ends
            obstacles.append(StaticObstacle(road, self._xy(s, lane), uid, length, width))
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
