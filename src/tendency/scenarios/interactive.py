"""CommonRoad's interactive benchmark: SUMO drives the other vehicles from the scenario's own ``.sumo.cfg`` and
they react to the ego; the ego must reach the planning problem's goal region.

A scenario is a folder ``NAME/`` with ``NAME.cr.xml`` (CommonRoad 2020a: the lanelet network and the planning
problem), ``NAME.sumo.cfg`` with the SUMO files it names, and ``simulation_config.json`` (dt, presimulation
and simulation steps, ego size). :func:`load_interactive` reads it (``commonroad-io`` for the XML, plain JSON
for the settings: nothing is unpickled) into an :class:`InteractiveScenario`.

- **Road frame**: as a replay's (:mod:`tendency.scenarios.commonroad`): the reference chain of lanelets, lanes
  from the parallel lanelets, lane 0's centre at ``d = 0``.
- **Ego**: starts at the planning problem's initial state (position, orientation, velocity) mapped into that
  frame (moved sideways inside the road edges where its box would start over one, as a replay's) and is driven through :class:`~tendency.scenarios.ego.EgoPlant`; its box is the benchmark's ego size.
- **Traffic**: SUMO runs the folder's ``.sumo.cfg`` through libsumo for ``presimulation_steps`` steps, then
  the ego is inserted as a SUMO vehicle and moved to the plant's pose each step (as on the SUMO backend,
  :mod:`tendency.scenarios.sumo`), so SUMO's drivers see it and react to it. SUMO's ``--seed`` is drawn from
  the episode's seed. Collisions and road departures are judged by the env with exact boxes.
- **Goal**: after every step the ego's state (its centre, orientation, speed, the scenario's time step) is
  checked with ``commonroad-io``'s ``GoalRegion.is_reached``: every goal kind of the format (time only, a
  rectangle with orientation and speed intervals, the shapes of goal lanelets). The episode ends there
  (``goal_reached``), at a collision, off the road, or at the scenario's time: the end of the goal's time
  interval, or ``simulation_steps`` for a goal without one.
- **Desired speed** (:func:`goal_speed`): the speed that brings the ego from its start to the goal's
  position in the middle of the goal's time interval, kept inside the goal's speed interval; the ego's
  initial speed for a goal without a position.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency.collision import box_corners
from tendency.errors import ConfigError
from tendency.perception.scene import LaneMap
from tendency.scenarios import sumo as sumo_backend
from tendency.scenarios.commonroad import FrenetFrame, _wrap, goal_state, open_commonroad, read_capped, road_frame
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import EgoPlant
from tendency.scenarios.replay import start_band

SIMULATOR = "interactive"
SETTINGS_FILE = "simulation_config.json"
EGO = "ego"
MAX_STEPS = 100_000  # presimulation or simulation steps of a scenario (a benchmark scenario has some hundred)
# An ego that starts further outside the road's lanes than this, or at more than this angle to the road, starts on
# a lanelet the lane map leaves out; within them it is moved inside the edge lines (a replay's start). Every
# US-101 and motorway start of the benchmark moves less than 0.3 m and is within 0.2 rad of the road.
MAX_START_SHIFT_M = 1.0
MAX_START_HEADING_RAD = math.radians(30.0)
_S_MARGIN_M = 500.0  # [m] the observation's s bounds beyond the road
GOAL_SPEED_MARGIN = 0.1  # [-] the desired speed keeps this share of the goal's speed interval from its ends
MIN_DESIRED_SPEED = 1.0  # [m/s] the planner needs a desired speed > 0
GOAL_SPOT_MAX_M = 20.0  # [m] a goal position at most this long along the road is a spot to arrive at in time
STOP_SETTLE_S = 5.0  # [s] a stop goal's reference reaches standstill this long before the goal's time ends (at most)
GOAL_D_SHIFT_MAX_M = 1.75  # [m] the MPC aims at a goal's lateral centre up to this far from its lane's centre


@dataclass(frozen=True)
class InteractiveScenario:
    """One folder of the interactive benchmark, read into the project's frame (module doc)."""

    folder: str
    name: str
    dt: float  # [s]
    presimulation_steps: int
    simulation_steps: int
    ego_length: float  # [m]
    ego_width: float  # [m]
    lane_map: LaneMap
    frame: FrenetFrame
    d_offset: float  # [m] frame d of lane 0's centre
    start: np.ndarray  # (4,) the ego's initial [s, d, heading, speed]
    start_step: int  # the planning problem's initial time step
    goal: Any  # commonroad GoalRegion
    goal_s: tuple[float, float] | None  # [m] s-extent of the goal's position (None: no position)
    goal_d: float | None  # [m] d of the goal position's centre (of several shapes: the nearest to the start)
    goal_steps: tuple[int, int]  # the goal's time interval (time steps)
    goal_speed: tuple[float, float] | None  # [m/s] the goal's speed interval

    @property
    def sumo_cfg(self) -> str:
        return os.path.join(self.folder, f"{self.name}.sumo.cfg")

    @property
    def end_step(self) -> int:
        """The scenario's last time step: the end of the goal's time interval (no success after it), else
        ``simulation_steps``."""
        return int(self.goal_steps[1]) if math.isfinite(self.goal_steps[1]) else self.simulation_steps

    @property
    def goal_is_spot(self) -> bool:
        """A goal position at most ``GOAL_SPOT_MAX_M`` long along the road (the benchmark's rectangle about a
        recorded driver's pose), to be arrived at in time; a goal lanelet is the length of the road."""
        return self.goal_s is not None and self.goal_s[1] - self.goal_s[0] <= GOAL_SPOT_MAX_M

    @property
    def goal_is_stop(self) -> bool:
        """A goal spot whose speed interval lies below ``MIN_DESIRED_SPEED``: stop inside it (the benchmark's ACC
        scenes, a standstill behind a stopped leader)."""
        return self.goal_is_spot and self.goal_speed is not None and self.goal_speed[1] < MIN_DESIRED_SPEED

    @property
    def recorded_speed(self) -> float | None:
        """[m/s] the middle of the goal's speed interval (the speed of the driver the goal was cut from)."""
        return None if self.goal_speed is None else 0.5 * (self.goal_speed[0] + self.goal_speed[1])

    @property
    def road_end_s(self) -> float:
        """[m] the furthest ``s`` of the ego's centre with its whole box still on the road."""
        return float(self.lane_map.route_length) - self.ego_length

    @property
    def duration_s(self) -> float:
        return round((self.end_step - self.start_step) * self.dt, 9)

    def to_global(self, state: np.ndarray) -> tuple[np.ndarray, float]:
        """The map position and orientation of an ego state ``[s, d, heading, speed]``."""
        xy, yaw = self.frame.to_world(float(state[0]), float(state[1]) + self.d_offset, float(state[2]))
        return xy[0], float(_wrap(float(yaw[0])))


