"""The simulator seam: what :class:`~tendency.scenarios.env.DrivingEnv` needs of a simulated world.

``DrivingEnv`` owns everything backend-independent (spaces, the scene, exact collision and road checks,
episode ends); a backend only moves the vehicles and reports their states in Frenet coordinates. Three
backends implement :class:`Simulator`, chosen by ``ScenarioConfig.simulator``:

- ``highway``: :class:`~tendency.scenarios.highway.HighwaySimulator`, highway-env's IDM/MOBIL traffic;
- ``sumo``: :class:`~tendency.scenarios.sumo.SumoSimulator`, SUMO's car-following and lane-change models,
  run in-process through libsumo (the ``tendency[sumo]`` extra);
- ``replay``: :class:`~tendency.scenarios.replay.ReplaySimulator`, recorded traffic of a CommonRoad scenario
  (the ``tendency[commonroad]`` extra), non-reactive;
- ``highway-env``: :class:`~tendency.scenarios.stock_highway.StockHighwaySimulator`, a stock highway-env
  environment (``highway-v0``) with its own traffic, reward and termination.
- ``interactive``: :class:`~tendency.scenarios.interactive.InteractiveSimulator`, a folder of CommonRoad's
  interactive benchmark: SUMO drives its traffic, reacting to the ego, and the ego has a goal region.

The backends are imported on use, so that a missing optional extra only matters to the run that asks for it.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

import numpy as np

from tendency.perception.scene import LaneMap
from tendency.scenarios.config import ScenarioConfig


class Simulator(Protocol):
    """A simulated world for one :class:`ScenarioConfig`, seen in Frenet coordinates.

    Traffic rows of :meth:`traffic_states`, :meth:`traffic_sizes`, ``traffic_ids`` and ``traffic_static``
    are aligned; their number may change from step to step (a replay's vehicles enter and leave the
    recording), ids are stable over an episode.
    """

    lane_map: LaneMap  # the road, as the ego perceives it
    x_start: float  # [m] smallest s any vehicle can have in an episode (the observation's bound)
    x_end: float  # [m] largest s
    traffic_ids: np.ndarray  # (n,) int
    traffic_static: np.ndarray  # (n,) bool: stationary obstacles
    traffic_crashes: int  # traffic vehicles that collided among themselves this episode

    def reset(self, rng: np.random.Generator, options: dict[str, Any] | None = None) -> None:
        """Start an episode; all randomness is drawn from ``rng`` (``options``: backend-specific choices)."""

    @property
    def time(self) -> float:
        """[s] simulated since reset."""

    def apply_control(self, v_command: float, delta_f: float) -> None:
        """Set the ego's plant inputs for the next step from the planner's ``[v, delta_f]``."""

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        """Set raw plant inputs (clipped to the plant's limits); returns the ``(accel, steering)`` applied."""

    def advance(self) -> None:
        """One policy step of the world."""

    def ego_state(self) -> np.ndarray:
        """(4,) ego ``[s, d, heading, speed]``."""

    def traffic_states(self) -> np.ndarray:
        """(n, 4) traffic ``[s, d, heading, speed]``."""

    def traffic_sizes(self) -> np.ndarray:
        """(n, 2) traffic ``[length, width]`` [m]."""

    def cut_in_event(self) -> dict[str, float] | None:
        """When (``time_s``), from which bumper gap (``gap_m``) and at which closing speed
        (``closing_speed_mps``) the scenario's scripted cut-in started; None if it has none or it has not
        started."""

    def close(self) -> None:
        """Release what the backend holds (a SUMO simulation); the simulator may be reset again afterwards."""


def uniform_lane_map(config: ScenarioConfig) -> LaneMap:
    """The road of ``config``: ``n_lanes`` lanes of ``lane_width`` (or of ``lane_widths``), lane 0's centre at
    ``d = 0``, with its curvature and the lanes that begin or end."""
    extras = road_topology(config)
    if config.lane_widths is not None:
        lanes = LaneMap.from_widths(config.lane_widths, right_edge=-config.lane_widths[0] / 2.0,
                                    route_length=config.route_length)
        return dataclasses.replace(lanes, **extras) if extras else lanes
    return LaneMap(n_lanes=config.n_lanes, lane_width=config.lane_width, right_edge=-config.lane_width / 2.0,
                   route_length=config.route_length, **extras)


def road_topology(config: ScenarioConfig) -> dict[str, Any]:
    """The lane map's ``curvature`` and ``extents`` fields of ``config`` (empty for a straight road of whole lanes)."""
    extras: dict[str, Any] = {}
    if config.road_curvature:
        extras["curvature"] = tuple(config.road_curvature)
    if config.lane_starts or config.lane_ends:
        starts, ends = dict(config.lane_starts), dict(config.lane_ends)
        extras["extents"] = tuple((starts.get(j, -math.inf), ends.get(j, math.inf)) for j in range(config.n_lanes))
    return extras
