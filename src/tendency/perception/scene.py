"""Typed records of what the ego perceives: the scene ``s^f`` and the lane map ``H_D``.

Frenet coordinates throughout: ``s`` along the road [m], ``d`` lateral [m], positive to the left;
heading [rad] relative to the road direction, positive to the left (counter-clockwise).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Column order of a vehicle state row, shared by every array of vehicle states in the project.
S, D, HEADING, SPEED = 0, 1, 2, 3
STATE_DIM = 4


@dataclass(frozen=True)
class LaneMap:
    """The lane map ``H_D`` of a straight multi-lane road.

    Lane 0 is the rightmost lane; lane ``n_lanes - 1`` the leftmost. Lane ``j``'s centre line is at
    ``d = right_edge + (j + 0.5) * lane_width``.
    """

    n_lanes: int = 3
    lane_width: float = 3.5  # [m]
    right_edge: float = -1.75  # d of the road's right edge [m]
    route_length: float = 2000.0  # s at which the route ends [m]

    @property
    def left_edge(self) -> float:
        return self.right_edge + self.n_lanes * self.lane_width

    @property
    def centres(self) -> np.ndarray:
        """Lane centre lines' d [m], index = lane id."""
        return self.right_edge + (np.arange(self.n_lanes) + 0.5) * self.lane_width

    def lane_of(self, d: float | np.ndarray) -> np.ndarray | int:
        """Lane id containing lateral position ``d``, clipped to the road's lanes."""
        j = np.floor((np.asarray(d) - self.right_edge) / self.lane_width).astype(int)
        j = np.clip(j, 0, self.n_lanes - 1)
        return int(j) if j.ndim == 0 else j


@dataclass(frozen=True)
class Scene:
    """A snapshot ``s^f``: ego and traffic states, plus the lane map.

    ``traffic`` has one row per traffic vehicle, columns ``[s, d, heading, speed]``; ``traffic_ids``
    are stable ids (the same vehicle keeps its id over an episode, even when it is recycled ahead).
    """

    time: float  # [s] since the episode began
    ego: np.ndarray  # shape (4,): [s, d, heading, speed]
    traffic: np.ndarray  # shape (n, 4)
    lane_map: LaneMap
    traffic_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # shape (n,)
    ego_control: np.ndarray = field(default_factory=lambda: np.zeros(2))  # last applied [v, delta_f]
    # (n, 2) [length, width] [m] of each traffic vehicle, aligned with ``traffic``; None: every vehicle has the
    # default geometry (read it through :meth:`traffic_sizes`)
    traffic_size: np.ndarray | None = None

    def traffic_sizes(self, default_length: float, default_width: float) -> np.ndarray:
        """(n, 2) [length, width] [m] of every traffic vehicle (the defaults where the scene has no sizes)."""
        if self.traffic_size is not None:
            return np.asarray(self.traffic_size, dtype=float).reshape(-1, 2)
        return np.tile([float(default_length), float(default_width)], (self.traffic.shape[0], 1))

    @property
    def ego_lane(self) -> int:
        return int(self.lane_map.lane_of(self.ego[D]))