def check_scenario_dir(path: str | pathlib.Path) -> pathlib.Path:
    """``path`` if it is a folder of the interactive format (its ``.cr.xml``, ``.sumo.cfg`` and
    ``simulation_config.json``); else a one-line ``ConfigError``."""
    path = pathlib.Path(path)
    if not path.is_dir():
        raise ConfigError(f"--scenario-dir: '{path}' is not a directory")
    name = path.resolve().name
    for needed in (f"{name}.cr.xml", f"{name}.sumo.cfg", SETTINGS_FILE):
        if not (path / needed).is_file():
            raise ConfigError(f"--scenario-dir: '{path}' has no {needed} (a folder of CommonRoad's interactive "
                              f"benchmark: NAME.cr.xml, NAME.sumo.cfg, {SETTINGS_FILE})")
    return path


def load_interactive(path: str | pathlib.Path) -> InteractiveScenario:
    """Read a folder of the interactive benchmark (module doc). Cached per folder and modification times."""
    path = check_scenario_dir(path).resolve()
    name = path.name
    stamp = tuple((path / f).stat().st_mtime_ns for f in (f"{name}.cr.xml", SETTINGS_FILE))
    return _load(str(path), stamp)


# What a ``simulation_config.json`` leaves out takes the value of the benchmark's SUMO interface (sumocr's
# ``DefaultConfig``), as the benchmark's own simulation does: some published folders omit dt and the step counts.
SUMOCR_DEFAULTS = {"dt": 0.1, "presimulation_steps": 30, "simulation_steps": 1000, "ego_veh_length": 4.3,
                   "ego_veh_width": 1.6}


