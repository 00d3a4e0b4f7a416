"""CommonRoad scenarios of recorded traffic, read into the project's Frenet frame.

:func:`load_recording` reads a CommonRoad XML file (``.xml``, or gzipped ``.xml.gz``) with ``commonroad-io``
(the ``tendency[commonroad]`` extra) and returns a :class:`Recording`: the road as a :class:`LaneMap` with
each lane's own width, and every recorded dynamic obstacle with its own length and width and its
``[s, d, heading, speed]`` at every time step of the window.

The Frenet frame (a highway road, nearly straight: the NGSIM US-101 windows turn by at most 4 degrees):

- **Reference line**: the centre line of a chain of lanelets (a lanelet and its successors): the chain
  the other lanelets run most parallel to (an on-ramp that joins at an angle is never the reference).
  ``s`` is the arc length of a point's projection on it (straight extensions before its start and past
  its end), ``d`` the signed distance, positive to the left; a heading is the orientation minus the
  reference's direction there.
- **Lanes**: lanelets whose centre lines run parallel to the reference (``d`` changes by less than
  ``SAME_LANE_M`` along them; a ramp joining at an angle does not count) and lie at the same ``d`` are one lane,
  whatever their predecessor/successor links; lane 0 is the rightmost. A lane's boundaries are the medians of the ``d``
  of its lanelets' bound vertices, the boundary between neighbours the mean of the two: the road's typical
  geometry. Along the road the boundaries follow the lanelets' bounds (``LaneMap.boundary_profile``: every
  ``PROFILE_STEP_M``, the mean ``d`` of the bound vertices within ``PROFILE_STEP_M`` either side, which smooths a
  recording's digitising jitter; the US-101 lanes change width by 0.3-0.6 m along a window). ``d`` is shifted so
  that lane 0's centre line is at ``d = 0``, as on the generated roads.
- **Road length**: ``route_length`` is where the furthest lanelet ends; the road counts as having all its
  lanes over its whole length (an on-ramp lane that joins part-way is a lane from the start).

The ego's plant is integrated in this frame as on a straight road: with <= 4 degrees over the window, the
curvature terms it leaves out (heading rate ``kappa v`` ~ 0.005 rad/s) are far below the planner's tolerance.
"""
from __future__ import annotations

import functools
import gzip
import io
import math
import pathlib
from dataclasses import dataclass

import numpy as np

from tendency.errors import ConfigError
from tendency.perception.scene import D, HEADING, S, SPEED, LaneMap

SUFFIXES = (".xml", ".xml.gz")
SAME_LANE_M = 1.0  # [m] lanelet centre lines closer than this in d belong to one lane (lanes are >= 3 m wide)
PROFILE_STEP_M = 5.0  # [m] spacing of the lane boundaries' profile along the road, and its smoothing half-window
PROFILE_TOLERANCE_M = 0.01  # [m] a road whose boundaries stay this close to the typical ones has no profile
MIN_PROFILE_WIDTH_M = 1.0  # [m] a lane narrower than this somewhere in the profile: the profile is not used
DESIRED_SPEED_PERCENTILE = 85.0  # [%] the ego's desired speed: the recorded traffic's 85th-percentile speed
# Bounds checked before the file is parsed or arrays are allocated (a recorded highway window is a few MB,
# some hundred vehicles and some hundred time steps):
MAX_XML_BYTES = 64 * 2**20  # [bytes] of XML, read from disk or decompressed from .xml.gz (stopped at the cap)
MAX_TIME_STEPS = 10_000  # time steps of the window (the last time value plus one)
MAX_VEHICLES = 5_000  # recorded dynamic obstacles
MAX_STATE_ROWS = 5_000_000  # vehicles x time steps of the state array (32 bytes each)
_CHUNK = 2**20


