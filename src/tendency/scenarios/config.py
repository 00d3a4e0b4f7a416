"""Scenario configuration: one frozen, validated, serialisable record per episode family.

Every number that shapes the simulated world lives here with its unit, so that a run can be traced
back to (and rebuilt from) the ``to_dict()`` saved next to it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from tendency.errors import ConfigError
from tendency.geometry import VehicleGeometry
from tendency.validation import Bound, check_fields, check_vehicle, count, fail, non_negative, positive, register

# An obstacle row: (s [m] of the obstacles' centres, lanes it closes).
ObstacleRow = tuple[float, tuple[int, ...]]
# The simulator backends (tendency.scenarios.simulator): highway-env, SUMO, CommonRoad replay, a stock
# highway-env environment (tendency.scenarios.stock_highway) and CommonRoad's interactive benchmark
# (tendency.scenarios.interactive).
SIMULATORS = ("highway", "sumo", "replay", "highway-env", "interactive")


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines a scenario's world, its ego vehicle and its episode.

    Frenet coordinates: ``s`` along the road, ``d`` lateral, positive to the left; lane 0 is the
    rightmost lane and its centre line is at ``d = 0`` (lane ``j``'s centre at ``j * lane_width``).
    The ego starts at ``s = 0``.
    """

    name: str = "dense-highway"
    variant: str = "default"

    # --- simulator ---------------------------------------------------------------------------------
    simulator: str = "highway"  # the backend (SIMULATORS): highway-env, SUMO, or a recorded-traffic replay
    scenario_file: str | None = None  # [path] the CommonRoad scenario (.xml or .xml.gz) a replay drives
    scenario_dir: str | None = None  # [path] the folder of CommonRoad's interactive benchmark the interactive backend runs
    # a replay's recorded vehicles hand over to IDM once within their braking distance of the ego (or of a
    # vehicle that already handed over): tendency.scenarios.replay
    reactive: bool = False

    # --- episode -----------------------------------------------------------------------------------
    duration_s: float = 80.0  # [s] time limit (truncation)
    dt: float = 0.1  # [s] policy step
    sim_frequency: int = 10  # [Hz] physics substeps per second; sim_frequency * dt must be an integer

    # --- road --------------------------------------------------------------------------------------
    n_lanes: int = 3  # [-]
    lane_width: float = 3.5  # [m]
    route_length: float = 2000.0  # [m] the episode ends when the ego's s reaches it
    # [m] each lane's own width, lane 0 first (a recorded road); None: every lane is lane_width wide. When set,
    # lane_width is their mean.
    lane_widths: tuple[float, ...] | None = None
    # curvature of the road's reference line (lane 0's centre line): (s [m], kappa [1/m]) breakpoints, linearly
    # interpolated (a clothoid between two of them), constant beyond the first and last; kappa > 0 turns left.
    # Empty: a straight road. s and d are curvilinear coordinates along that line (tendency.curvilinear).
    road_curvature: tuple[tuple[float, float], ...] = ()
    # lanes that begin or end (an on-ramp's acceleration lane, a lane drop): (lane, s [m]); only an outer lane
    # (0 or n_lanes - 1) may. A lane that ends is closed by a barrier across it at its end.
    lane_starts: tuple[tuple[int, float], ...] = ()
    lane_ends: tuple[tuple[int, float], ...] = ()

    # --- ego ---------------------------------------------------------------------------------------
    ego_start_lane: int = 1  # [-] 1 = middle of three
    ego_initial_speed: float = 8.0  # [m/s]
    ego_desired_speed: float = 15.0  # v0 [m/s]: the planner's desired speed; traffic's MOBIL assumes it too
    v_max: float = 20.0  # [m/s] upper bound of the speed command
    max_steer: float = 0.5  # [rad] bound of the kinematic-bicycle front-wheel angle command
    max_accel: float = 3.0  # [m/s^2] plant acceleration limit
    max_decel: float = 6.0  # [m/s^2] plant braking limit (emergency braking)
    vehicle: VehicleGeometry = field(default_factory=VehicleGeometry)  # every vehicle's box and wheelbase

    # --- traffic -----------------------------------------------------------------------------------
    n_traffic: int = 20  # [-] moving traffic vehicles spawned around the ego (fewer if they do not fit)
    traffic_ahead_m: float = 180.0  # [m] spawn window ahead of the ego
    traffic_behind_m: float = 40.0  # [m] spawn window behind the ego
    traffic_speed_range: tuple[float, float] = (6.0, 12.0)  # [m/s] desired speeds, uniform
    spawn_gap_factor: float = 1.2  # [-] spawn gaps are at least this times IDM's desired gap
    ego_free_gap_m: float = 30.0  # [m] bumper gap kept free in front of the ego at spawn
    recycle: bool = True  # move vehicles left far behind (or far ahead) to the front of the window
    recycle_behind_m: float = 60.0  # [m] recycle a vehicle when it is this far behind the ego
    recycle_ahead_m: float = 250.0  # [m] ... or this far ahead
    recycle_slot_m: tuple[float, float] = (150.0, 180.0)  # [m] where ahead of the ego it reappears

    # --- static obstacles --------------------------------------------------------------------------
    obstacle_rows: tuple[ObstacleRow, ...] = ()  # rows of stationary vehicle-sized obstacles
    obstacle_jitter_m: float = 0.0  # [m] seed-dependent +/- shift of each row along s
    standstill_speed: float = 0.1  # [m/s] below this the ego counts as stopped
    standstill_time_s: float = 2.0  # [s] stopped this long before a full block ends the episode
    standstill_block_range_m: float = 50.0  # [m] the full block must be within this bumper gap

    # --- scripted cut-in ---------------------------------------------------------------------------
    cut_in_time_s: float | None = None  # [s] when the scripted vehicle changes lane; None = no such vehicle
    cut_in_lane: int = 2  # [-] the scripted vehicle's start lane (left of the ego's)
    cut_in_gap_m: float = 10.0  # [m] bumper gap ahead of the ego it keeps until the cut-in
    cut_in_speed_ratio: float = 0.9  # [-] after the cut-in it settles at this times its speed
    cut_in_lateral_time_s: float = 0.4  # [s] lateral time constant of the lane change (sharp)

    # --- scripted leader (the stress suite's hard-brake and cut-out events) --------------------------
    lead_gap_m: float | None = None  # [m] bumper gap of a scripted leader ahead of the ego in its lane; None = none
    lead_speed: float = 10.0  # [m/s] the speed it holds (behind slower traffic it follows as IDM) until its event
    lead_free_gap_m: float = 60.0  # [m] bumper gap kept free of random traffic in front of it at spawn
    lead_brake_time_s: float | None = None  # [s] when it brakes to a stop; None = it does not
    lead_brake_decel: float = 8.0  # [m/s^2] its constant deceleration from then on, down to a standstill
    lead_cut_out_gap_m: float | None = None  # [m] it changes lane when its bumper gap to a stopped car ahead in
    # its lane falls to this (revealing the stopped car to the ego); None = it does not
    lead_cut_out_lateral_time_s: float = 0.6  # [s] lateral time constant of that lane change

    # --- long vehicles -----------------------------------------------------------------------------
    n_trucks: int = 0  # [-] of the n_traffic moving vehicles, this many are slow long vehicles
    truck_length_range: tuple[float, float] = (12.0, 16.0)  # [m] their lengths, uniform
    truck_width: float = 2.5  # [m]
    truck_speed_range: tuple[float, float] = (6.0, 9.0)  # [m/s] their desired (and initial) speeds, uniform

    # --- episode ends and observation --------------------------------------------------------------
    end_on_collision: bool = True  # False: keep going through collisions (diagnostics, "ghost" ego)
    max_observed: int = 24  # [-] traffic rows in the observation array

    def __post_init__(self) -> None:
        _validate(self)

    # --- derived -----------------------------------------------------------------------------------
    @property
    def substeps(self) -> int:
        """Physics substeps per policy step."""
        return int(round(self.sim_frequency * self.dt))

    @property
    def max_steps(self) -> int:
        """Policy steps until truncation."""
        return int(math.ceil(self.duration_s / self.dt - 1e-9))

    # --- serialisation -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON/YAML-friendly dict (tuples become lists)."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenarioConfig:
        """Inverse of ``to_dict``; an unknown key raises ``ConfigError``."""
        return cls(**coerce_fields(dict(data)))


