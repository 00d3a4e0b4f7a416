"""A route for the tendency: a goal lane to be in by a deadline, and where along the road the plan should end.

A planning problem with a goal region (CommonRoad's interactive benchmark) asks for more than a tendency: the ego
must be in the goal's lane when it gets there, and at the goal's time. :class:`Route` leaves the tendency free
to choose lanes while there is time to come back, and narrows the choice as the deadline nears: with ``t_left``
seconds to go, only lanes from which the goal lane is at most ``floor(t_left / lane_change_s)`` lane changes away
may be committed to, so a tendency pointing further away is held at the band's edge, and in the last
``lane_change_s`` the goal lane is the only one. The band is a rule of the route, not of the network: a learned
tendency drives the same way it was trained and the route overrides it only where the goal would be lost.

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

    def apply_targets(self, scene, targets: np.ndarray, horizon_s: float) -> np.ndarray:
        """``targets`` (m, 3) of the lanes with the schedule's ``s`` and the goal lane's ``d`` moved to the
        schedule's ``d`` where it has one (a copy)."""
        targets = np.array(targets, dtype=float)
        if self.terminal_s is not None:
            targets[:, 0] = float(self.terminal_s(scene, horizon_s))
        d = getattr(self.terminal_s, "d", None)
        if d is not None and self.goal_lane is not None:
            targets[min(self.goal_lane, targets.shape[0] - 1), 1] = float(d)
        return targets