@dataclass(frozen=True)
class Recording:
    """A recorded traffic window in Frenet coordinates.

    ``states[i, k]`` is vehicle ``i``'s ``[s, d, heading, speed]`` at time step ``k`` (NaN while it is not in the
    recording); ``ids`` are the scenario's obstacle ids, ascending, and ``sizes`` their ``[length, width]``.
    """

    scenario_id: str
    dt: float  # [s] the recording's time step
    lane_map: LaneMap
    ids: np.ndarray  # (n,) int
    sizes: np.ndarray  # (n, 2) [m]
    states: np.ndarray  # (n, n_steps, 4)

    @property
    def n_steps(self) -> int:
        """Time steps in the window, the first included."""
        return int(self.states.shape[1])

    @property
    def duration_s(self) -> float:
        """[s] from the first time step to the last."""
        return (self.n_steps - 1) * self.dt

    @property
    def present(self) -> np.ndarray:
        """(n, n_steps) bool: which vehicle is in the recording at which step."""
        return np.isfinite(self.states[:, :, S])

    @property
    def tracked(self) -> np.ndarray:
        """Indices (ascending obstacle id) of the vehicles recorded at every step of the window: those an ego
        can replace. Episode ``k`` of a replay takes the ``k``-th."""
        return np.flatnonzero(self.present.all(axis=1))

    @property
    def desired_speed(self) -> float:
        """[m/s] the ego's desired speed: the 85th percentile of every recorded speed, to 0.1 m/s (the
        operating speed of traffic engineering: the speed most drivers keep to)."""
        speeds = self.states[:, :, SPEED][self.present]
        return round(float(np.percentile(speeds, DESIRED_SPEED_PERCENTILE)), 1) if speeds.size else 0.0


def check_scenario_file(path: str | pathlib.Path) -> pathlib.Path:
    """``path`` if it names an existing ``.xml`` or ``.xml.gz`` file; else a one-line ``ConfigError``."""
    path = pathlib.Path(path)
    if not any(path.name.endswith(suffix) for suffix in SUFFIXES):
        raise ConfigError(f"--scenario-file: '{path}' is not a CommonRoad file; allowed: {', '.join(SUFFIXES)}")
    if not path.is_file():
        raise ConfigError(f"--scenario-file: '{path}' does not exist")
    return path


def load_recording(path: str | pathlib.Path) -> Recording:
    """Read a CommonRoad scenario into a :class:`Recording` (module doc). Cached per file and modification time."""
    path = check_scenario_file(path).resolve()
    return _load(str(path), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int) -> Recording:
    scenario = _read_scenario(pathlib.Path(path))
    reference, offset, lane_map = road_frame(scenario.lanelet_network, path)
    obstacles = sorted(scenario.dynamic_obstacles, key=lambda o: o.obstacle_id)
    if not obstacles:
        raise ConfigError(f"--scenario-file: '{path}' records no vehicles")
    if len(obstacles) > MAX_VEHICLES:
        raise ConfigError(f"--scenario-file: '{path}' records {len(obstacles)} vehicles; at most {MAX_VEHICLES}")
    n_steps = 1 + max(_final_step(o, path) for o in obstacles)
    first = min(_first_step(o, path) for o in obstacles)
    if first < 0 or n_steps > MAX_TIME_STEPS:
        raise ConfigError(f"--scenario-file: '{path}' has time steps {first}..{n_steps - 1}; allowed: 0.."
                          f"{MAX_TIME_STEPS - 1}")
    if len(obstacles) * n_steps > MAX_STATE_ROWS:
        raise ConfigError(f"--scenario-file: '{path}' records {len(obstacles)} vehicles over {n_steps} time steps; "
                          f"at most {MAX_STATE_ROWS} vehicle-steps")
    states = np.full((len(obstacles), n_steps, 4), np.nan)
    sizes = np.empty((len(obstacles), 2))
    for i, obstacle in enumerate(obstacles):
        shape = obstacle.obstacle_shape
        if not (hasattr(shape, "length") and hasattr(shape, "width")):
            raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' is not a rectangle")
        recorded = [obstacle.initial_state]
        if obstacle.prediction is not None:
            recorded += list(obstacle.prediction.trajectory.state_list)
        try:
            sizes[i] = float(shape.length), float(shape.width)
            steps = np.array([st.time_step for st in recorded], dtype=int)
            xy = np.array([st.position for st in recorded], dtype=float).reshape(-1, 2)
            orientation = np.array([st.orientation for st in recorded], dtype=float)
            speed = np.array([st.velocity for st in recorded], dtype=float)
        except (TypeError, ValueError, AttributeError):  # e.g. an interval or a shape instead of an exact value
            raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' has a state that is not "
                              "exact (time step, position, orientation, velocity)") from None
        # NaN marks a step without the vehicle, so a recorded value must be finite; sizes > 0; steps in the window
        if not (np.all(np.isfinite(sizes[i])) and np.all(sizes[i] > 0)):
            raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' has size "
                              f"{sizes[i].tolist()}; allowed: finite length and width > 0 m")
        if not (np.isfinite(xy).all() and np.isfinite(orientation).all() and np.isfinite(speed).all()):
            raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' has a non-finite "
                              "position, orientation or velocity")
        if steps.min() < 0 or steps.max() >= n_steps:
            raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' has time steps "
                              f"{steps.min()}..{steps.max()}; allowed: 0..{n_steps - 1}")
        s, d, direction = reference.to_frenet(xy)
        states[i, steps, S] = s
        states[i, steps, D] = d - offset
        states[i, steps, HEADING] = _wrap(orientation - direction)
        states[i, steps, SPEED] = speed
    return Recording(scenario_id=str(scenario.scenario_id), dt=_time_step(scenario, path), lane_map=lane_map,
                     ids=np.array([o.obstacle_id for o in obstacles], dtype=int), sizes=sizes, states=states)