def coerce_fields(values: dict[str, Any]) -> dict[str, Any]:
    """Turn YAML/JSON values (lists, dicts) into the field types; unknown keys raise ``ConfigError``."""
    names = {f.name for f in dataclasses.fields(ScenarioConfig)}
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"unknown scenario setting {key!r}; allowed: {', '.join(sorted(names))}")
        if key == "vehicle" and isinstance(value, dict):
            value = VehicleGeometry(**value)
        elif key in ("traffic_speed_range", "recycle_slot_m", "lane_widths", "truck_length_range",
                     "truck_speed_range") and value is not None:
            value = tuple(float(v) for v in value)
        elif key == "road_curvature" and value is not None:
            value = tuple((float(s), float(k)) for s, k in value)
        elif key in ("lane_starts", "lane_ends") and value is not None:
            value = tuple((int(j), float(s)) for j, s in value)
        elif key == "obstacle_rows" and value is not None:
            value = tuple((float(s), tuple(int(j) for j in lanes)) for s, lanes in value)
        out[key] = value
    return out


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _validate(c: ScenarioConfig) -> None:
    def bad(name: str, why: str) -> ConfigError:
        return fail(f"scenario.{name}", getattr(c, name), why)

    check_fields(c, "scenario")
    check_vehicle(c.vehicle, "scenario.vehicle")
    if c.simulator not in SIMULATORS:
        raise bad("simulator", f"allowed: {', '.join(SIMULATORS)}")
    if (c.simulator == "replay") != (c.scenario_file is not None):
        raise bad("scenario_file", "a replay needs a scenario file, and only a replay reads one")
    if (c.simulator == "interactive") != (c.scenario_dir is not None):
        raise bad("scenario_dir", "the interactive backend needs a scenario folder, and only it reads one")
    if not isinstance(c.reactive, bool):
        raise bad("reactive", "allowed: true, false")
    if c.reactive and c.simulator != "replay":
        raise bad("reactive", "only a replay's recorded traffic can react (simulator: replay)")
    if c.lane_widths is not None:
        if len(c.lane_widths) != c.n_lanes:
            raise bad("lane_widths", f"must be n_lanes = {c.n_lanes} widths [m], or null")
    steps = c.sim_frequency * c.dt
    if steps < 1 - 1e-9 or abs(steps - round(steps)) > 1e-6:
        raise bad("sim_frequency", f"must be a multiple of 1/dt = {1 / c.dt:g} Hz")
    if not (isinstance(c.ego_start_lane, int) and 0 <= c.ego_start_lane < c.n_lanes):
        raise bad("ego_start_lane", f"must be a lane id in 0..{c.n_lanes - 1}")
    if c.ego_initial_speed > c.v_max:
        raise bad("ego_initial_speed", f"must not exceed v_max = {c.v_max}")
    if not c.recycle_ahead_m > c.recycle_slot_m[1]:
        raise bad("recycle_ahead_m", f"must be more than the far end of recycle_slot_m ({c.recycle_slot_m[1]} m)")
    if c.cut_in_time_s is not None:
        if not (isinstance(c.cut_in_lane, int) and 0 <= c.cut_in_lane < c.n_lanes
                and abs(c.cut_in_lane - c.ego_start_lane) == 1):
            raise bad("cut_in_lane", "must be a lane next to ego_start_lane")
    if c.lead_gap_m is not None:
        if c.cut_in_time_s is not None:
            raise bad("lead_gap_m", "a scripted leader and a scripted cut-in do not go together")
    if not isinstance(c.n_trucks, int) or not 0 <= c.n_trucks <= c.n_traffic:
        raise bad("n_trucks", "must be an integer in 0..n_traffic")
    if c.n_trucks and c.simulator != "highway":
        raise bad("n_trucks", "long vehicles and scripted leaders run on the highway simulator only")
    if c.lead_gap_m is not None and c.simulator != "highway":
        raise bad("lead_gap_m", "long vehicles and scripted leaders run on the highway simulator only")
    narrowest = min(c.lane_widths) if c.lane_widths is not None else c.lane_width
    if not narrowest > c.vehicle.width:
        raise fail("scenario.vehicle.width", c.vehicle.width,
                   f"must be narrower than the narrowest lane ({narrowest:g} m)")
    if not c.truck_width < c.lane_width:
        raise bad("truck_width", f"must be narrower than a lane ({c.lane_width:g} m)")
    _validate_road(c, bad)
    for s, lanes in c.obstacle_rows:
        if not all(isinstance(j, int) and 0 <= j < c.n_lanes for j in lanes) or not lanes:
            raise bad("obstacle_rows", f"each row's lanes must be lane ids in 0..{c.n_lanes - 1}")
        if not math.isfinite(s):
            raise bad("obstacle_rows", "each row's s must be finite")