def _setting(settings: dict, key: str, where: str, *, kind: type, low: float, high: float) -> Any:
    value = settings.get(key, SUMOCR_DEFAULTS[key])
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
        and low <= value <= high and (kind is float or float(value).is_integer())
    if not ok:
        what = "an integer" if kind is int else "a number"
        raise ConfigError(f"--scenario-dir: {where} '{key}' = {value!r}; allowed: {what} in [{low:g}, {high:g}]")
    return kind(value)


@functools.lru_cache(maxsize=8)
def _load(folder: str, stamp: tuple) -> InteractiveScenario:
    path = pathlib.Path(folder)
    name = path.name
    where = f"'{path / SETTINGS_FILE}'"
    try:
        settings = json.loads(read_capped(path / SETTINGS_FILE, 2**20))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--scenario-dir: {where} is not JSON ({exc})") from None
    if not isinstance(settings, dict):
        raise ConfigError(f"--scenario-dir: {where} is not a JSON object")
    dt = _setting(settings, "dt", where, kind=float, low=1e-3, high=10.0)
    pre = _setting(settings, "presimulation_steps", where, kind=int, low=0, high=MAX_STEPS)
    steps = _setting(settings, "simulation_steps", where, kind=int, low=1, high=MAX_STEPS)
    length = _setting(settings, "ego_veh_length", where, kind=float, low=0.5, high=30.0)
    width = _setting(settings, "ego_veh_width", where, kind=float, low=0.3, high=5.0)
    scenario, problem = _read_problem(path / f"{name}.cr.xml")
    if abs(float(scenario.dt) - dt) > 1e-9:
        raise ConfigError(f"--scenario-dir: {where} has dt {dt}; the scenario's timeStepSize is {scenario.dt}")
    frame, offset, lanes = road_frame(scenario.lanelet_network, path, flag="--scenario-dir")
    initial = problem.initial_state
    try:
        xy = np.asarray(initial.position, dtype=float).reshape(2)
        start_step = int(initial.time_step)
        orientation, speed = float(initial.orientation), float(initial.velocity)
    except (TypeError, ValueError, AttributeError):
        raise ConfigError(f"--scenario-dir: the planning problem of '{name}' has an initial state that is not "
                          "exact (position, orientation, velocity, time step)") from None
    if not (np.isfinite(xy).all() and math.isfinite(orientation) and math.isfinite(speed) and speed >= 0):
        raise ConfigError(f"--scenario-dir: the planning problem of '{name}' has a non-finite initial state")
    s, d, direction = frame.to_frenet(xy)
    start = np.array([s[0], d[0] - offset, float(_wrap(orientation - direction[0])), speed])
    # As a replay's start: a planning problem whose ego hugs an edge line is moved sideways just enough that the
    # ego's box starts inside the road (else it would count as off the road at its first step).
    corners = box_corners(start[:2], start[2], length, width)[:, 1]
    low, high = start_band(lanes, float(start[0]), length)
    shift = max(low - corners.min(), 0.0) - max(corners.max() - high, 0.0)
    if abs(shift) > MAX_START_SHIFT_M or abs(start[2]) > MAX_START_HEADING_RAD:
        # the ego's lanelet is none of the lane map's: one that joins the road at an angle (ZAM_Merge's ramp)
        raise ConfigError(f"--scenario-dir: the ego of '{name}' starts off the road's lanes ({abs(shift):.1f} m "
                          f"to the side, {math.degrees(abs(start[2])):.0f} deg to the road): its lanelet joins "
                          f"the road at an angle, which the lane map leaves out")
    start[1] += shift
    goal = problem.goal
    goal_s, goal_ds, goal_steps, goal_speed = _goal_extent(goal, frame, offset, name)
    # of several goal shapes (goal lanelets side by side), the one nearest the ego's start lane
    goal_d = min(goal_ds, key=lambda d: (abs(d - start[1]), d)) if goal_ds else None
    return InteractiveScenario(folder=str(path), name=name, dt=dt, presimulation_steps=pre, simulation_steps=steps,
                               ego_length=length, ego_width=width, lane_map=lanes,
                               frame=frame, d_offset=offset, start=start, start_step=start_step, goal=goal,
                               goal_s=goal_s, goal_d=goal_d, goal_steps=goal_steps, goal_speed=goal_speed)


