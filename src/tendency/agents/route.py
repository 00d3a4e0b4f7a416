"""A route for the tendency: a goal lane to be in by a deadline, and where along the road the plan should end.

A planning problem with a goal region (CommonRoad's interactive benchmark) asks for more than a tendency: the ego
must be in the goal's lane when it gets there, and at the goal's time. :class:`Route` leaves the tendency free
to choose lanes while there is time to come back, and narrows the choice as the deadline nears: with ``t_left``
seconds to go, only lanes from which the goal lane is at most ``floor(t_left / lane_change_s)`` lane changes away
may be committed to, so a tendency pointing further away is held at the band's edge, and in the last
``lane_change_s`` the goal lane is the only one. The band is a rule of the route, not of the network: a learned
tendency drives the same way it was trained and the route overrides it only where the goal would be lost.

While the goal lane is mandatory and taken beside the ego, the targets stay behind its traffic
(:func:`behind_lane_traffic`), so the ego drops back into the gap rather than wait for one.

``terminal_s(scene, horizon_s) -> s`` (optional, e.g. :class:`tendency.scenarios.interactive.GoalReference`)
sets every lane's terminal target along the road, as the MPC baseline's on the same goal, so the ego arrives on
the goal's schedule and the two differ in lane choice only (the NLP's following rows hold it behind the leaders);
its attribute ``d`` (optional) moves the goal lane's terminal target sideways (a goal region that is not centred
on its lane).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

LANE_CHANGE_S = 5.0  # [s] allowed per lane change still to make: finding a gap and crossing the lane line


def behind_lane_traffic(scene, lane: int, horizon_s: float, gap_m: float, ego_length: float) -> float | None:
    """[m] the furthest ``s`` the ego may plan to reach ``horizon_s`` ahead to slot into ``lane`` behind its
    traffic: ``gap_m`` (bumper to bumper) behind where the nearest car of that lane that is not already behind the
    ego (its centre ahead of the ego's rear) will be at constant speed; None when no such car is there, or when the
    ego is in that lane already (its own following rows hold it). A mandatory lane change whose lane is taken
    beside the ego (a car alongside or just ahead, closer than the following distance) is deferred by the
    planner until the gap opens; aiming behind that car opens it instead of waiting for it."""
    if scene.ego_lane == lane or scene.traffic.shape[0] == 0:
        return None
    traffic = np.asarray(scene.traffic, dtype=float)
    in_lane = np.asarray(scene.lane_map.lane_of(traffic[:, 1])) == lane
    lengths = scene.traffic_sizes(ego_length, 0.0)[:, 0]
    ahead = in_lane & (traffic[:, 0] > float(scene.ego[0]) - 0.5 * ego_length)
    if not ahead.any():
        return None
    k = int(np.flatnonzero(ahead)[np.argmin(traffic[ahead, 0])])
    end = traffic[k, 0] + max(traffic[k, 3], 0.0) * horizon_s
    return float(end - gap_m - 0.5 * (lengths[k] + ego_length))


@dataclass(frozen=True)
class Route:
    """A goal lane to reach by ``deadline_s`` (scene time [s]; ``goal_lane`` None: any lane, a goal without a
    position), and an optional schedule along the road."""

    goal_lane: int | None
    deadline_s: float = 0.0
    lane_change_s: float = LANE_CHANGE_S
    terminal_s: Callable[[Any, float], float] | None = None

    def __post_init__(self) -> None:
        if self.goal_lane is not None and self.goal_lane < 0:
            raise ValueError(f"goal_lane must be >= 0, got {self.goal_lane}")
        if not (math.isfinite(self.deadline_s) and self.lane_change_s > 0):
            raise ValueError(f"deadline_s must be finite and lane_change_s > 0, got {self.deadline_s}, "
                             f"{self.lane_change_s}")

    def lane_band(self, time_s: float, n_lanes: int) -> tuple[int, int]:
        """The lanes (lowest, highest) the ego may commit to at ``time_s``: the goal lane and those at most as many
        lane changes from it as the time left allows (every lane without a goal lane)."""
        if self.goal_lane is None:
            return 0, n_lanes - 1
        goal = min(self.goal_lane, n_lanes - 1)
        spare = int(max(self.deadline_s - time_s, 0.0) // self.lane_change_s)
        return max(goal - spare, 0), min(goal + spare, n_lanes - 1)

    def mandatory(self, time_s: float, n_lanes: int) -> bool:
        """The goal lane is the only one left (the deadline is less than a lane change away)."""
        if self.goal_lane is None:
            return False
        lowest, highest = self.lane_band(time_s, n_lanes)
        return lowest == highest

    def apply_targets(self, scene, targets: np.ndarray, horizon_s: float, *, gap_m: float,
                      ego_length: float) -> np.ndarray:
        """``targets`` (m, 3) of the lanes with the schedule's ``s``, no further than behind the goal lane's traffic
        while the goal lane is mandatory and not yet reached (:func:`behind_lane_traffic`, ``gap_m`` the following
        distance), and the goal lane's ``d`` moved to the schedule's ``d`` where it has one (a copy)."""
        targets = np.array(targets, dtype=float)
        if self.terminal_s is not None:
            targets[:, 0] = float(self.terminal_s(scene, horizon_s))
        if self.mandatory(float(scene.time), targets.shape[0]):
            cap = behind_lane_traffic(scene, min(self.goal_lane, targets.shape[0] - 1), horizon_s, gap_m, ego_length)
            if cap is not None:
                targets[:, 0] = np.minimum(targets[:, 0], cap)
        d = getattr(self.terminal_s, "d", None)
        if d is not None and self.goal_lane is not None:
            targets[min(self.goal_lane, targets.shape[0] - 1), 1] = float(d)
        return targets