MAX_CURVATURE = 1.0 / 50.0  # [1/m] the sharpest bend a road may have (a 50 m radius)


def _validate_road(c: ScenarioConfig, bad) -> None:
    """Curvature breakpoints and lane topology."""
    knots = c.road_curvature
    if knots:
        s = [k[0] for k in knots]
        if any(b <= a for a, b in zip(s, s[1:])):
            raise bad("road_curvature", "the breakpoints' s must increase")
        if any(not abs(k) <= MAX_CURVATURE for _, k in knots):
            raise bad("road_curvature", f"each curvature must be within +-{MAX_CURVATURE:g} 1/m (a 50 m radius)")
        if c.simulator not in ("highway", "sumo"):
            raise bad("road_curvature", "curved roads run on the highway and sumo simulators (simulator: highway, "
                                        "sumo)")
    outer = {0, c.n_lanes - 1}
    for name in ("lane_starts", "lane_ends"):
        rows = getattr(c, name)
        lanes = [j for j, _ in rows]
        if any(j not in outer for j in lanes) or len(set(lanes)) != len(lanes):
            raise bad(name, f"each entry is (lane, s) for a different outer lane: 0 or {c.n_lanes - 1}")
        if rows and c.simulator not in ("highway", "sumo", "highway-env"):
            raise bad(name, "lanes that begin or end run on the highway and sumo simulators (simulator: highway, "
                            "sumo; a stock highway-env environment brings its own)")
        if rows and c.n_lanes < 2:
            raise bad(name, "a road of one lane cannot lose it")
        if rows and c.recycle:
            raise bad("recycle", "must be false on a road whose lanes begin or end (recycled traffic could land "
                                 "where a lane is not)")
    starts, ends = dict(c.lane_starts), dict(c.lane_ends)
    for j in set(starts) & set(ends):
        if not starts[j] < ends[j]:
            raise bad("lane_ends", f"lane {j} must end after it begins (s = {starts[j]:g} m)")
    if not starts.get(c.ego_start_lane, -math.inf) <= 0.0 < ends.get(c.ego_start_lane, math.inf):
        raise bad("ego_start_lane", "the ego must start (at s = 0) in a lane that is there")
    if set(ends) == set(range(c.n_lanes)):
        raise bad("lane_ends", "at least one lane must go on")


