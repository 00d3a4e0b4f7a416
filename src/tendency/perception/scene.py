"""Typed records of what the ego perceives: the scene ``s^f`` and the lane map ``H_D``.

Frenet coordinates throughout: ``s`` along the road [m], ``d`` lateral [m], positive to the left;
heading [rad] relative to the road direction, positive to the left (counter-clockwise).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

# Column order of a vehicle state row, shared by every array of vehicle states in the project.
S, D, HEADING, SPEED = 0, 1, 2, 3
STATE_DIM = 4


@dataclass(frozen=True)
class LaneMap:
    """The lane map ``H_D`` of a multi-lane road, in the road's curvilinear frame.

    Lane 0 is the rightmost lane; lane ``n_lanes - 1`` the leftmost. With uniform lanes (``lane_widths`` None)
    lane ``j``'s centre line is at ``d = right_edge + (j + 0.5) * lane_width``. A recorded road has lanes of
    their own widths: ``lane_widths`` (right to left) then places the boundaries, and ``lane_width`` is their
    mean, for the consumers that take one width (:meth:`uniform_width`).

    A curved road (``curvature``: ``(s, kappa)`` breakpoints of its reference line, lane 0's centre line, linearly
    interpolated and constant beyond the first and last; kappa > 0 turns left) keeps these lanes: ``s`` and ``d``
    are then curvilinear coordinates along that line (:mod:`tendency.curvilinear`). A lane that begins or ends
    (an on-ramp's acceleration lane, a lane drop) has its ``extents``: per lane ``(s_begin, s_end)``, infinite
    where it does not.

    Lanes whose width changes along the road (a recorded map: lanelet bounds are drawn, not generated) have a
    ``boundary_profile``: rows ``(s, b_0, ..., b_m)``, the lane boundaries' ``d`` at ``s`` (right edge first),
    linearly interpolated and constant beyond the first and last row. ``right_edge`` and ``lane_widths`` are then
    the road's typical geometry; :meth:`local` is the road as it is around one place (the map a scene carries),
    :meth:`edges_at` its edges anywhere (the off-road judgement).
    """

    n_lanes: int = 3
    lane_width: float = 3.5  # [m]
    right_edge: float = -1.75  # d of the road's right edge [m]
    route_length: float = 2000.0  # s at which the route ends [m]
    lane_widths: tuple[float, ...] | None = None  # [m] each lane's own width, lane 0 first; None = uniform
    curvature: tuple[tuple[float, float], ...] | None = None  # (s [m], kappa [1/m]) breakpoints; None = straight
    extents: tuple[tuple[float, float], ...] | None = None  # per lane (s_begin, s_end) [m]; None = every lane whole
    # rows (s [m], b_0, ..., b_m [m]): the lane boundaries along the road; None = the same everywhere
    boundary_profile: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self) -> None:
        if self.lane_widths is not None and len(self.lane_widths) != self.n_lanes:
            raise ValueError(f"lane_widths has {len(self.lane_widths)} entries for {self.n_lanes} lanes")
        if self.extents is not None and len(self.extents) != self.n_lanes:
            raise ValueError(f"extents has {len(self.extents)} entries for {self.n_lanes} lanes")
        if self.boundary_profile is not None:
            rows = np.asarray(self.boundary_profile, dtype=float)
            if rows.ndim != 2 or rows.shape[1] != self.n_lanes + 2 or rows.shape[0] < 1:
                raise ValueError(f"boundary_profile rows must be (s, {self.n_lanes + 1} boundaries)")
            if np.any(np.diff(rows[:, 0]) <= 0) or np.any(np.diff(rows[:, 1:], axis=1) <= 0):
                raise ValueError("boundary_profile: s must increase down the rows and the boundaries right to left")

    # --- lanes that change width along the road ----------------------------------------------------------
    @property
    def varying_width(self) -> bool:
        """Whether the lanes' boundaries change along the road."""
        return self.boundary_profile is not None

    @functools.cached_property
    def _profile(self) -> tuple[np.ndarray, np.ndarray]:
        rows = np.asarray(self.boundary_profile, dtype=float)
        return rows[:, 0].copy(), rows[:, 1:].copy()

    def boundaries_at(self, s: float | np.ndarray) -> np.ndarray:
        """The lane boundaries' ``d`` [m] at ``s``: (m + 1,) for one ``s``, (k, m + 1) for k of them."""
        if self.boundary_profile is None:
            b = self.boundaries
            return b.copy() if np.ndim(s) == 0 else np.tile(b, (np.size(s), 1))
        knots, bounds = self._profile
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.stack([np.interp(s_arr, knots, bounds[:, i]) for i in range(bounds.shape[1])], axis=1)
        return out[0] if np.ndim(s) == 0 else out

    def edges_at(self, s: float | np.ndarray) -> tuple[np.ndarray | float, np.ndarray | float]:
        """Right and left road edge [m] at ``s`` (scalars for one ``s``)."""
        if self.boundary_profile is None:
            return (self.right_edge, self.left_edge) if np.ndim(s) == 0 else (
                np.full(np.shape(s), self.right_edge), np.full(np.shape(s), self.left_edge))
        b = self.boundaries_at(s)
        return (float(b[0]), float(b[-1])) if np.ndim(s) == 0 else (b[:, 0], b[:, -1])

    def local(self, s: float, behind: float = 0.0, ahead: float = 0.0) -> LaneMap:
        """The road as it is at ``s``, with no profile: the lanes' boundaries there, and the road's edges the
        narrowest they are from ``s - behind`` to ``s + ahead``, so that a plan over that stretch that keeps to
        the map keeps to the road. A map without a profile is itself."""
        if self.boundary_profile is None:
            return self
        b = self.boundaries_at(float(s))
        lo, hi = float(s) - behind, float(s) + ahead
        if hi > lo:
            knots, bounds = self._profile
            stretch = np.vstack([bounds[(knots > lo) & (knots < hi)], self.boundaries_at(np.array([lo, hi]))])
            b[0], b[-1] = stretch[:, 0].max(), stretch[:, -1].min()
            b[1:-1] = np.clip(b[1:-1], b[0] + 1e-3, b[-1] - 1e-3)
        widths = tuple(float(w) for w in np.diff(b))
        return dataclasses.replace(self, lane_widths=widths, lane_width=float(np.mean(widths)),
                                   right_edge=float(b[0]), boundary_profile=None)

    # --- curvature and lane topology -------------------------------------------------------------------
    @property
    def curved(self) -> bool:
        """Whether the road has curvature anywhere."""
        return self.curvature is not None and any(k != 0.0 for _, k in self.curvature)

    def curvature_at(self, s: float | np.ndarray) -> float | np.ndarray:
        """Curvature [1/m] of the reference line at ``s`` (0 on a straight road)."""
        if self.curvature is None:
            return 0.0 if np.ndim(s) == 0 else np.zeros(np.shape(s))
        knots_s, knots_kappa = self._curvature_knots
        value = np.interp(s, knots_s, knots_kappa)
        return float(value) if np.ndim(value) == 0 else value

    @functools.cached_property
    def _curvature_knots(self) -> tuple[np.ndarray, np.ndarray]:
        # built once: every vehicle's every simulation step on a curved road asks for the curvature under it
        knots = np.asarray(self.curvature, dtype=float)
        return knots[:, 0].copy(), knots[:, 1].copy()

    @property
    def has_extents(self) -> bool:
        """Whether some lane begins or ends."""
        return self.extents is not None and any(np.isfinite(b) or np.isfinite(e) for b, e in self.extents)

    def lane_extent(self, lane: int) -> tuple[float, float]:
        """``(s_begin, s_end)`` [m] of ``lane`` (infinite where it does not begin or end)."""
        if self.extents is None:
            return (-math.inf, math.inf)
        return self.extents[lane]

    def lane_exists(self, lane: int | np.ndarray, s: float | np.ndarray) -> bool | np.ndarray:
        """Whether ``lane`` is there at ``s`` (vectorised over both)."""
        if self.extents is None:
            return True if np.ndim(s) == 0 and np.ndim(lane) == 0 else np.ones(np.broadcast(lane, s).shape, bool)
        ext = np.asarray(self.extents, dtype=float)[np.asarray(lane)]
        inside = (np.asarray(s) >= ext[..., 0]) & (np.asarray(s) <= ext[..., 1])
        return bool(inside) if inside.ndim == 0 else inside

    def open_band(self, s_from: float, s_to: float) -> tuple[int, int]:
        """The lanes (lowest, highest) that are there all the way from ``s_from`` to ``s_to``: lanes that begin
        or end are outer lanes, so the rest is one band. The ego's own lane may be outside it (a lane that ends
        ahead): the band says where to go."""
        lo, hi = 0, self.n_lanes - 1
        if self.extents is None:
            return lo, hi
        whole = [b <= s_from and e >= s_to for b, e in self.extents]
        while lo < hi and not whole[lo]:
            lo += 1
        while hi > lo and not whole[hi]:
            hi -= 1
        return lo, hi

    def drivable_edges(self, s_from: float, s_to: float, d_low: float, d_high: float,
                       margin: float = 0.0) -> tuple[float, float]:
        """Right and left road edge [m] for a vehicle spanning ``d_low .. d_high`` that drives from ``s_from`` to
        ``s_to``: an outer lane that is not there all the way is left out, unless the vehicle is in it (then it
        is the lane's end ahead, not its edge, that stops the vehicle) or within ``margin`` of it."""
        right, left = self.right_edge, self.left_edge
        if self.extents is None:
            return right, left
        bounds = self.boundaries
        lo, hi = self.open_band(s_from, s_to)
        for j in range(lo):  # right of the band, outermost first: left out while the vehicle is clear of it
            if d_low >= bounds[j + 1] + margin - 1e-9:
                right = float(bounds[j + 1])
        for j in range(self.n_lanes - 1, hi, -1):
            if d_high <= bounds[j] - margin + 1e-9:
                left = float(bounds[j])
        return right, left

    @classmethod
    def from_widths(cls, widths: tuple[float, ...] | list[float], right_edge: float, route_length: float,
                    boundary_profile: tuple[tuple[float, ...], ...] | None = None) -> LaneMap:
        """A map of lanes with their own widths (right to left); ``lane_width`` is their mean."""
        widths = tuple(float(w) for w in widths)
        return cls(n_lanes=len(widths), lane_width=float(np.mean(widths)), right_edge=float(right_edge),
                   route_length=float(route_length), lane_widths=widths, boundary_profile=boundary_profile)

    @property
    def widths(self) -> np.ndarray:
        """(m,) each lane's width [m], index = lane id."""
        if self.lane_widths is None:
            return np.full(self.n_lanes, float(self.lane_width))
        return np.asarray(self.lane_widths, dtype=float)

    @property
    def boundaries(self) -> np.ndarray:
        """(m + 1,) d of the lane boundaries [m], right edge first: lane ``j`` lies between entries ``j``, ``j + 1``."""
        if self.lane_widths is None:
            return self.right_edge + np.arange(self.n_lanes + 1) * self.lane_width
        return self.right_edge + np.concatenate([[0.0], np.cumsum(self.lane_widths)])

    @property
    def uniform_width(self) -> bool:
        """Whether every lane has the width ``lane_width``."""
        return self.lane_widths is None or bool(np.all(np.asarray(self.lane_widths) == self.lane_width))

    @property
    def left_edge(self) -> float:
        if self.lane_widths is None:
            return self.right_edge + self.n_lanes * self.lane_width
        return float(self.boundaries[-1])

    @property
    def centres(self) -> np.ndarray:
        """Lane centre lines' d [m], index = lane id."""
        if self.lane_widths is None:
            return self.right_edge + (np.arange(self.n_lanes) + 0.5) * self.lane_width
        b = self.boundaries
        return 0.5 * (b[:-1] + b[1:])

    def lane_of(self, d: float | np.ndarray) -> np.ndarray | int:
        """Lane id containing lateral position ``d``, clipped to the road's lanes."""
        if self.lane_widths is None and isinstance(d, float) and math.isfinite(d):  # float64 too
            # one position (every planner step asks for the ego's and its follower's): numpy's floor and clip
            # of a scalar cost more than the arithmetic, and Python floats give the same values
            return min(max(math.floor((float(d) - self.right_edge) / self.lane_width), 0), self.n_lanes - 1)
        if self.lane_widths is None:
            j = np.floor((np.asarray(d) - self.right_edge) / self.lane_width).astype(int)
        else:  # the lane whose [right, left) boundaries hold d
            j = np.searchsorted(self.boundaries, np.asarray(d), side="right") - 1
        j = np.clip(j, 0, self.n_lanes - 1)
        return int(j) if j.ndim == 0 else j


def local_road(lanes: LaneMap, s: float, length: float) -> LaneMap:
    """The lane map a scene carries where lanes change width along the road: the lane lines at the ego's ``s``, the
    road's edges the narrowest they are within a car ``length`` either side, so that a box on the road anywhere
    along its own length is inside them (the NLP holds the edges over its horizon; re-planned every step, the
    plan follows edges that move by centimetres per metre). Narrowed over the planner's whole reach instead, an
    ego beside an edge line where the road narrows ahead would already be outside its plan's edges: no NLP
    solution."""
    return lanes.local(s, behind=length, ahead=length)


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
