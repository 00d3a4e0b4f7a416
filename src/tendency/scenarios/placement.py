"""Where traffic starts, and where a recycled vehicle re-enters: backend-free placement on a straight road.

Both the highway-env and the SUMO backends place their traffic with these functions, from the episode's
random generator, so that the same seed gives the same initial traffic on either simulator. Positions are
Frenet ``(lane, s)`` with ``s`` the vehicle's centre; speeds are desired (and initial) speeds.

Gaps are IDM-safe with highway-env's IDM parameters (the constants below are ``IDMVehicle``'s: a test keeps
them equal), times ``config.spawn_gap_factor``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tendency.scenarios.config import ScenarioConfig

SPAWN_JAM_GAP = 5.0  # [m] IDM's jam distance s0, bumper to bumper (highway-env: DISTANCE_WANTED = 5 + length)
SPAWN_TIME_HEADWAY = 1.5  # [s] IDM's T (highway-env IDMVehicle.TIME_WANTED)
SPAWN_COMFORT_ACCEL = 3.0  # [m/s^2] (highway-env IDMVehicle.COMFORT_ACC_MAX)
SPAWN_COMFORT_DECEL = -5.0  # [m/s^2] (highway-env IDMVehicle.COMFORT_ACC_MIN, negative)
BARRIER_LENGTH_M = 1.0  # [m] the barrier closing a lane where it ends (ScenarioConfig.lane_ends)
BARRIER_CLEARANCE_M = 0.1  # [m] it spans its lane but this much either side
CUT_IN_FREE_GAP = 80.0  # [m] bumper gap kept free ahead of the scripted cut-in vehicle at spawn (room to
# shadow an ego that speeds up to ~15 m/s before the cut-in)


@dataclass(frozen=True)
class FixedVehicle:
    """A vehicle placed by the scenario (ego, scripted car) that random traffic must fit around."""

    lane: int
    s: float  # [m]
    speed: float  # [m/s]
    free_gap: float  # [m] bumper gap kept free in front of it


def safe_gap(config: ScenarioConfig, v_follow: float, v_lead: float, follow_length: float | None = None,
             lead_length: float | None = None) -> float:
    """Centre-to-centre spawn gap [m]: ``spawn_gap_factor`` x IDM's desired gap (highway-env IDM params).

    The jam distance is ``SPAWN_JAM_GAP`` plus the two vehicles' half lengths (default: ``config.vehicle.length``
    each, the same number as highway-env's ``5 m + length``)."""
    default = config.vehicle.length
    half_lengths = ((default if follow_length is None else follow_length)
                    + (default if lead_length is None else lead_length)) / 2.0
    d0 = SPAWN_JAM_GAP + half_lengths
    ab = -SPAWN_COMFORT_ACCEL * SPAWN_COMFORT_DECEL
    d_star = d0 + v_follow * SPAWN_TIME_HEADWAY + v_follow * (v_follow - v_lead) / (2.0 * math.sqrt(ab))
    return config.spawn_gap_factor * max(d_star, d0)


@dataclass(frozen=True)
class Spawned:
    """One random traffic vehicle to place: lane, centre ``s`` [m], desired (= initial) speed [m/s], box [m]."""

    lane: int
    s: float
    speed: float
    length: float
    width: float


def fill_interval(rng: np.random.Generator, config: ScenarioConfig, low: float, high: float,
                  speeds: np.ndarray, leader: FixedVehicle | None, follower: FixedVehicle | None,
                  sizes: list[tuple[float, float]] | None = None) -> list[tuple[float, float, tuple[float, float]]]:
    """Place vehicles (front to back) in ``[low, high]`` with safe gaps; drops the ones that do not fit.

    The slack beyond the required gaps is spread with a flat Dirichlet, so positions are random yet
    every gap is IDM-safe. ``sizes``: each vehicle's ``(length, width)`` (default: the config's vehicle).
    Fixed vehicles have the config's size. Returns ``(s, speed, size)`` triples.
    """
    speeds = list(speeds)
    geo = config.vehicle
    sizes = list(sizes) if sizes is not None else [(geo.length, geo.width)] * len(speeds)
    length = geo.length
    while speeds:
        lengths = [size[0] for size in sizes]
        gaps = [safe_gap(config, speeds[0], leader.speed, lengths[0], length) if leader else 0.0]
        gaps += [safe_gap(config, speeds[i], speeds[i - 1], lengths[i], lengths[i - 1]) for i in range(1, len(speeds))]
        if follower:
            gaps.append(max(safe_gap(config, follower.speed, speeds[-1], length, lengths[-1]),
                            follower.free_gap + (length + lengths[-1]) / 2.0))
        else:
            gaps.append(0.0)
        slack = (high - low) - sum(gaps)
        if slack >= 0:
            break
        speeds.pop()
        sizes.pop()
    if not speeds:
        return []
    extra = rng.dirichlet(np.ones(len(speeds) + 1)) * slack
    placed, s = [], high
    for i, v in enumerate(speeds):
        s -= gaps[i] + extra[i]
        placed.append((s, float(v), sizes[i]))
    return placed


def _partial_lane_intervals(lane: int, in_lane: list[FixedVehicle], low: float, high: float) -> list[tuple]:
    """The free stretches of a lane that begins or ends, ``low .. high`` of it inside the spawn window;
    ``in_lane``: its fixed vehicles (the barrier at its end among them), front first."""
    intervals: list[tuple] = []
    upper, leader = high, None
    for f in in_lane:
        if f.s >= upper:  # at or beyond the lane's end (its barrier): the leader of what is behind
            leader = f if leader is None or f.s < leader.s else leader
            continue
        if f.s <= low:
            break
        intervals.append((lane, f.s, upper, leader, f))
        upper, leader = f.s, f
    if upper > low:
        intervals.append((lane, low, upper, leader, None))
    return intervals