# Bounds of every numeric setting (tendency.validation); the rules between fields are in _validate.
register(ScenarioConfig, {
    "duration_s": Bound(gt=0, le=3600, unit="s"),
    "dt": Bound(gt=0, le=1, unit="s"),
    "sim_frequency": count(1, 1000, "Hz"),
    "n_lanes": count(1, 20),
    "lane_width": Bound(gt=0, le=10, unit="m"),
    "route_length": positive("m"),
    "lane_widths": Bound(gt=0, le=10, items=True, optional=True, unit="m", null_means="every lane lane_width wide"),
    "ego_start_lane": count(0, 19),
    "ego_initial_speed": Bound(ge=0, le=100, unit="m/s"),
    "ego_desired_speed": Bound(gt=0, le=100, unit="m/s"),  # the planner's desired speed, which must be > 0
    "v_max": Bound(gt=0, le=100, unit="m/s"),
    "max_steer": Bound(gt=0, lt=1.5708, unit="rad"),
    "max_accel": positive("m/s^2"),
    "max_decel": positive("m/s^2"),
    "n_traffic": count(0, 1000),
    "traffic_ahead_m": positive("m"),
    "traffic_behind_m": non_negative("m"),
    "traffic_speed_range": Bound(gt=0, le=100, pair=True, unit="m/s"),
    "spawn_gap_factor": positive(),
    "ego_free_gap_m": non_negative("m"),
    "recycle_behind_m": positive("m"),
    "recycle_ahead_m": positive("m"),
    "recycle_slot_m": non_negative("m", pair=True),
    "obstacle_jitter_m": non_negative("m"),
    "standstill_speed": non_negative("m/s"),
    "standstill_time_s": positive("s"),
    "standstill_block_range_m": non_negative("m"),
    "cut_in_time_s": positive("s", optional=True, null_means="no cut-in"),
    "cut_in_lane": count(0, 19),
    "cut_in_gap_m": non_negative("m"),
    "cut_in_speed_ratio": Bound(gt=0, le=1.5),
    "cut_in_lateral_time_s": positive("s"),
    "lead_gap_m": non_negative("m", optional=True, null_means="no scripted leader"),
    "lead_speed": Bound(ge=0, le=100, unit="m/s"),
    "lead_free_gap_m": non_negative("m"),
    "lead_brake_time_s": non_negative("s", optional=True, null_means="it does not brake"),
    "lead_brake_decel": positive("m/s^2"),
    "lead_cut_out_gap_m": positive("m", optional=True, null_means="it does not cut out"),
    "lead_cut_out_lateral_time_s": positive("s"),
    "n_trucks": count(0, 1000),
    "truck_length_range": Bound(gt=0, le=30, pair=True, unit="m"),
    "truck_width": Bound(gt=0, le=5, unit="m"),
    "truck_speed_range": Bound(gt=0, le=100, pair=True, unit="m/s"),
    "max_observed": count(0, 1000),
})