@dataclass(frozen=True)
class RoadGeometry:
    """A CommonRoad road as it lies in its own (world) frame, for drawing an episode on it: every lanelet's left
    and right bound, and the reference frame whose ``s, d`` the episode logs hold (``d`` from lane 0's centre,
    ``d_offset`` in the frame's own ``d``)."""

    frame: FrenetFrame
    d_offset: float  # [m]
    bounds: tuple[np.ndarray, ...]  # (k, 2) world polylines [m]

    def to_world(self, s, d, heading=0.0) -> tuple[np.ndarray, np.ndarray]:
        """World positions (n, 2) and yaw angles (n,) [rad] of road states ``s, d, heading`` (relative to the
        road)."""
        return self.frame.to_world(np.asarray(s, dtype=float), np.asarray(d, dtype=float) + self.d_offset,
                                   np.asarray(heading, dtype=float))


def road_frame(network, where: str | pathlib.Path, flag: str = "--scenario-file") -> tuple[FrenetFrame, float, LaneMap]:
    """A lanelet network's road as the project reads it (module doc): the reference frame, the frame ``d`` of lane
    0's centre, and the lane map with lane 0's centre at ``d = 0``. ``where``, ``flag``: what an error names."""
    lanelets = list(network.lanelets)
    if not lanelets:
        raise ConfigError(f"{flag}: '{where}' has no lanelets (no road to drive on)")
    frame = _reference_frame(network)
    lane_map = _lane_map(lanelets, frame, flag)
    offset = float(lane_map.centres[0])  # shift d so that lane 0's centre is at d = 0
    profile = None if lane_map.boundary_profile is None else tuple(
        (row[0], *(b - offset for b in row[1:])) for row in lane_map.boundary_profile)
    return frame, offset, LaneMap.from_widths(lane_map.widths, right_edge=lane_map.right_edge - offset,
                                              route_length=lane_map.route_length, boundary_profile=profile)