def _read_problem(path: pathlib.Path):
    """The scenario and its (single) planning problem."""
    scenario, problems = open_commonroad(path, scenario="commonroad-interactive", flag="--scenario-dir")
    found = list(problems.planning_problem_dict.values())
    if len(found) != 1:
        raise ConfigError(f"--scenario-dir: '{path}' has {len(found)} planning problems; allowed: exactly 1")
    return scenario, found[0]


def _goal_extent(goal, frame: FrenetFrame, offset: float, name: str):
    """The goal's s-extent (over the union of its goal states' shapes), each shape's centre d, the time and speed
    intervals."""
    s_lo, s_hi, ds, t_lo, t_hi, v_lo, v_hi = math.inf, -math.inf, [], math.inf, -math.inf, math.inf, -math.inf
    for state in goal.state_list:
        interval = getattr(state, "time_step", None)
        if interval is None:
            raise ConfigError(f"--scenario-dir: a goal state of '{name}' has no time interval")
        t_lo, t_hi = min(t_lo, float(interval.start)), max(t_hi, float(interval.end))
        speed = getattr(state, "velocity", None)
        if speed is not None:
            v_lo, v_hi = min(v_lo, float(speed.start)), max(v_hi, float(speed.end))
        shape = getattr(state, "position", None)
        if shape is None:
            continue
        shapes = getattr(shape, "shapes", [shape])
        for part in shapes:
            vertices = np.asarray(part.vertices if hasattr(part, "vertices") else [part.center], dtype=float)
            s, d, _ = frame.to_frenet(vertices.reshape(-1, 2))
            s_lo, s_hi = min(s_lo, float(s.min())), max(s_hi, float(s.max()))
            ds.append(float(np.mean(d)) - offset)
    goal_s = (s_lo, s_hi) if ds else None
    goal_speed = (v_lo, v_hi) if math.isfinite(v_lo) else None
    return goal_s, ds, (int(t_lo), int(t_hi)), goal_speed


def arrival_time(sc: InteractiveScenario) -> float:
    """[s] after the start, when the ego means to be at the goal: when a steady change from the initial speed to
    the arrival speed gets it to the goal position's middle, kept inside the goal's time interval by a margin
    (a quarter of the interval, at most 1 s; for a stop goal at most ``STOP_SETTLE_S``, the time a receding-horizon
    approach takes to settle at standstill). A long interval is then no call for speed (USA_US101-22_4: a spot
    213 m ahead, anywhere in 0-16.6 s; its middle, 8.3 s, asked for 26 m/s behind traffic at 16 m/s). Without a
    position: the interval's middle."""
    t_lo, t_hi = ((float(k) - sc.start_step) * sc.dt for k in sc.goal_steps)
    if sc.goal_s is None or not math.isfinite(t_hi):
        return 0.5 * (t_lo + t_hi) if math.isfinite(t_hi) else t_lo
    margin = min(0.25 * (t_hi - t_lo), STOP_SETTLE_S if sc.goal_is_stop else 1.0)
    v0 = float(sc.start[3])
    arrival = sc.recorded_speed if sc.goal_speed is not None else v0
    free = max(0.5 * (v0 + arrival), MIN_DESIRED_SPEED)
    distance = 0.5 * (sc.goal_s[0] + sc.goal_s[1]) - float(sc.start[0])
    return float(np.clip(distance / free, t_lo + margin, t_hi - margin))


