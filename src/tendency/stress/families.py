"""The stress suite's episode families: what each one stresses and the ranges it draws from, per episode.

Every family starts from the ``dense-highway`` ``paper`` traffic (3 lanes of 3.5 m, 16 IDM/MOBIL vehicles with
desired speeds 6-12 m/s within 180 m ahead, the ego at 8 m/s wanting 15 m/s) and changes what it stresses;
every number an episode draws is recorded with its outcome. The ranges are the issue's (cut-in, truck, dense,
lanes, noisy) or, where it names none, chosen so that the event happens within the episode and is hard but
physically survivable for a car braking at 6 m/s^2 (docs/stress.md lists them all).

A family's :meth:`Family.box` is its parameter box (each :class:`Param`: name, float/int/categorical, low and
high or the choices), :meth:`Family.setup` turns an explicit parameter dict into an :class:`EpisodeSetup`
(scenario settings, perception faults and solver faults), and :meth:`Family.sample` draws a point of the box
from a ``numpy`` generator and builds it (the random suite; the falsifier chooses the point instead). Nothing
else is random in an episode except the traffic, which the episode's own seed drives.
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
class Param:
    """One dimension of a family's parameter box: a float or int in ``[low, high]`` or one of ``choices``.

    ``sample`` is how the random suite draws it when that is not uniform over the box (the stalled car's lane:
    the ego's with p = 0.5); ``low == high`` is a value the box fixes (an event time when the episode is too
    short for its range), which is not drawn."""

    name: str
    kind: str  # "float" | "int" | "categorical"
    low: float | int | None = None
    high: float | int | None = None
    choices: tuple[Any, ...] = ()
    sample: Callable[[np.random.Generator], Any] | None = None

    @property
    def fixed(self) -> bool:
        return self.kind != "categorical" and self.low == self.high

    def draw(self, rng: np.random.Generator) -> Any:
        """The random suite's draw (the same generator calls, in the same order, as the value always had)."""
        if self.fixed:
            return self.low
        if self.sample is not None:
            return self.sample(rng)
        if self.kind == "float":
            return _u(rng, self.low, self.high)
        if self.kind == "int":
            return int(rng.integers(self.low, self.high + 1))
        return rng.choice(list(self.choices)).item()

    def check(self, value: Any, family: str) -> Any:
        """``value`` as this parameter's type, or a ConfigError naming ``family.name`` and the box."""
        where = f"parameters.{self.name}"
        if self.kind == "categorical":
            if value not in self.choices or isinstance(value, bool):
                raise ConfigError(f"{where}: {family} takes one of {', '.join(map(str, self.choices))}, got {value!r}")
            return value
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
        if ok and self.kind == "int":
            ok = float(value).is_integer()
        if not ok or not self.low - 1e-9 <= value <= self.high + 1e-9:
            raise ConfigError(f"{where}: {family} takes {'an integer' if self.kind == 'int' else 'a number'} in "
                              f"[{self.low:g}, {self.high:g}], got {value!r}")
        return int(value) if self.kind == "int" else float(value)


@dataclass(frozen=True)
class Family:
    """A named kind of adversarial episode: its parameter box (a function of the episode length, for event
    times) and how an explicit parameter dict becomes an :class:`EpisodeSetup`."""

    name: str
    description: str
    ranges: Mapping[str, str]  # drawn value -> its range, in words (the documentation of the family)
    box_of: Callable[[float], tuple[Param, ...]]  # duration [s] -> the parameter box
    build: Callable[[Mapping[str, Any], float, float], EpisodeSetup]  # (parameters, duration [s], fault rate)

    def box(self, duration_s: float) -> tuple[Param, ...]:
        return self.box_of(duration_s)

    def setup(self, parameters: Mapping[str, Any], duration_s: float, fault_rate: float = DEFAULT_FAULT_RATE
              ) -> EpisodeSetup:
        """The episode of explicit ``parameters`` (every name of the box, each within it; ConfigError if not)."""
        box = self.box(duration_s)
        names = [p.name for p in box]
        unknown = sorted(set(parameters) - set(names))
        if unknown:
            raise ConfigError(f"parameters.{unknown[0]}: not a parameter of {self.name}; "
                              f"allowed: {', '.join(names) or 'none'}")
        missing = [n for n in names if n not in parameters]
        if missing:
            raise ConfigError(f"parameters.{missing[0]}: missing for {self.name} (needs {', '.join(names)})")
        return self.build({p.name: p.check(parameters[p.name], self.name) for p in box}, duration_s, fault_rate)

    def draw_parameters(self, rng: np.random.Generator, duration_s: float) -> dict[str, Any]:
        """A random point of the box, as the random suite draws it."""
        return {p.name: p.draw(rng) for p in self.box(duration_s)}

    def sample(self, rng: np.random.Generator, duration_s: float, fault_rate: float = DEFAULT_FAULT_RATE
               ) -> EpisodeSetup:
        return self.build(self.draw_parameters(rng, duration_s), duration_s, fault_rate)