def road_geometry(path: str | pathlib.Path) -> RoadGeometry:
    """The road of a CommonRoad file (a replay's ``--scenario-file`` or an interactive folder's ``NAME.cr.xml``)
    in the frame its lane map is read in (:func:`road_frame`); one-line ConfigErrors. Cached per file and
    modification time (a plot asks twice: which figures, then drawing them)."""
    path = check_scenario_file(path).resolve()
    return _road_geometry(str(path), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _road_geometry(path: str, mtime_ns: int) -> RoadGeometry:
    network = _read_scenario(pathlib.Path(path)).lanelet_network
    frame, offset, _ = road_frame(network, path)
    bounds = tuple(np.asarray(b, dtype=float) for lanelet in network.lanelets
                   for b in (lanelet.left_vertices, lanelet.right_vertices))
    return RoadGeometry(frame=frame, d_offset=offset, bounds=bounds)


def _read_scenario(path: pathlib.Path):
    scenario, _ = open_commonroad(path, scenario="commonroad", flag="--scenario-file")
    _time_step(scenario, path)  # before anything is built from the file
    return scenario


def open_commonroad(path: pathlib.Path, *, scenario: str, flag: str):
    """``(scenario, planning problem set)`` of a CommonRoad file, read within :func:`read_capped`'s bound; a
    missing commonroad-io or a file that does not parse is one line naming ``--scenario SCENARIO`` or ``flag``."""
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:
        raise ConfigError(f"--scenario {scenario}: needs commonroad-io; install tendency[commonroad]") from None
    data = read_capped(path)
    try:
        return _reader(CommonRoadFileReader, data).open()
    except Exception as exc:  # noqa: BLE001 - any parse failure of a user's file is one line, not a traceback
        raise ConfigError(f"{flag}: cannot read '{path}' as a CommonRoad scenario "
                          f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def _reader(reader_class, data: bytes):
    """A ``CommonRoadFileReader`` of the XML ``data``: commonroad-io 2023 and later read bytes given with their
    format; 2022.1 reads a file object."""
    try:
        from commonroad.common.util import FileFormat
    except ImportError:  # commonroad-io 2022.1
        return reader_class(io.BytesIO(data))
    return reader_class(data, file_format=FileFormat.XML)


def goal_state(**values):
    """A commonroad-io state with exact ``values`` (for ``GoalRegion.is_reached``): ``CustomState`` from
    commonroad-io 2023 on, ``State`` in 2022.1."""
    try:
        from commonroad.scenario.state import CustomState as State
    except ImportError:  # commonroad-io 2022.1
        from commonroad.scenario.trajectory import State
    return State(**values)


def read_capped(path: pathlib.Path, limit: int = MAX_XML_BYTES) -> bytes:
    """The XML of ``path``: a ``.xml`` file's bytes, or a ``.xml.gz`` file decompressed as a stream; a file
    (or its decompressed content) over ``limit`` bytes is refused as soon as the limit is passed."""
    gz = path.name.endswith(".gz")
    try:
        if not gz and path.stat().st_size > limit:
            raise ConfigError(f"--scenario-file: '{path}' is {path.stat().st_size} bytes; at most {limit} bytes of XML")
        parts, size = [], 0
        with (gzip.open(path) if gz else path.open("rb")) as raw:
            while chunk := raw.read(_CHUNK):
                size += len(chunk)
                if size > limit:
                    raise ConfigError(f"--scenario-file: '{path}' decompresses to more than {limit} bytes; "
                                      f"at most {limit} bytes of XML")
                parts.append(chunk)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise ConfigError(f"--scenario-file: cannot read '{path}' ({type(exc).__name__}: {exc})") from None
    return b"".join(parts)


def _time_step(scenario, path) -> float:
    """The scenario's ``timeStepSize`` [s] if it is a finite number > 0; else a one-line ``ConfigError``."""
    try:
        dt = float(scenario.dt)
    except (TypeError, ValueError):
        dt = math.nan
    if not (math.isfinite(dt) and 0 < dt <= 10):
        raise ConfigError(f"--scenario-file: '{path}' has timeStepSize {scenario.dt!r}; allowed: a finite "
                          f"number of seconds in (0, 10]")
    return dt


def _final_step(obstacle, path) -> int:
    try:
        if obstacle.prediction is None:
            return int(obstacle.initial_state.time_step)
        return int(obstacle.prediction.final_time_step)
    except (TypeError, ValueError, AttributeError):  # an interval of time steps: not a recording
        raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' has a time step that is "
                          "not exact") from None


def _first_step(obstacle, path) -> int:
    try:
        return int(obstacle.initial_state.time_step)
    except (TypeError, ValueError, AttributeError):
        raise ConfigError(f"--scenario-file: obstacle {obstacle.obstacle_id} in '{path}' has a time step that is "
                          "not exact") from None


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------------------------------
# Frenet frame
# --------------------------------------------------------------------------------------------------
class FrenetFrame:
    """Arc length and signed lateral offset along a polyline, extended straight beyond both ends."""

    def __init__(self, polyline: np.ndarray) -> None:
        points = np.asarray(polyline, dtype=float)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6])
        self.points = points = points[keep]
        if len(points) < 2:
            raise ConfigError("--scenario-file: the road's reference line has fewer than two distinct points")
        seg = np.diff(points, axis=0)
        self._length = np.linalg.norm(seg, axis=1)
        self._unit = seg / self._length[:, None]
        self._start_s = np.concatenate([[0.0], np.cumsum(self._length)[:-1]])
        self.direction = np.arctan2(self._unit[:, 1], self._unit[:, 0])  # (segments,) [rad]

    def to_world(self, s: np.ndarray, d: np.ndarray, heading: np.ndarray | float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The points (n, 2) at arc lengths ``s`` and offsets ``d`` (left > 0) and the yaw (n,) [rad] of a heading
        ``heading`` relative to the polyline there (the inverse of :meth:`to_frenet` off the polyline's kinks)."""
        s, d, heading = np.broadcast_arrays(np.atleast_1d(s), np.atleast_1d(d), np.atleast_1d(heading))
        k = np.clip(np.searchsorted(self._start_s, s, side="right") - 1, 0, len(self._length) - 1)
        unit = self._unit[k]
        normal = np.column_stack([-unit[:, 1], unit[:, 0]])
        xy = self.points[k] + (s - self._start_s[k])[:, None] * unit + d[:, None] * normal
        return xy, self.direction[k] + heading

    def to_frenet(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(s, d, direction)`` of each point (n, 2): the reference's direction [rad] at its projection."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        rel = xy[:, None, :] - self.points[None, :-1, :]  # (n, segments, 2)
        along = np.einsum("nkj,kj->nk", rel, self._unit)
        last = len(self._length) - 1
        low = np.where(np.arange(last + 1) == 0, -np.inf, 0.0)  # the first segment extends backwards,
        high = np.where(np.arange(last + 1) == last, np.inf, self._length)  # the last one forwards
        t = np.clip(along, low, high)
        foot = self.points[None, :-1, :] + t[..., None] * self._unit[None]
        k = np.argmin(np.linalg.norm(xy[:, None, :] - foot, axis=2), axis=1)
        rows = np.arange(len(xy))
        s = self._start_s[k] + t[rows, k]
        offset = rel[rows, k]
        d = self._unit[k, 0] * offset[:, 1] - self._unit[k, 1] * offset[:, 0]  # cross product: left > 0
        return s, d, self.direction[k]


def _chains(network) -> list[np.ndarray]:
    """Centre lines of every chain of lanelets: from each lanelet without a predecessor, following the first
    successor."""
    by_id = {lanelet.lanelet_id: lanelet for lanelet in network.lanelets}
    lines = []
    for first in by_id.values():
        if any(p in by_id for p in first.predecessor):
            continue
        chain, seen, lanelet = [], set(), first
        while lanelet is not None and lanelet.lanelet_id not in seen:
            seen.add(lanelet.lanelet_id)
            chain.append(lanelet.center_vertices)
            lanelet = next((by_id[i] for i in lanelet.successor if i in by_id), None)
        lines.append(np.vstack(chain))
    return lines or [next(iter(by_id.values())).center_vertices]  # all have predecessors: a loop


def _reference_frame(network) -> FrenetFrame:
    """The frame along the chain the other lanelets run most parallel to (the least total change of their
    centre lines' d along it); an on-ramp that joins at an angle is then not the reference. Ties: the longer
    chain."""
    lanelets = list(network.lanelets)
    best, best_key = None, None
    for line in _chains(network):
        frame = FrenetFrame(line)
        spread = sum(float(np.ptp(frame.to_frenet(l.center_vertices)[1])) for l in lanelets)
        key = (round(spread, 6), -float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum()))
        if best_key is None or key < best_key:
            best, best_key = frame, key
    return best


def _lane_map(lanelets: list, frame: FrenetFrame, flag: str = "--scenario-file") -> LaneMap:
    """Lanes from lanelets at the same lateral offset (module doc), in the frame's (unshifted) ``d``. ``flag``: the
    option an error names."""
    projected = [frame.to_frenet(l.center_vertices) for l in lanelets]
    # A lanelet whose centre line is not parallel to the reference (an on-ramp joining at an angle) is no lane
    # of the straight road; its parallel successor is. Nor is one that runs the other way (the far carriageway
    # of a two-way road: its left and right bounds are the other way round).
    keep = [np.ptp(d) < SAME_LANE_M and float(s[-1] - s[0]) > 0.0 for s, d, _ in projected]
    lanelets = [l for l, k in zip(lanelets, keep) if k]
    if not lanelets:
        raise ConfigError(f"{flag}: no lanelet runs parallel to the road's reference line")
    centre_d = np.array([np.median(d) for (_, d, _), k in zip(projected, keep) if k])
    order = np.argsort(centre_d, kind="stable")
    groups: list[list[int]] = []
    for i in order:
        if groups and abs(centre_d[i] - centre_d[groups[-1][-1]]) < SAME_LANE_M:
            groups[-1].append(int(i))
        else:
            groups.append([int(i)])
    right = [np.median(np.concatenate([frame.to_frenet(lanelets[i].right_vertices)[1] for i in g])) for g in groups]
    left = [np.median(np.concatenate([frame.to_frenet(lanelets[i].left_vertices)[1] for i in g])) for g in groups]
    bounds = [right[0]] + [0.5 * (left[j] + right[j + 1]) for j in range(len(groups) - 1)] + [left[-1]]
    widths = np.diff(bounds)
    if not np.all(widths > 0):
        raise ConfigError(f"{flag}: overlapping lanes (the road is not a set of parallel lanes)")
    ends = [frame.to_frenet(l.center_vertices[[0, -1]])[0] for l in lanelets]
    route_length = max(float(e.max()) for e in ends)
    if not math.isfinite(route_length):
        raise ConfigError(f"{flag}: cannot measure the road's length")
    start = min(float(e.min()) for e in ends)
    profile = _boundary_profile(lanelets, groups, frame, np.asarray(bounds, dtype=float), start, route_length)
    return LaneMap.from_widths(widths, right_edge=float(bounds[0]), route_length=route_length,
                               boundary_profile=profile)


def _boundary_profile(lanelets: list, groups: list[list[int]], frame: FrenetFrame, typical: np.ndarray,
                      s_from: float, s_to: float) -> tuple[tuple[float, ...], ...] | None:
    """The lane boundaries along the road (module doc), as ``LaneMap.boundary_profile`` rows; None where they
    stay within ``PROFILE_TOLERANCE_M`` of the typical ``bounds`` everywhere, or where a lane would be narrower
    than ``MIN_PROFILE_WIDTH_M`` somewhere (lanelets that do not make a set of parallel lanes there)."""
    grid = np.arange(s_from, s_to + PROFILE_STEP_M, PROFILE_STEP_M)

    def along(side: str, group: list[int]) -> np.ndarray:
        s, d = np.concatenate([np.stack(frame.to_frenet(getattr(lanelets[i], side))[:2]) for i in group], axis=1)
        order = np.argsort(s, kind="stable")
        s, d = s[order], d[order]
        # the mean of the vertices within a step either side; where there are none, interpolated between them
        lo = np.searchsorted(s, grid - PROFILE_STEP_M, side="left")
        hi = np.searchsorted(s, grid + PROFILE_STEP_M, side="right")
        sums, count = np.concatenate([[0.0], np.cumsum(d)]), hi - lo
        return np.where(count > 0, (sums[hi] - sums[lo]) / np.maximum(count, 1), np.interp(grid, s, d))

    right = [along("right_vertices", g) for g in groups]
    left = [along("left_vertices", g) for g in groups]
    bounds = np.stack([right[0]] + [0.5 * (left[j] + right[j + 1]) for j in range(len(groups) - 1)] + [left[-1]],
                      axis=1)
    if np.max(np.abs(bounds - typical)) <= PROFILE_TOLERANCE_M or np.min(np.diff(bounds, axis=1)) < MIN_PROFILE_WIDTH_M:
        return None
    return tuple(tuple(float(v) for v in (s, *b)) for s, b in zip(grid, bounds))