def goal_speed(sc: InteractiveScenario) -> float:
    """The ego's desired speed [m/s] (module doc): the arrival speed at the goal. A goal *spot* (a short
    position, the benchmark's rectangle about a recorded driver's pose, with a speed interval about that driver's
    speed) is arrived at the middle of its speed interval, the recorded speed, so that a second early or late at the
    spot still finds the speed inside the interval."""
    if sc.goal_is_spot and sc.goal_speed is not None:
        return max(sc.recorded_speed, MIN_DESIRED_SPEED)
    v0 = float(sc.start[3])
    if sc.goal_s is not None:
        t_arrive = arrival_time(sc)
        low, high = sc.goal_s
        margin = min(0.25 * (high - low), 1.0)
        if t_arrive > 0:
            target = float(np.clip(sc.start[0] + v0 * t_arrive, low + margin, high - margin))
            v0 = (target - float(sc.start[0])) / t_arrive
    if sc.goal_speed is not None:
        low, high = sc.goal_speed
        pad = GOAL_SPEED_MARGIN * (high - low)
        v0 = float(np.clip(v0, low + pad, high - pad))
    if sc.goal_s is None:  # survive until the goal's time: on the road, whose end may come sooner at this speed
        left_s = (sc.end_step - sc.start_step) * sc.dt
        room = sc.road_end_s - float(sc.start[0])
        if left_s > 0 and room > 0:
            v0 = min(v0, room / left_s)
    return max(v0, MIN_DESIRED_SPEED)


class GoalReference:
    """The MPC's terminal ``s`` toward a goal with a position: a cubic from the ego's current ``s`` and speed to
    the goal's target ``s`` (:func:`goal_speed`'s) at :func:`arrival_time`, arriving at the desired
    speed (inside the goal's speed interval; a stop goal at standstill, and there it stays), then on at that speed;
    the plan's end is
    that reference ``horizon_s`` ahead. Without a position, or once past the goal's time: as far as the desired
    speed (or the ego's own, if faster) allows; for a goal of time only no further than lets the road last until
    the goal's time (a short recorded road can end before it at the initial speed). ``d`` is the goal position's
    lateral centre where it lies within ``GOAL_D_SHIFT_MAX_M`` of its lane's centre (a goal rectangle off the lane
    centre), else None (the lane centre)."""

    def __init__(self, folder: str) -> None:
        sc = load_interactive(folder)
        self.speed = goal_speed(sc)
        self.d = None
        if sc.goal_d is not None and sc.goal_s is not None:
            centre = float(sc.lane_map.centres[int(sc.lane_map.lane_of(sc.goal_d))])
            if abs(sc.goal_d - centre) <= GOAL_D_SHIFT_MAX_M:
                self.d = float(sc.goal_d)
        self.t_goal = arrival_time(sc)
        self.s_goal = None
        # a goal of time only: on the road until its end; where the road ends first, no faster than makes it last
        self.s_end = sc.road_end_s if sc.goal_s is None else None
        self.t_end = sc.duration_s
        self.speed_bound = sc.goal_speed is not None  # the goal wants its speed: keep to it, do not keep one's own
        # a stop goal is arrived at standstill and the reference stays there (the desired speed keeps its floor)
        self.stop = sc.goal_is_stop
        self.arrival_speed = 0.0 if self.stop else self.speed
        if sc.goal_is_spot and self.t_goal > 0:
            self.s_goal = float(sc.start[0]) + (self.speed if sc.goal_speed is None else
                                                 _average_speed(sc)) * self.t_goal

    def __repr__(self) -> str:  # a stable recipe key (evaluation workers build each recipe once)
        return (f"GoalReference(s={self.s_goal}, d={self.d}, t={self.t_goal}, v={self.speed}, end={self.s_end}, "
                f"stop={self.stop})")

    def __call__(self, scene, horizon_s: float) -> float:
        s, v, now = float(scene.ego[0]), max(float(scene.ego[3]), 0.0), float(scene.time)
        left = self.t_goal - now
        if self.stop and self.s_goal is not None and left <= 0:
            return max(self.s_goal, s)  # at (or past) the stop: stand still there
        if self.s_goal is None or left <= 0:
            speed = self.speed if self.speed_bound and now < self.t_end else max(v, self.speed)
            if self.s_end is not None and self.t_end > now:
                speed = min(speed, max(self.s_end - s, 0.0) / (self.t_end - now))
            return s + speed * horizon_s
        tau = min(horizon_s, left)
        # cubic Hermite: s(0) = s, s'(0) = v, s(left) = s_goal, s'(left) = the arrival speed
        x = tau / left
        h00, h10, h01, h11 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x, -2 * x**3 + 3 * x**2, x**3 - x**2
        ref = h00 * s + h10 * left * v + h01 * self.s_goal + h11 * left * self.arrival_speed
        return max(ref, s) + self.arrival_speed * max(horizon_s - left, 0.0)


