"""The stress suite's episode families: what each one stresses and the ranges it draws from, per episode.

Every family starts from the ``dense-highway`` ``paper`` traffic (3 lanes of 3.5 m, 16 IDM/MOBIL vehicles with
desired speeds 6-12 m/s within 180 m ahead, the ego at 8 m/s wanting 15 m/s) and changes what it stresses;
every number an episode draws is recorded with its outcome. The ranges are the issue's (cut-in, truck, dense,
lanes, noisy) or, where it names none, chosen so that the event happens within the episode and is hard but
physically survivable for a car braking at 6 m/s^2 (docs/stress.md lists them all).

A family's :meth:`Family.sample` turns a ``numpy`` generator into an :class:`EpisodeSetup`: scenario
settings, perception faults and solver faults. Nothing else is random in an episode except the traffic,
which the episode's own seed drives.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tendency.errors import ConfigError
from tendency.stress.perception import PerceptionFaults

BASE_SCENARIO = ("dense-highway", "paper")  # the traffic every family starts from
STRESS_DURATION_S = 20.0  # [s] default episode length: every family's event happens within it (docs/stress.md)
DEFAULT_FAULT_RATE = 0.1  # per solver call: an injected failure, NaN output or exception (one third each)


@dataclass(frozen=True)
class EpisodeSetup:
    """What one stress episode changes: scenario settings, perception faults, solver fault rate, and the record
    of every number drawn."""

    scenario: Mapping[str, Any] = field(default_factory=dict)  # ScenarioConfig fields over the base traffic
    perception: PerceptionFaults = field(default_factory=PerceptionFaults)
    fault_rate: float = 0.0  # injected solver faults per solver call
    drawn: Mapping[str, Any] = field(default_factory=dict)  # the sampled values, for the report


@dataclass(frozen=True)
class Family:
    """A named kind of adversarial episode."""

    name: str
    description: str
    ranges: Mapping[str, str]  # drawn value -> its range, in words (the documentation of the family)
    draw: Callable[[np.random.Generator, float, float], EpisodeSetup]  # (rng, duration [s], fault rate)

    def sample(self, rng: np.random.Generator, duration_s: float, fault_rate: float = DEFAULT_FAULT_RATE
               ) -> EpisodeSetup:
        return self.draw(rng, duration_s, fault_rate)


def _u(rng: np.random.Generator, low: float, high: float) -> float:
    return float(rng.uniform(low, high))


def _event_time(rng: np.random.Generator, duration_s: float, earliest: float = 3.0, room: float = 8.0) -> float:
    """A random event time [s]: after ``earliest`` and at least ``room`` before the episode ends (when the
    episode is too short for that, its middle)."""
    latest = duration_s - room
    return _u(rng, earliest, latest) if latest > earliest else duration_s / 2.0


def _hard_brake(rng, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(lead_gap_m=_u(rng, 15.0, 35.0), lead_speed=_u(rng, 8.0, 12.0),
                 lead_brake_time_s=_event_time(rng, duration_s), lead_brake_decel=_u(rng, 6.0, 9.0))
    return EpisodeSetup(scenario=drawn, drawn=drawn)


def _cut_out(rng, duration_s, fault_rate) -> EpisodeSetup:
    lead_gap, lead_speed = _u(rng, 15.0, 30.0), _u(rng, 8.0, 12.0)
    stopped_s = _u(rng, 100.0, 160.0)
    drawn = dict(lead_gap_m=lead_gap, lead_speed=lead_speed, stopped_car_s_m=stopped_s,
                 lead_cut_out_gap_m=_u(rng, 15.0, 30.0), lead_cut_out_lateral_time_s=_u(rng, 0.4, 0.8))
    scenario = {k: v for k, v in drawn.items() if k != "stopped_car_s_m"}
    scenario["obstacle_rows"] = ((stopped_s, (1,)),)
    return EpisodeSetup(scenario=scenario, drawn=drawn)


def _cut_in(side: int) -> Callable[[np.random.Generator, float, float], EpisodeSetup]:
    def draw(rng, duration_s, fault_rate) -> EpisodeSetup:
        drawn = dict(cut_in_time_s=_event_time(rng, duration_s, room=6.0), cut_in_gap_m=_u(rng, 3.0, 10.0),
                     cut_in_lateral_time_s=_u(rng, 0.3, 0.8), cut_in_speed_ratio=_u(rng, 0.7, 1.0))
        return EpisodeSetup(scenario={**drawn, "cut_in_lane": 1 + side}, drawn=drawn)
    return draw


def _truck(rng, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(n_trucks=int(rng.integers(3, 6)))
    return EpisodeSetup(scenario={**drawn, "truck_length_range": (12.0, 16.0), "truck_width": 2.5,
                                  "truck_speed_range": (6.0, 9.0)}, drawn=drawn)


def _stalled(rng, duration_s, fault_rate) -> EpisodeSetup:
    lane = 1 if rng.random() < 0.5 else int(rng.choice([0, 2]))
    drawn = dict(stalled_lane=lane, stalled_s_m=_u(rng, 90.0, 180.0), discovered_at_m=_u(rng, 40.0, 80.0))
    return EpisodeSetup(scenario={"obstacle_rows": ((drawn["stalled_s_m"], (lane,)),)},
                        perception=PerceptionFaults(static_visible_within_m=drawn["discovered_at_m"]), drawn=drawn)


def _dense(rng, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(n_traffic=int(rng.integers(32, 41)))  # of which 1-3 may not fit a safe gap: 30+ on the road
    # a longer window, recycled like the congested variant, so that 30-40 vehicles fit and stay around the ego
    return EpisodeSetup(scenario={**drawn, "traffic_ahead_m": 320.0, "recycle": True, "recycle_ahead_m": 360.0,
                                  "recycle_slot_m": (280.0, 320.0)}, drawn=drawn)


def _lanes(rng, duration_s, fault_rate) -> EpisodeSetup:
    n_lanes = int(rng.choice([2, 4]))
    drawn = dict(n_lanes=n_lanes, lane_width=_u(rng, 3.0, 3.75),
                 ego_start_lane=int(rng.integers(0, 2)) + (n_lanes == 4),  # 2 lanes: either; 4: a middle one
                 n_traffic=int(round(16 * n_lanes / 3)))  # the paper variant's density per lane
    return EpisodeSetup(scenario=drawn, drawn=drawn)


def _noisy(rng, duration_s, fault_rate) -> EpisodeSetup:
    faults = PerceptionFaults(position_noise_m=0.2, speed_noise_mps=0.2, drop_probability=0.02, drop_steps=(2, 5),
                              actuator_delay_steps=1)
    return EpisodeSetup(perception=faults, drawn={})


def _faults(rng, duration_s, fault_rate) -> EpisodeSetup:
    return EpisodeSetup(fault_rate=fault_rate, drawn={"fault_rate": fault_rate})


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("hard-brake", "the ego lane's leader brakes hard to a standstill at a random time",
           {"lead_gap_m": "15-35 m bumper gap ahead of the ego", "lead_speed": "8-12 m/s until the event",
            "lead_brake_time_s": "3 s to (duration - 8 s)", "lead_brake_decel": "6-9 m/s^2, to a stop"}, _hard_brake),
    Family("cut-out", "the leader changes lane late and reveals a stopped car in the ego's lane",
           {"lead_gap_m": "15-30 m", "lead_speed": "8-12 m/s", "stopped_car_s_m": "100-160 m ahead of the ego's start",
            "lead_cut_out_gap_m": "it leaves when 15-30 m from the stopped car (into a side lane where the car behind "
                                  "need not brake harder than 2 m/s^2; boxed in, it brakes for the stopped car)",
            "lead_cut_out_lateral_time_s": "0.4-0.8 s"}, _cut_out),
    Family("cut-in-left", "a car in the left lane cuts in sharply in front of the ego",
           {"cut_in_time_s": "3 s to (duration - 6 s)", "cut_in_gap_m": "3-10 m",
            "cut_in_lateral_time_s": "0.3-0.8 s", "cut_in_speed_ratio": "0.7-1.0 of its speed"}, _cut_in(+1)),
    Family("cut-in-right", "a car in the right lane cuts in sharply in front of the ego",
           {"cut_in_time_s": "3 s to (duration - 6 s)", "cut_in_gap_m": "3-10 m",
            "cut_in_lateral_time_s": "0.3-0.8 s", "cut_in_speed_ratio": "0.7-1.0 of its speed"}, _cut_in(-1)),
    Family("truck", "slow long vehicles among the traffic",
           {"n_trucks": "3-5 of the 16 vehicles", "size": "12-16 m x 2.5 m", "speed": "6-9 m/s"}, _truck),
    Family("stalled", "a stopped car in a lane ahead, seen only late",
           {"stalled_lane": "the ego's (p = 0.5) or a neighbour", "stalled_s_m": "90-180 m ahead",
            "discovered_at_m": "perceived from 40-80 m bumper gap on"}, _stalled),
    Family("dense", "30+ vehicles, re-spawned ahead",
           {"n_traffic": "32-40 requested within -40..320 m (a vehicle without a safe gap is dropped: 30-40 placed)", "recycled": "yes, reappearing 280-320 m ahead"}, _dense),
    Family("lanes", "other lane counts and widths",
           {"n_lanes": "2 or 4", "lane_width": "3.0-3.75 m", "n_traffic": "16 per 3 lanes (11 or 21)"}, _lanes),
    Family("noisy", "perception noise, dropped vehicles, one step of actuator delay",
           {"position_noise": "sigma 0.2 m (s and d)", "speed_noise": "sigma 0.2 m/s",
            "dropouts": "each vehicle, each step, p = 0.02 to vanish for 2-5 steps",
            "actuator_delay": "1 step (0.1 s)"}, _noisy),
    Family("faults", "injected solver failures, NaN outputs and exceptions",
           {"fault_rate": f"{DEFAULT_FAULT_RATE:g} per solver call (default), a third each: failed status, "
                          "NaN solution, exception"}, _faults),
)}


def families(names: list[str] | tuple[str, ...] | None) -> list[Family]:
    """The named families in the suite's order (all without names); an unknown name is a ConfigError."""
    if not names:
        return list(FAMILIES.values())
    unknown = [n for n in names if n not in FAMILIES]
    if unknown:
        raise ConfigError(f"--families: unknown family '{unknown[0]}'; allowed: {', '.join(FAMILIES)}")
    return [f for f in FAMILIES.values() if f.name in set(names)]