def spawn_traffic(rng: np.random.Generator, config: ScenarioConfig, fixed: list[FixedVehicle]) -> list[Spawned]:
    """Random traffic in ``[-traffic_behind_m, traffic_ahead_m]`` around fixed vehicles.

    Desired (and initial) speeds are uniform in ``traffic_speed_range``. Vehicles are shared out to the
    free stretches of all lanes in proportion to their length, then placed with :func:`fill_interval`.
    With ``n_trucks``, that many of them (a random choice) are long vehicles: length uniform in
    ``truck_length_range``, ``truck_width`` wide, speeds uniform in ``truck_speed_range``.
    """
    n = config.n_traffic
    if n == 0:
        return []
    geo = config.vehicle
    length = geo.length
    window_low, window_high = -config.traffic_behind_m, config.traffic_ahead_m
    intervals: list[tuple[int, float, float, FixedVehicle | None, FixedVehicle | None]] = []
    starts, ends = dict(config.lane_starts), dict(config.lane_ends)
    for lane in range(config.n_lanes):
        in_lane = sorted((f for f in fixed if f.lane == lane), key=lambda f: -f.s)
        if lane in starts or lane in ends:
            intervals += _partial_lane_intervals(lane, in_lane, max(window_low, starts.get(lane, -np.inf) + length),
                                                 min(window_high, ends.get(lane, np.inf)))
            continue
        upper, leader = window_high, None
        for f in in_lane:
            intervals.append((lane, f.s, upper, leader, f))
            upper, leader = f.s, f
        intervals.append((lane, window_low, upper, leader, None))
    # Usable length: minus what a fixed follower keeps free in front of itself.
    usable = np.array([max(hi - lo - (fo.free_gap + length if fo else 0.0), 0.0) for _, lo, hi, _, fo in intervals])
    if usable.sum() <= 0:
        return []
    share = n * usable / usable.sum()
    counts = np.floor(share).astype(int)
    remainder = n - counts.sum()
    if remainder > 0:
        frac = share - counts
        extra = rng.choice(len(intervals), size=remainder, replace=False, p=frac / frac.sum())
        counts[extra] += 1
    lo_v, hi_v = config.traffic_speed_range
    # Which of the n vehicles (in interval order) are trucks; drawn only when there are trucks, so that
    # traffic without them is the same for a seed as before trucks existed.
    trucks = np.zeros(n, dtype=bool)
    if config.n_trucks:
        trucks[rng.choice(n, size=config.n_trucks, replace=False)] = True
    placed: list[Spawned] = []
    first = 0
    for (lane, lo, hi, leader, follower), k in zip(intervals, counts):
        speeds = rng.uniform(lo_v, hi_v, size=int(k))
        sizes = [(length, geo.width)] * int(k)
        if config.n_trucks:
            is_truck = trucks[first:first + int(k)]
            speeds[is_truck] = rng.uniform(*config.truck_speed_range, size=int(is_truck.sum()))
            truck_lengths = iter(rng.uniform(*config.truck_length_range, size=int(is_truck.sum())))
            sizes = [(float(next(truck_lengths)), config.truck_width) if t else size for t, size in zip(is_truck, sizes)]
        first += int(k)
        placed += [Spawned(lane, s, v, *size)
                   for s, v, size in fill_interval(rng, config, lo, hi, speeds, leader, follower, sizes)]
    return placed


# --------------------------------------------------------------------------------------------------
# The simulator adapter


def free_slot(rng: np.random.Generator, config: ScenarioConfig, occupants: list[list[tuple[float, float]]],
              v: float, s_low: float, s_high: float) -> tuple[int, float] | None:
    """A random ``(lane, s)`` in ``[s_low, s_high]`` where a vehicle at speed ``v`` has IDM-safe gaps.

    ``occupants[lane]``: ``(s, speed)`` of every vehicle that occupies the lane (overlaps it, or is changing
    into it), sorted by ``s``. The feasible stretches between consecutive occupants are computed exactly; one
    point is drawn uniformly from their union. None when no lane has room.
    """
    stretches: list[tuple[int, float, float]] = []
    for lane, in_lane in enumerate(occupants):
        # Stretch between consecutive occupants (None = open end), clipped to the slot window.
        bounds = [None, *in_lane, None]
        for follow, lead in zip(bounds[:-1], bounds[1:]):
            lo = s_low if follow is None else max(s_low, follow[0] + safe_gap(config, follow[1], v))
            hi = s_high if lead is None else min(s_high, lead[0] - safe_gap(config, v, lead[1]))
            if lo <= hi:
                stretches.append((lane, lo, hi))
    if not stretches:
        return None
    widths = np.array([hi - lo for _, lo, hi in stretches])
    pick = int(rng.choice(len(stretches), p=widths / widths.sum())) if widths.sum() > 0 else \
        int(rng.integers(len(stretches)))
    lane, lo, hi = stretches[pick]
    return lane, float(rng.uniform(lo, hi)) if hi > lo else lo


def lane_end_barriers(config: ScenarioConfig) -> list[tuple[int, float, float, float]]:
    """``(lane, s, length, width)`` of the barrier across each lane where it ends (``config.lane_ends``): a
    stationary obstacle just past the end, spanning the lane but ``BARRIER_CLEARANCE_M`` either side."""
    return [(lane, s_end + 0.5 * BARRIER_LENGTH_M, BARRIER_LENGTH_M, config.lane_width - 2.0 * BARRIER_CLEARANCE_M)
            for lane, s_end in config.lane_ends]
