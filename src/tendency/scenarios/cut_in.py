"""The scripted cut-in's decisions, backend-free: when it cuts in, into which lane, at what speed.

The cut-in scenario's scripted vehicle shadows the ego in the next lane ``cut_in_gap_m`` ahead of it (bumper to
bumper), then at ``cut_in_time_s`` changes into the ego's lane and settles at ``cut_in_speed_ratio`` times its
speed at that moment, without further lane changes. It cuts in only from that gap at about the ego's speed
(:func:`in_position`; until then it goes on shadowing), and never into a car: while the target lane is
occupied alongside it holds its speed and waits. Each backend applies these decisions with its own vehicle
model (highway-env: :class:`~tendency.scenarios.highway.vehicles.CutInVehicle`; SUMO: speed commands and a lane change).
"""
from __future__ import annotations

from tendency.scenarios.config import ScenarioConfig

CUT_IN_GAP_GAIN = 0.5  # [1/s] speed correction per metre of gap error while it shadows the ego
SIDE_CLEARANCE = 1.0  # [m] bumper gap a side lane needs, fore and aft, before a vehicle merges into it
GAP_TOLERANCE_M = 0.5  # [m] a cut-in starts no closer than this below the drawn gap ...
CLOSING_SPEED_TOLERANCE = 1.0  # [m/s] ... and with the ego closing in on it no faster than this


def cut_in_due(time: float, config: ScenarioConfig) -> bool:
    """Whether the cut-in is due at episode time ``time`` [s]."""
    return time >= float(config.cut_in_time_s) - 1e-9


def cut_in_lane(own_lane: int, ego_lane: int, config: ScenarioConfig) -> int:
    """The lane it cuts into: the ego's, if the ego is in a neighbouring lane; else the ego's start lane."""
    return ego_lane if abs(ego_lane - own_lane) == 1 else config.ego_start_lane


def in_position(gap: float, own_speed: float, ego_speed: float, config: ScenarioConfig) -> bool:
    """Whether the shadowing car is where the cut-in is defined to start from: ``cut_in_gap_m`` (bumper to
    bumper, within ``GAP_TOLERANCE_M``) or more ahead of the ego, and not slower than the ego by more than
    ``CLOSING_SPEED_TOLERANCE``. A car held back by its own leader while the ego draws up to it would otherwise
    cut in closer, and slower, than the scenario states; it goes on shadowing until it is in position."""
    return gap >= config.cut_in_gap_m - GAP_TOLERANCE_M and own_speed >= ego_speed - CLOSING_SPEED_TOLERANCE


def may_start(time: float, gap: float, own_speed: float, ego_speed: float, config: ScenarioConfig) -> bool:
    """Whether the cut-in may start at episode time ``time`` [s]: it is due and the car is in position (the lane
    being clear alongside is the backend's check)."""
    return cut_in_due(time, config) and in_position(gap, own_speed, ego_speed, config)


def lane_clear_alongside(own_s: float, own_length: float, neighbours: list[tuple[float, float]]) -> bool:
    """Whether no vehicle of the target lane (``neighbours``: ``(centre s, length)`` of its nearest front and rear
    vehicles) is alongside: each ``SIDE_CLEARANCE`` bumper to bumper ahead or behind (each vehicle's own length)."""
    return all(abs(s - own_s) >= (own_length + length) / 2.0 + SIDE_CLEARANCE for s, length in neighbours)


def shadow_speed(ego_speed: float, gap: float, config: ScenarioConfig) -> float:
    """[m/s] the speed that closes the bumper gap error to ``cut_in_gap_m`` while shadowing the ego: slower
    than the ego when too far ahead of it, faster when too close (the error decays as ``exp(-gain t)``).
    Both backends use it (highway-env feeds the ego's acceleration forward on top of it)."""
    return max(ego_speed - CUT_IN_GAP_GAIN * (gap - config.cut_in_gap_m), 0.0)


def settled_speed(speed: float, config: ScenarioConfig) -> float:
    """[m/s] the desired speed after the cut-in."""
    return config.cut_in_speed_ratio * max(speed, 0.0)
