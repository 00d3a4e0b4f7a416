"""The curvilinear frame of a curved road: world ``(x, y)`` <-> road ``(s, d)`` through CommonRoad's curvilinear
coordinate system (``commonroad-clcs``, its C++ ``CurvilinearCoordinateSystem``).

Everything that drives on a road works in ``(s, d)``: the simulator's vehicles, the scene, the planner. A straight
road's frame is the world's; a curved road's (``LaneMap.curvature``) is this one. Its reference line is lane 0's
centre line, built here by integrating the curvature profile; the world frame is where the collision geometry
is exact (boxes are rectangles there, not in ``(s, d)``) and where plots draw the real road.

The package is installed without its dependencies (``pip install --no-deps commonroad-clcs``): every release
requires a ``commonroad-io`` that pins protobuf 3.20, which TensorBoard and Ray refuse, and only the compiled
coordinate system is used here, which needs numpy alone.
"""
from __future__ import annotations

import numpy as np

from tendency.errors import ConfigError
from tendency.perception.scene import LaneMap

STEP_M = 0.5  # [m] spacing of the reference line's polyline
PROJECTION_DOMAIN_M = 30.0  # [m] how far either side of the reference line points may be projected
INSTALL_HINT = "pip install --no-deps commonroad-clcs==2025.2.0"


def _pycrccosy():
    try:
        import commonroad_clcs.pycrccosy as pycrccosy
    except ImportError as exc:  # pragma: no cover - the set-up installs it
        raise ConfigError(f"scenario.road_curvature: a curved road needs CommonRoad's curvilinear frame; "
                          f"install it with `{INSTALL_HINT}`") from exc
    return pycrccosy


def reference_line(lane_map: LaneMap, s_start: float, s_end: float, step: float = STEP_M
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(s, xy, theta)``: the reference line of ``lane_map`` from ``s_start`` to ``s_end`` sampled every
    ``step`` metres -- its points (n, 2) and tangent angles [rad], placed so that ``s = 0`` is the world's origin
    and the line leaves it along +x."""
    n = int(np.ceil((s_end - s_start) / step)) + 1
    s = s_start + step * np.arange(n)
    kappa = np.asarray(lane_map.curvature_at(s), dtype=float)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * step)])
    mid = 0.5 * (theta[1:] + theta[:-1])  # each chord's direction: the exact arc's on a constant curvature
    chord = step * np.sinc(0.5 * np.diff(theta) / np.pi)  # chord length of an arc of length `step`
    xy = np.zeros((n, 2))
    xy[1:, 0] = np.cumsum(chord * np.cos(mid))
    xy[1:, 1] = np.cumsum(chord * np.sin(mid))
    origin = np.array([np.interp(0.0, s, xy[:, 0]), np.interp(0.0, s, xy[:, 1])])
    turn = -float(np.interp(0.0, s, theta))
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    return s, (xy - origin) @ rotation.T, theta + turn


class CurvilinearFrame:
    """World <-> road coordinates of a (curved) road, ``s`` measured as the lane map measures it."""

    def __init__(self, lane_map: LaneMap, s_start: float, s_end: float, step: float = STEP_M) -> None:
        pycrccosy = _pycrccosy()
        self.lane_map = lane_map
        self.s, self.xy, self.theta = reference_line(lane_map, s_start, s_end, step)
        self.s_start = float(s_start)
        self._clcs = pycrccosy.CurvilinearCoordinateSystem(self.xy, PROJECTION_DOMAIN_M, 0.1, 1e-4)
        # the library measures s from its polyline's first point; the polyline's s is the chords' sum
        self._offset = self.s_start - float(self._clcs.convert_to_curvilinear_coords(*self.xy[0])[0])
        self._length = float(self._clcs.length()) - 1e-6
        self._lateral = PROJECTION_DOMAIN_M - 1.0  # [m] inside the domain, whatever the library's rounding

    def theta_at(self, s: float | np.ndarray) -> float | np.ndarray:
        """Tangent angle [rad] of the reference line at ``s``."""
        value = np.interp(s, self.s, self.theta)
        return float(value) if np.ndim(value) == 0 else value

    def to_world(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(n, 2) world points of road coordinates ``s``, ``d`` (n,)."""
        pts = np.column_stack([np.atleast_1d(s) - self._offset, np.atleast_1d(d)]).astype(float)
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        # the library aborts the process (a C++ exception in a parallel loop) for a point outside its projection
        # domain: nothing on the road is, so such a point is held at the domain's border (it is far from anything
        # a contact check could involve)
        pts[:, 0] = np.clip(pts[:, 0], 0.0, self._length)
        pts[:, 1] = np.clip(pts[:, 1], -self._lateral, self._lateral)
        return np.asarray(self._clcs.convert_list_of_points_to_cartesian_coords(pts, 1), dtype=float).reshape(-1, 2)

    def to_road(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) road coordinates ``[s, d]`` of world points ``xy`` (n, 2)."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        inside = np.array([self._clcs.cartesian_point_inside_projection_domain(float(x), float(y)) for x, y in pts])
        if not inside.all():
            raise ValueError(f"{int((~inside).sum())} point(s) outside the road's projection domain "
                             f"({PROJECTION_DOMAIN_M:g} m either side of its reference line)")
        out = np.asarray(self._clcs.convert_list_of_points_to_curvilinear_coords(pts, 1), dtype=float).reshape(-1, 2)
        out[:, 0] += self._offset
        return out

    def boxes_to_world(self, boxes: np.ndarray) -> np.ndarray:
        """(n, 3) ``[x, y, heading]`` in the world of boxes ``[s, d, heading]`` (n, 3) in road coordinates: the
        centre mapped, the heading turned by the reference line's tangent at ``s``."""
        boxes = np.asarray(boxes, dtype=float).reshape(-1, 3)
        out = np.empty_like(boxes)
        out[:, :2] = self.to_world(boxes[:, 0], boxes[:, 1])
        out[:, 2] = boxes[:, 2] + np.asarray(self.theta_at(boxes[:, 0]))
        return out