def _average_speed(sc: InteractiveScenario) -> float:
    """[m/s] the average speed that brings the ego to the goal's target ``s`` at :func:`arrival_time`
    (its speed on arrival is :func:`goal_speed`'s, inside the speed interval)."""
    t_arrive = arrival_time(sc)
    arrival = 0.0 if sc.goal_is_stop else goal_speed(sc)
    free = 0.5 * (float(sc.start[3]) + arrival)  # a steady change from the initial to the arrival speed
    low, high = sc.goal_s
    margin = min(0.25 * (high - low), 1.0)
    target = float(np.clip(sc.start[0] + free * t_arrive, low + margin, high - margin))
    if sc.goal_is_stop:  # stand still in the middle: the last metres to a standstill lag the reference
        target = 0.5 * (low + high)
    return max((target - float(sc.start[0])) / t_arrive, 0.0)


def goal_lane(folder: str) -> int | str:
    """The lane of the goal position's centre, or ``"start"`` (the ego's start lane) for a goal without a
    position."""
    sc = load_interactive(folder)
    return "start" if sc.goal_d is None else int(sc.lane_map.lane_of(sc.goal_d))


def goal_deadline(folder: str) -> tuple[int, float] | None:
    """The goal position's lane and the time [s after the start] to be in it by: when the ego means to be at a goal
    spot (:func:`arrival_time`), or the start of a goal lanelet's time interval. None for a goal without a position
    (no lane to reach). A tendency-steered agent drives on this route (:class:`tendency.agents.route.Route`)."""
    lane = goal_lane(folder)
    if lane == "start":
        return None
    sc = load_interactive(folder)
    deadline = arrival_time(sc) if sc.goal_is_spot else (float(sc.goal_steps[0]) - sc.start_step) * sc.dt
    return lane, max(float(deadline), 0.0)


def interactive_config(config: ScenarioConfig) -> ScenarioConfig:
    """``config`` with the road, the ego and the episode of its scenario folder: lane count and widths, road
    length, the benchmark's ego size, the desired speed of :func:`goal_speed` (``v_max`` raised to it and to
    the initial speed if needed), the time limit at the scenario's time. Generated traffic is switched off
    (SUMO's is the traffic)."""
    sc = load_interactive(config.scenario_dir)
    if abs(sc.dt - config.dt) > 1e-9:
        raise ConfigError(f"--scenario-dir: the scenario's time step is {sc.dt} s; the policy step is {config.dt} s "
                          "(they must be equal)")
    lanes, desired = sc.lane_map, round(goal_speed(sc), 3)
    v_max = max(config.v_max, float(math.ceil(max(desired, float(sc.start[3])))))
    vehicle = dataclasses.replace(config.vehicle, length=sc.ego_length, width=sc.ego_width,
                                  wheelbase=min(config.vehicle.wheelbase, 0.7 * sc.ego_length))
    return dataclasses.replace(
        config, n_lanes=lanes.n_lanes, lane_widths=tuple(float(w) for w in lanes.widths),
        lane_width=float(lanes.lane_width), route_length=float(lanes.route_length), vehicle=vehicle,
        ego_desired_speed=desired, v_max=v_max, ego_initial_speed=float(sc.start[3]),
        ego_start_lane=int(lanes.lane_of(float(sc.start[1]))), duration_s=min(config.duration_s, sc.duration_s),
        n_traffic=0, recycle=False)