def _u(rng: np.random.Generator, low: float, high: float) -> float:
    return float(rng.uniform(low, high))


def _event_time(name: str, duration_s: float, earliest: float = 3.0, room: float = 8.0) -> Param:
    """An event time [s]: after ``earliest`` and at least ``room`` before the episode ends (when the episode is
    too short for that, fixed at its middle)."""
    latest = duration_s - room
    if latest > earliest:
        return Param(name, "float", earliest, latest)
    return Param(name, "float", duration_s / 2.0, duration_s / 2.0)


def _f(name: str, low: float, high: float) -> Param:
    return Param(name, "float", low, high)


def _hard_brake_box(duration_s):
    return (_f("lead_gap_m", 15.0, 35.0), _f("lead_speed", 8.0, 12.0), _event_time("lead_brake_time_s", duration_s),
            _f("lead_brake_decel", 6.0, 9.0))


def _hard_brake(p, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(p)
    return EpisodeSetup(scenario=drawn, drawn=drawn)


def _cut_out_box(duration_s):
    return (_f("lead_gap_m", 15.0, 30.0), _f("lead_speed", 8.0, 12.0), _f("stopped_car_s_m", 100.0, 160.0),
            _f("lead_cut_out_gap_m", 15.0, 30.0), _f("lead_cut_out_lateral_time_s", 0.4, 0.8))


def _cut_out(p, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(p)
    scenario = {k: v for k, v in drawn.items() if k != "stopped_car_s_m"}
    scenario["obstacle_rows"] = ((drawn["stopped_car_s_m"], (1,)),)
    return EpisodeSetup(scenario=scenario, drawn=drawn)


def _cut_in_box(duration_s):
    return (_event_time("cut_in_time_s", duration_s, room=6.0), _f("cut_in_gap_m", 3.0, 10.0),
            _f("cut_in_lateral_time_s", 0.3, 0.8), _f("cut_in_speed_ratio", 0.7, 1.0))


def _cut_in(side: int) -> Callable[[Mapping[str, Any], float, float], EpisodeSetup]:
    def build(p, duration_s, fault_rate) -> EpisodeSetup:
        drawn = dict(p)
        return EpisodeSetup(scenario={**drawn, "cut_in_lane": 1 + side}, drawn=drawn)
    return build


def _truck_box(duration_s):
    return (Param("n_trucks", "int", 3, 5),)


def _truck(p, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(p)
    return EpisodeSetup(scenario={**drawn, "truck_length_range": (12.0, 16.0), "truck_width": 2.5,
                                  "truck_speed_range": (6.0, 9.0)}, drawn=drawn)


def _stalled_lane(rng: np.random.Generator) -> int:
    return 1 if rng.random() < 0.5 else int(rng.choice([0, 2]))  # the ego's lane with p = 0.5, else a neighbour


def _stalled_box(duration_s):
    return (Param("stalled_lane", "categorical", choices=(0, 1, 2), sample=_stalled_lane),
            _f("stalled_s_m", 90.0, 180.0), _f("discovered_at_m", 40.0, 80.0))


def _stalled(p, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(p)
    return EpisodeSetup(scenario={"obstacle_rows": ((drawn["stalled_s_m"], (drawn["stalled_lane"],)),)},
                        perception=PerceptionFaults(static_visible_within_m=drawn["discovered_at_m"]), drawn=drawn)


def _dense_box(duration_s):
    return (Param("n_traffic", "int", 32, 40),)  # of which 1-3 may not fit a safe gap: 30+ on the road


def _dense(p, duration_s, fault_rate) -> EpisodeSetup:
    drawn = dict(p)
    # a longer window, recycled like the congested variant, so that 30-40 vehicles fit and stay around the ego
    return EpisodeSetup(scenario={**drawn, "traffic_ahead_m": 320.0, "recycle": True, "recycle_ahead_m": 360.0,
                                  "recycle_slot_m": (280.0, 320.0)}, drawn=drawn)


def _lanes_box(duration_s):
    # the start lane: 2 lanes: either; 4 lanes: one of the two middle ones (start_lane_index 0 or 1 of them)
    return (Param("n_lanes", "categorical", choices=(2, 4), sample=lambda rng: int(rng.choice([2, 4]))),
            _f("lane_width", 3.0, 3.75), Param("start_lane_index", "int", 0, 1))


def _lanes(p, duration_s, fault_rate) -> EpisodeSetup:
    n_lanes = p["n_lanes"]
    drawn = dict(n_lanes=n_lanes, lane_width=p["lane_width"], ego_start_lane=p["start_lane_index"] + (n_lanes == 4),
                 n_traffic=int(round(16 * n_lanes / 3)))  # the paper variant's density per lane
    return EpisodeSetup(scenario=drawn, drawn=drawn)


def _no_box(duration_s):
    return ()


def _noisy(p, duration_s, fault_rate) -> EpisodeSetup:
    faults = PerceptionFaults(position_noise_m=0.2, speed_noise_mps=0.2, drop_probability=0.02, drop_steps=(2, 5),
                              actuator_delay_steps=1)
    return EpisodeSetup(perception=faults, drawn={})


def _faults(p, duration_s, fault_rate) -> EpisodeSetup:
    return EpisodeSetup(fault_rate=fault_rate, drawn={"fault_rate": fault_rate})


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("hard-brake", "the ego lane's leader brakes hard to a standstill at a random time",
           {"lead_gap_m": "15-35 m bumper gap ahead of the ego", "lead_speed": "8-12 m/s until the event",
            "lead_brake_time_s": "3 s to (duration - 8 s)", "lead_brake_decel": "6-9 m/s^2, to a stop"}, _hard_brake_box, _hard_brake),
    Family("cut-out", "the leader changes lane late and reveals a stopped car in the ego's lane",
           {"lead_gap_m": "15-30 m", "lead_speed": "8-12 m/s", "stopped_car_s_m": "100-160 m ahead of the ego's start",
            "lead_cut_out_gap_m": "it leaves when 15-30 m from the stopped car (into a side lane where the car behind "
                                  "need not brake harder than 2 m/s^2; boxed in, it brakes for the stopped car)",
            "lead_cut_out_lateral_time_s": "0.4-0.8 s"}, _cut_out_box, _cut_out),
    Family("cut-in-left", "a car in the left lane cuts in sharply in front of the ego",
           {"cut_in_time_s": "3 s to (duration - 6 s)", "cut_in_gap_m": "3-10 m",
            "cut_in_lateral_time_s": "0.3-0.8 s", "cut_in_speed_ratio": "0.7-1.0 of its speed"}, _cut_in_box, _cut_in(+1)),
    Family("cut-in-right", "a car in the right lane cuts in sharply in front of the ego",
           {"cut_in_time_s": "3 s to (duration - 6 s)", "cut_in_gap_m": "3-10 m",
            "cut_in_lateral_time_s": "0.3-0.8 s", "cut_in_speed_ratio": "0.7-1.0 of its speed"}, _cut_in_box, _cut_in(-1)),
    Family("truck", "slow long vehicles among the traffic",
           {"n_trucks": "3-5 of the 16 vehicles", "size": "12-16 m x 2.5 m", "speed": "6-9 m/s"}, _truck_box, _truck),
    Family("stalled", "a stopped car in a lane ahead, seen only late",
           {"stalled_lane": "the ego's (p = 0.5) or a neighbour", "stalled_s_m": "90-180 m ahead",
            "discovered_at_m": "perceived from 40-80 m bumper gap on"}, _stalled_box, _stalled),
    Family("dense", "30+ vehicles, re-spawned ahead",
           {"n_traffic": "32-40 requested within -40..320 m (a vehicle without a safe gap is dropped: 30-40 placed)", "recycled": "yes, reappearing 280-320 m ahead"}, _dense_box, _dense),
    Family("lanes", "other lane counts and widths",
           {"n_lanes": "2 or 4", "lane_width": "3.0-3.75 m", "n_traffic": "16 per 3 lanes (11 or 21)"}, _lanes_box, _lanes),
    Family("noisy", "perception noise, dropped vehicles, one step of actuator delay",
           {"position_noise": "sigma 0.2 m (s and d)", "speed_noise": "sigma 0.2 m/s",
            "dropouts": "each vehicle, each step, p = 0.02 to vanish for 2-5 steps",
            "actuator_delay": "1 step (0.1 s)"}, _no_box, _noisy),
    Family("faults", "injected solver failures, NaN outputs and exceptions",
           {"fault_rate": f"{DEFAULT_FAULT_RATE:g} per solver call (default), a third each: failed status, "
                          "NaN solution, exception"}, _no_box, _faults),
)}


def families(names: list[str] | tuple[str, ...] | None) -> list[Family]:
    """The named families in the suite's order (all without names); an unknown name is a ConfigError."""
    if not names:
        return list(FAMILIES.values())
    unknown = [n for n in names if n not in FAMILIES]
    if unknown:
        raise ConfigError(f"--families: unknown family '{unknown[0]}'; allowed: {', '.join(FAMILIES)}")
    return [f for f in FAMILIES.values() if f.name in set(names)]
