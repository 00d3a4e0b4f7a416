"""CommonRoad's reactive planner as an agent: a peer planner driven through the same evaluation as ours.

The planner is ``commonroad-reactive-planner`` (TUM's sampling-based Frenet planner, after Werling et al.: quartic
and quintic polynomials in a curvilinear frame along a reference path, checked for kinematic feasibility and
collisions, the cheapest valid one taken), an optional dependency: ``pip install tendency[peers]``. It is
imported when the agent is built; without it the agent is refused with one line naming the extra.

What the planner sees each planning cycle is what our agents see, the :class:`~tendency.perception.scene.Scene`:

- **Road**: the scene's lane map as a CommonRoad lanelet network of straight parallel lanes (``x = s``, ``y = d``),
  the road our env judges collisions and road departures on; its edges are the planner's road boundary.
- **Reference path**: the centre line of one lane: the lane the ego starts the episode in, or a given lane (an
  interactive scenario's goal lane, as the MPC baseline's).
- **Traffic**: every vehicle of the scene whose path over the horizon can meet the ego's, predicted at constant
  velocity (as our planner predicts them), as boxes of its own size at each of the planner's time steps.
- **Ego**: its pose and speed, its acceleration since the last step, and the front-wheel angle of its last
  command; the desired speed is the scenario's (the speed our planners are given).

Settings: the planner's published defaults (``ReactivePlannerConfiguration()`` of the release: 6 s horizon at
0.1 s, replanning every 3 steps, 4 sampling levels, lateral samples within 3 m of the reference, its default cost
function), except what describes our vehicle (its length, width, wheelbase with the centre midway between the
axles, the plant's braking limit as ``a_max``, the steering bound) and, in the debug section, no worker processes
for the kinematic checks (the run's episodes are the parallel work; one process keeps the choice reproducible)
and warnings only.

Driving: as the planner's example loop, a new trajectory every ``replanning_frequency`` steps, from the ego's
measured state; in between the agent follows the trajectory it has: the command of step ``k`` is the planned speed
at ``k + 1`` and the front-wheel angle of the planned yaw rate. Where the planner finds no feasible trajectory
(or fails in any other way) the agent brakes in its lane toward the lane centre, our planner's emergency plan,
and plans again at the next step; such a step is recorded as rung ``EMERGENCY`` (the run's ``fallbacks``), the
failed cycle as a failure.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from tendency.agents.base import Decision
from tendency.errors import ConfigError
from tendency.names import REACTIVE_PLANNER
from tendency.perception.scene import D, HEADING, S, SPEED, LaneMap, Scene
from tendency.planning.config import PlannerConfig
from tendency.planning.emergency import emergency_plan
from tendency.planning.results import PlanResult, Rung
from tendency.prediction.motion import constant_velocity_lateral

EXTRA = "tendency[peers]"
ROAD_BEHIND_M = 200.0  # [m] the road the planner sees starts this far behind the ego's first position (or s = 0)
ROAD_AHEAD_M = 400.0  # [m] ... and ends this far past the route's end (the reference path must outrun the horizon)
VERTEX_SPACING_M = 5.0  # [m] between the vertices of the lanelets' bounds and of the reference path
REACH_MARGIN_M = 30.0  # [m] beyond the ego's reach over the horizon, traffic still goes to the collision checker
REACH_SPEED_MARGIN = 10.0  # [m/s] above the ego's speed, the fastest end speed its samples can reach (5 m/s + room)
STEER_FROM_YAW_MIN_SPEED = 1.0  # [m/s] below this the planned steering angle is commanded, not the one of its yaw rate


def load_library() -> SimpleNamespace:
    """The planner's modules (and commonroad-io's and the drivability checker's it needs); one line naming the
    extra where they are not installed."""
    try:  # the planner first: where it is missing, the line names it
        from commonroad_rp.reactive_planner import ReactivePlanner
        from commonroad_rp.state import ReactivePlannerState
        from commonroad_rp.utility.config import ReactivePlannerConfiguration
        from commonroad_rp.utility.utils_coordinate_system import CoordinateSystem

        from commonroad.common.util import Interval
        from commonroad.planning.goal import GoalRegion
        from commonroad.planning.planning_problem import PlanningProblem
        from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
        from commonroad.scenario.scenario import Scenario, ScenarioID
        from commonroad.scenario.state import CustomState, InitialState
        from commonroad_clcs.config import CLCSParams
        from commonroad_dc import pycrcc
        from commonroad_dc.boundary.boundary import create_road_boundary_obstacle
    except ImportError as exc:
        raise ConfigError(f"--agent {REACTIVE_PLANNER}: needs commonroad-reactive-planner (cannot import "
                          f"{exc.name or exc}); install {EXTRA}") from None
    return SimpleNamespace(
        Interval=Interval, GoalRegion=GoalRegion, PlanningProblem=PlanningProblem, Lanelet=Lanelet,
        LaneletNetwork=LaneletNetwork, Scenario=Scenario, ScenarioID=ScenarioID, CustomState=CustomState,
        InitialState=InitialState, CLCSParams=CLCSParams, pycrcc=pycrcc,
        create_road_boundary_obstacle=create_road_boundary_obstacle, ReactivePlanner=ReactivePlanner,
        ReactivePlannerState=ReactivePlannerState, ReactivePlannerConfiguration=ReactivePlannerConfiguration,
        CoordinateSystem=CoordinateSystem)


def default_configuration(lib: SimpleNamespace, planner_config: PlannerConfig):
    """The planner's published configuration with our vehicle and a quiet, single-process debug section (module
    doc)."""
    config = lib.ReactivePlannerConfiguration()
    vehicle, geometry = config.vehicle, planner_config.geometry
    vehicle.length, vehicle.width = float(geometry.length), float(geometry.width)
    vehicle.wb_front_axle = vehicle.wb_rear_axle = 0.5 * float(geometry.wheelbase)
    vehicle.a_max = float(planner_config.emergency_decel)
    vehicle.delta_min, vehicle.delta_max = -float(planner_config.max_steer), float(planner_config.max_steer)
    vehicle._update_computed_params()  # wheelbase and the curvature bound from the values above
    config.planning.dt = float(planner_config.dt)
    config.debug.multiproc = False
    config.debug.logging_level = "WARNING"
    config.debug.show_plots = config.debug.save_plots = config.debug.show_evaluation_plots = False
    return config


@dataclass(frozen=True)
class _Road:
    """The scene's road as the planner's CommonRoad scenario (module doc)."""

    scenario: Any
    reference: np.ndarray  # (n, 2) the reference lane's centre line
    boundary: Any  # the road boundary's collision object


def build_road(lib: SimpleNamespace, lanes: LaneMap, s_range: tuple[float, float], reference_d: float, dt: float
               ) -> _Road:
    """A scenario of straight parallel lanelets from ``lanes`` over ``s_range`` (lane 0 rightmost, ids 1...)."""
    s = np.linspace(s_range[0], s_range[1], math.ceil((s_range[1] - s_range[0]) / VERTEX_SPACING_M) + 1)
    bounds = lanes.boundaries

    def line(d: float) -> np.ndarray:
        return np.column_stack([s, np.full_like(s, d)])

    lanelets = []
    for j in range(lanes.n_lanes):
        lanelets.append(lib.Lanelet(
            left_vertices=line(bounds[j + 1]), center_vertices=line(0.5 * (bounds[j] + bounds[j + 1])),
            right_vertices=line(bounds[j]), lanelet_id=j + 1,
            adjacent_left=j + 2 if j + 1 < lanes.n_lanes else None,
            adjacent_left_same_direction=True if j + 1 < lanes.n_lanes else None,
            adjacent_right=j if j > 0 else None, adjacent_right_same_direction=True if j > 0 else None))
    scenario = lib.Scenario(dt, scenario_id=lib.ScenarioID(map_name="tendencyRoad"))
    scenario.add_objects(lib.LaneletNetwork.create_from_lanelet_list(lanelets))
    _, boundary = lib.create_road_boundary_obstacle(scenario)
    return _Road(scenario=scenario, reference=line(reference_d), boundary=boundary)


class ReactivePlannerAgent:
    """The CommonRoad reactive planner behind the :class:`~tendency.agents.base.Agent` protocol (module doc).

    :param planner_config: the run's planner settings: the vehicle (geometry, steering bound, braking limit), the
        step, the desired speed, and the emergency plan the agent falls back to
    :param lane: the reference lane: ``"start"`` (the lane the ego starts the episode in) or a lane index
    """

    name = REACTIVE_PLANNER

    def __init__(self, planner_config: PlannerConfig, *, lane: str | int = "start") -> None:
        if lane != "start" and not (isinstance(lane, int) and lane >= 0):
            raise ValueError(f"lane {lane!r}; allowed: 'start' or a lane index")
        self._lib = load_library()
        self.planner_config = planner_config
        self.config = default_configuration(self._lib, planner_config)
        self.lane = lane
        self.replanning_frequency = int(self.config.planning.replanning_frequency)
        self.reset()

    # --- episode -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """A new episode: the planner is built again at its first step (about 15 ms), so that no state of the
        last episode's planner carries over."""
        self._road: _Road | None = None
        self._planner = None
        self._trajectory: list | None = None  # the planned states (ReactivePlannerState, rear axle) being followed
        self._since_plan = 0  # steps since that trajectory was planned
        self._reference_lane: int | None = None
        self._last_speed: float | None = None
        self.cycles = self.failed_cycles = 0  # planning cycles run and those without a trajectory

    def act(self, scene: Scene) -> Decision:
        started = time.perf_counter()
        if self._reference_lane is None:
            m = scene.lane_map.n_lanes
            self._reference_lane = scene.ego_lane if self.lane == "start" else min(int(self.lane), m - 1)
        failures: tuple[str, ...] = ()
        if self._trajectory is None or self._since_plan >= self.replanning_frequency:
            failure = self._plan(scene)
            if failure is not None:
                failures = (failure,)
        if self._trajectory is None:  # no trajectory: brake toward the lane centre (our emergency plan)
            decision = self._emergency(scene, failures, started)
        else:
            decision = self._follow(scene, failures, started)
        self._since_plan += 1
        self._last_speed = float(scene.ego[SPEED])
        return decision

    # --- planning ------------------------------------------------------------------------------------
    def _plan(self, scene: Scene) -> str | None:
        """A new trajectory from the measured state (None), or why there is none (the trajectory is dropped)."""
        self.cycles += 1
        self._trajectory, self._since_plan = None, 0
        try:
            planner = self._planner_for(scene)
            planner.reset(initial_state_cart=self._initial_state(scene), collision_checker=self._collision_checker(scene),
                          coordinate_system=planner.coordinate_system)
            planner.set_desired_velocity(desired_velocity=float(self.planner_config.desired_speed),
                                         current_speed=float(scene.ego[SPEED]))
            optimal = planner.plan()
        except Exception as exc:  # noqa: BLE001 - whatever the planner raises, the vehicle gets a command
            self.failed_cycles += 1
            return f"reactive planner error ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        if not optimal:
            self.failed_cycles += 1
            return "reactive planner: no feasible trajectory"
        self._trajectory = list(optimal[0].state_list)
        return None

    def _planner_for(self, scene: Scene):
        """The episode's planner, built at its first step on the scene's road."""
        if self._planner is None:
            lib, lanes = self._lib, scene.lane_map
            s_range = (min(0.0, float(scene.ego[S])) - ROAD_BEHIND_M,
                       max(float(lanes.route_length), float(scene.ego[S])) + ROAD_AHEAD_M)
            self._road = road = build_road(lib, lanes, s_range, float(lanes.centres[self._reference_lane]),
                                           self.config.planning.dt)
            self.config.scenario = road.scenario
            self.config.planning_problem = self._planning_problem(scene)
            # the constructor builds a collision checker (and the road boundary) from the scenario; each cycle
            # then sets its own: the boundary plus the predicted traffic
            planner = lib.ReactivePlanner(self.config)
            # the curvilinear frame with the CLCS's default settings, given explicitly: the planner's
            # set_reference_path(reference_path) passes none, which commonroad-clcs 2025.1 and 2025.2 refuse
            planner.set_reference_path(coordinate_system=lib.CoordinateSystem(road.reference,
                                                                                clcs_params=lib.CLCSParams()))
            self._planner = planner
        return self._planner

    def _planning_problem(self, scene: Scene):
        """The ego's start and the desired speed as a goal's speed interval (where the planner reads its desired
        speed at a standstill); no goal position (the episode's end is the env's)."""
        lib, v = self._lib, float(self.planner_config.desired_speed)
        initial = lib.InitialState(position=np.array([float(scene.ego[S]), float(scene.ego[D])]),
                                      orientation=float(scene.ego[HEADING]), velocity=max(float(scene.ego[SPEED]), 0.0),
                                      acceleration=0.0, yaw_rate=0.0, slip_angle=0.0, time_step=0)
        goal = lib.GoalRegion([lib.CustomState(time_step=lib.Interval(0, 10**6),
                                                     velocity=lib.Interval(v, v))])
        return lib.PlanningProblem(1, initial, goal)

    def _initial_state(self, scene: Scene):
        """The planner's state (rear axle) at time step 0 from the scene: pose, speed, the acceleration since the
        last step, the last command's front-wheel angle and its yaw rate."""
        vehicle, dt = self.config.vehicle, float(self.config.planning.dt)
        s, d, heading, v = (float(x) for x in scene.ego[:4])
        v = max(v, 0.0)
        accel = 0.0 if self._last_speed is None else (v - self._last_speed) / dt
        steer = float(np.clip(scene.ego_control[1], vehicle.delta_min, vehicle.delta_max))
        rear = np.array([s - vehicle.wb_rear_axle * math.cos(heading), d - vehicle.wb_rear_axle * math.sin(heading)])
        return self._lib.ReactivePlannerState(position=rear, orientation=heading, velocity=v, acceleration=accel,
                                                 steering_angle=steer, yaw_rate=v * math.tan(steer) / vehicle.wheelbase,
                                                 time_step=0)

    def _collision_checker(self, scene: Scene):
        """The road boundary and every vehicle that can meet the ego over the horizon, at constant velocity."""
        lib, cfg = self._lib, self.config
        pycrcc = lib.pycrcc
        checker = pycrcc.CollisionChecker()
        checker.add_collision_object(self._road.boundary)
        n, dt = int(cfg.planning.time_steps_computation), float(cfg.planning.dt)
        t = np.arange(n + 1) * dt
        horizon = n * dt
        ego_s, ego_v = float(scene.ego[S]), max(float(scene.ego[SPEED]), 0.0)
        reach = (ego_s - cfg.vehicle.length - REACH_MARGIN_M,
                 ego_s + (ego_v + REACH_SPEED_MARGIN) * horizon + cfg.vehicle.length + REACH_MARGIN_M)
        sizes = scene.traffic_sizes(self.planner_config.geometry.length, self.planner_config.geometry.width)
        for row, (length, width) in zip(np.asarray(scene.traffic, dtype=float), sizes):
            if not np.all(np.isfinite(row)):
                continue
            along = row[SPEED] * math.cos(row[HEADING])
            s_path = row[S] + along * t
            if s_path.max() + length < reach[0] or s_path.min() - length > reach[1]:
                continue
            d_path, heading = constant_velocity_lateral(row, t)
            obstacle = pycrcc.TimeVariantCollisionObject(0)
            for k in range(n + 1):
                obstacle.append_obstacle(pycrcc.RectOBB(0.5 * float(length), 0.5 * float(width), float(heading[k]),
                                                        float(s_path[k]), float(d_path[k])))
            checker.add_collision_object(obstacle)
        return checker

    # --- commands ------------------------------------------------------------------------------------
    def _follow(self, scene: Scene, failures: tuple[str, ...], started: float) -> Decision:
        """Step ``k`` of the trajectory: the planned speed at ``k + 1``, the front-wheel angle of the planned yaw
        rate from ``k`` to ``k + 1``."""
        traj, k = self._trajectory, self._since_plan
        vehicle, dt = self.config.vehicle, float(self.config.planning.dt)
        now, nxt = traj[min(k, len(traj) - 1)], traj[min(k + 1, len(traj) - 1)]
        v_mid = 0.5 * (float(now.velocity) + float(nxt.velocity))
        if v_mid >= STEER_FROM_YAW_MIN_SPEED:
            yaw_rate = (float(nxt.orientation) - float(now.orientation)) / dt
            steer = math.atan(vehicle.wheelbase * yaw_rate / v_mid)
        else:
            steer = float(nxt.steering_angle)
        steer = float(np.clip(steer, -self.planner_config.max_steer, self.planner_config.max_steer))
        control = np.array([max(float(nxt.velocity), 0.0), steer])
        rows = traj[min(k, len(traj) - 1):]
        centre = np.array([[float(st.position[0]) + vehicle.wb_rear_axle * math.cos(float(st.orientation)),
                            float(st.position[1]) + vehicle.wb_rear_axle * math.sin(float(st.orientation)),
                            float(st.orientation)] for st in rows])
        speeds = np.array([float(st.velocity) for st in rows])
        states = _fixed_length(centre, self.planner_config.horizon + 1)
        controls = np.column_stack([_fixed_length(speeds[1:, None], self.planner_config.horizon)[:, 0],
                                    np.full(self.planner_config.horizon, steer)])
        status = "reactive planner: new trajectory" if k == 0 else f"reactive planner: trajectory step {k}"
        cost = float(self._planner.optimal_cost) if k == 0 and self._planner is not None else math.nan
        return self._decision(scene, control, states, controls, Rung.NOMINAL, status, cost, failures, started)

    def _emergency(self, scene: Scene, failures: tuple[str, ...], started: float) -> Decision:
        controls, states, name = emergency_plan(self.planner_config, scene, None)
        control = np.asarray(controls[0], dtype=float)
        return self._decision(scene, control, states, controls, Rung.EMERGENCY, f"emergency ({name})", math.nan,
                              failures, started)

    def _decision(self, scene: Scene, control, states, controls, rung: Rung, status: str, cost: float,
                  failures: tuple[str, ...], started: float) -> Decision:
        lanes = scene.lane_map
        weights = np.zeros(lanes.n_lanes)
        weights[self._reference_lane] = 1.0
        targets = np.column_stack([np.full(lanes.n_lanes, float(states[-1][0])), lanes.centres,
                                   np.zeros(lanes.n_lanes)])
        control = np.where(np.isfinite(control), control, 0.0)  # never a NaN to the vehicle
        plan = PlanResult(control=control, states=np.asarray(states, dtype=float), controls=np.asarray(controls),
                          rung=rung, status=status, solve_ms=1e3 * (time.perf_counter() - started), iterations=0,
                          cost=cost, lane_weights=weights, targets=targets, failures=failures)
        return Decision(control=control, plan=plan, tendency=math.nan)


def _fixed_length(rows: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` rows of ``rows``, the last one repeated where there are fewer (every step's plan record has
    the same shape)."""
    rows = np.asarray(rows, dtype=float)
    if len(rows) >= n:
        return rows[:n]
    return np.vstack([rows, np.repeat(rows[-1:], n - len(rows), axis=0)])