class InteractiveSimulator(sumo_backend.SumoSession):
    """SUMO traffic of one interactive-benchmark folder around an agent-driven ego (module doc)."""

    def __init__(self, config: ScenarioConfig) -> None:
        if config.scenario_dir is None:
            raise ConfigError("scenario setting 'scenario_dir': the interactive benchmark needs a scenario folder")
        self.config = config
        self.scenario = sc = load_interactive(config.scenario_dir)
        self.lane_map = sc.lane_map
        self.x_start = min(float(sc.start[0]), 0.0) - _S_MARGIN_M
        self.x_end = sc.lane_map.route_length + _S_MARGIN_M
        self.traffic_ids = np.zeros(0, dtype=int)
        self.traffic_static = np.zeros(0, dtype=bool)
        self.traffic_crashes = 0
        self.goal_time_s: float | None = None
        super().__init__("tendency-interactive-")
        self._ego: EgoPlant | None = None
        self._steps = 0
        self._ids: dict[str, int] = {}
        self._vids: list[str] = []
        self._crashed: set[str] = set()
        self._ego_in_sumo = False

    # --- episode -----------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, options: dict[str, Any] | None = None) -> None:
        """A new SUMO run of the folder's ``.sumo.cfg`` (seed from ``rng``), presimulated, with the ego inserted
        at the planning problem's initial state (``options`` are not used)."""
        sc, traci = self.scenario, self._sumo
        sumo_seed = int(rng.integers(2**31 - 1))
        # The output files the .sumo.cfg names go to a temporary folder: the scenario folder is only read.
        # The .sumo.cfg runs as it is (its lane-change settings included); only the seed, the step length, the
        # collision handling (SUMO must not teleport the ego away) and the output file (the scenario folder is
        # only read) are set here.
        try:
            self._start(["sumo", "-c", sc.sumo_cfg, "--seed", str(sumo_seed), "--step-length", f"{sc.dt}",
                         "--no-step-log", "true", "--no-warnings", "true", "--verbose", "false",
                         "--collision.action", "warn", "--collision.check-junctions", "false",
                         "--lanechange-output", os.path.join(self._dir, "lanechange.xml"),
                         "--ignore-route-errors", "true"])
        except traci.TraCIException as exc:
            raise ConfigError(f"--scenario-dir: SUMO cannot run '{sc.sumo_cfg}' ({exc})") from None
        for _ in range(sc.presimulation_steps):
            traci.simulationStep()
        self._ego = EgoPlant(self.config, sc.start.copy())
        self._ego_in_sumo = False
        self._insert_ego()
        self._ids, self._crashed, self.traffic_crashes, self._steps, self.goal_time_s = {}, set(), 0, 0, None
        self._select()

    def _insert_ego(self) -> None:
        """The ego as a SUMO vehicle (its own type: the benchmark's size) where the plant is."""
        traci, c = self._sumo, self.config
        xy, orientation = self.scenario.to_global(self._ego.state())
        centre = xy + 0.5 * c.vehicle.length * np.array([math.cos(orientation), math.sin(orientation)])
        try:
            edge, _, _ = traci.simulation.convertRoad(float(centre[0]), float(centre[1]))
            traci.route.add("ego_route", [edge])
            traci.vehicletype.copy("DEFAULT_VEHTYPE", "ego_type")
            traci.vehicletype.setLength("ego_type", c.vehicle.length)
            traci.vehicletype.setWidth("ego_type", c.vehicle.width)
            traci.vehicle.add(EGO, "ego_route", typeID="ego_type", depart="now")
            traci.vehicle.setSpeedMode(EGO, 0)
            traci.vehicle.setLaneChangeMode(EGO, 0)
            self._ego_in_sumo = True
            self._move_ego()
        except self._sumo.TraCIException as exc:
            raise ConfigError(f"--scenario-dir: SUMO cannot place the ego at the planning problem's initial state "
                              f"({exc})") from None

    def _move_ego(self) -> None:
        """Move the ego's SUMO twin to the plant's pose (SUMO positions the front bumper); past the end of the
        network, where SUMO cannot map it, the twin is removed (nothing behind the road's end sees it)."""
        if not self._ego_in_sumo:
            return
        traci, c = self._sumo, self.config
        state = self._ego.state()
        xy, orientation = self.scenario.to_global(state)
        front = xy + 0.5 * c.vehicle.length * np.array([math.cos(orientation), math.sin(orientation)])
        try:
            traci.vehicle.moveToXY(EGO, "", -1, float(front[0]), float(front[1]),
                                   90.0 - math.degrees(orientation), keepRoute=2)
            traci.vehicle.setPreviousSpeed(EGO, max(float(state[3]), 0.0))
        except traci.TraCIException:
            try:
                traci.vehicle.remove(EGO)
            except traci.TraCIException:
                pass
            self._ego_in_sumo = False

    @property
    def time(self) -> float:
        return self._steps * self.scenario.dt

    @property
    def time_step(self) -> int:
        """The scenario's time step of the current state."""
        return self.scenario.start_step + self._steps

    def apply_control(self, v_command: float, delta_f: float) -> None:
        self._ego.apply_control(v_command, delta_f)

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        return self._ego.apply_plant_input(accel, steering)

    def advance(self) -> None:
        """One step: the ego's plant, its SUMO twin moved to it, one SUMO step, then the goal check."""
        self._check_running()
        traci = self._sumo
        self._ego.advance()
        if self._ego_in_sumo and EGO not in traci.vehicle.getIDList():
            self._ego_in_sumo = False  # SUMO let it arrive at its route's end
        self._move_ego()
        traci.simulationStep()
        self._steps += 1
        for collision in traci.simulation.getCollisions():
            pair = (collision.collider, collision.victim)
            if EGO not in pair:
                for vid in pair:
                    if vid not in self._crashed:
                        self._crashed.add(vid)
                        self.traffic_crashes += 1
        self._select()
        if self.goal_time_s is None and self.goal_reached():
            self.goal_time_s = self.time

    def goal_reached(self) -> bool:
        """Whether the ego's current state is in the goal region (``GoalRegion.is_reached``)."""
        state = self._ego.state()
        xy, orientation = self.scenario.to_global(state)
        return bool(self.scenario.goal.is_reached(goal_state(position=xy, orientation=orientation,
                                                             velocity=float(state[3]), time_step=self.time_step)))

    def cut_in_event(self) -> None:
        """No scripted cut-in."""
        return None

    # --- states ------------------------------------------------------------------------------------
    def ego_state(self) -> np.ndarray:
        return self._ego.state()

    def traffic_states(self) -> np.ndarray:
        return self._states.copy()

    def traffic_sizes(self) -> np.ndarray:
        return self._sizes.copy()

    def _select(self) -> None:
        """Every SUMO vehicle but the ego, in the road frame; ids numbered in order of first appearance."""
        veh, sc = self._sumo.vehicle, self.scenario
        vids = sorted(v for v in veh.getIDList() if v != EGO)
        for vid in vids:
            self._ids.setdefault(vid, len(self._ids))
        self._vids = vids
        if not vids:
            self._states, self._sizes = np.zeros((0, 4)), np.zeros((0, 2))
            self.traffic_ids, self.traffic_static = np.zeros(0, dtype=int), np.zeros(0, dtype=bool)
            return
        rows = np.array([[*veh.getPosition(v), veh.getAngle(v), veh.getLength(v), veh.getWidth(v), veh.getSpeed(v)]
                         for v in vids], dtype=float)
        orientation = np.radians(90.0 - rows[:, 2])
        centre = rows[:, :2] - 0.5 * rows[:, 3:4] * np.stack([np.cos(orientation), np.sin(orientation)], axis=1)
        s, d, direction = sc.frame.to_frenet(centre)
        self._states = np.stack([s, d - sc.d_offset, _wrap(orientation - direction), rows[:, 5]], axis=1)
        self._sizes = rows[:, 3:5].copy()
        self.traffic_ids = np.array([self._ids[v] for v in vids], dtype=int)
        self.traffic_static = np.zeros(len(vids), dtype=bool)
