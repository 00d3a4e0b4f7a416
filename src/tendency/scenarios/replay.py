"""Replay of recorded traffic (a CommonRoad scenario): the ego replaces one recorded vehicle.

An episode: the ego takes the place of one vehicle that is recorded over the whole window (episode ``k`` of
an evaluation takes the ``k``-th of :attr:`Recording.tracked`, ascending obstacle id; ``reset`` without the
``ego_vehicle`` option draws one from the episode's seed), starts from that vehicle's recorded state and
is driven by the agent through :class:`~tendency.scenarios.ego.EgoPlant` (moved sideways where the ego's wider
box would start over a road edge: :meth:`ReplaySimulator.start_state`). Every other vehicle follows its
recording, whatever the ego does (non-reactive traffic), with its own length and width. The replaced
human's recorded drive is kept as the reference an episode is paired with (:meth:`human_reference`).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from tendency.collision import box_corners, min_box_distance
from tendency.errors import ConfigError
from tendency.perception.scene import D, HEADING, S
from tendency.scenarios.commonroad import Recording, load_recording
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import EgoPlant

_S_MARGIN_M = 500.0  # [m] the observation's s bounds beyond the recorded road
START_EDGE_CLEARANCE_M = 0.1  # [m] the ego's box starts at least this far inside the road edges (the planner's
# road margin)


class ReplaySimulator:
    """Recorded traffic of ``config.scenario_file`` around an ego that replaces one recorded vehicle."""

    def __init__(self, config: ScenarioConfig) -> None:
        if config.scenario_file is None:
            raise ConfigError("scenario setting 'scenario_file': a replay needs a CommonRoad scenario file")
        self.config = config
        self.recording: Recording = load_recording(config.scenario_file)
        rec = self.recording
        if abs(rec.dt - config.dt) > 1e-9:
            raise ConfigError(f"--scenario-file: recorded with time step {rec.dt} s; the policy step is "
                              f"{config.dt} s (they must be equal)")
        if not rec.tracked.size:
            raise ConfigError(f"--scenario-file: no vehicle of {rec.scenario_id} is recorded over the whole "
                              f"window (none can be replaced by the ego)")
        self.lane_map = rec.lane_map
        self.x_start = float(np.nanmin(rec.states[:, :, S])) - _S_MARGIN_M
        self.x_end = max(float(np.nanmax(rec.states[:, :, S])), rec.lane_map.route_length) + _S_MARGIN_M
        self.traffic_crashes = 0  # recorded traffic does not collide (it is not simulated)
        self.replaced = -1  # row of the recording the ego replaces
        self._others = np.zeros(0, dtype=int)
        self._step = 0
        self._ego: EgoPlant | None = None
        self.traffic_ids = np.zeros(0, dtype=int)
        self.traffic_static = np.zeros(0, dtype=bool)

    @property
    def n_episodes(self) -> int:
        """How many different episodes the recording offers: one per vehicle tracked over the whole window."""
        return int(self.recording.tracked.size)

    # --- episode -----------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, options: dict[str, Any] | None = None) -> None:
        """``options["ego_vehicle"] = k``: replace the ``k``-th tracked vehicle; else one drawn from ``rng``."""
        tracked = self.recording.tracked
        k = (options or {}).get("ego_vehicle")
        if k is None:
            k = int(rng.integers(tracked.size))
        if not (isinstance(k, (int, np.integer)) and 0 <= k < tracked.size):
            raise ConfigError(f"reset option 'ego_vehicle' = {k!r}: must be an index in 0..{tracked.size - 1} "
                              f"(the vehicles tracked over the whole window)")
        self.replaced = int(tracked[k])
        self._others = np.flatnonzero(np.arange(len(self.recording.ids)) != self.replaced)
        self._step = 0
        self._ego = EgoPlant(self.config, self.start_state(self.replaced))
        self._select_present()

    def start_state(self, row: int) -> np.ndarray:
        """The ego's start: the replaced vehicle's recorded state at the first step, moved sideways just enough
        that the ego's box keeps ``START_EDGE_CLEARANCE_M`` inside the road's edges (a recorded car narrower
        than the ego may hug an edge line; the ego's box would start off the road)."""
        state = self.recording.states[row, 0].copy()
        geo, lanes = self.config.vehicle, self.lane_map
        d = box_corners(state[:2], state[HEADING], geo.length, geo.width)[:, 1]
        low, high = lanes.right_edge + START_EDGE_CLEARANCE_M, lanes.left_edge - START_EDGE_CLEARANCE_M
        if d.min() < low:
            state[D] += low - d.min()
        elif d.max() > high:
            state[D] -= d.max() - high
        return state

    @property
    def time(self) -> float:
        return self._step * self.recording.dt

    @property
    def steps_left(self) -> int:
        """Recorded steps after the current one."""
        return self.recording.n_steps - 1 - self._step

    def apply_control(self, v_command: float, delta_f: float) -> None:
        self._ego.apply_control(v_command, delta_f)

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        return self._ego.apply_plant_input(accel, steering)

    def advance(self) -> None:
        """One policy step: the ego's plant, and every recorded vehicle to its next recorded state. Past the
        recording's end the traffic stands where it was last recorded (the env's time limit, set to the
        window, ends an episode before that)."""
        self._ego.advance()
        self._step = min(self._step + 1, self.recording.n_steps - 1)
        self._select_present()

    def cut_in_event(self) -> None:
        """A replay has no scripted cut-in."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    # --- states ------------------------------------------------------------------------------------
    def ego_state(self) -> np.ndarray:
        return self._ego.state()

    def traffic_states(self) -> np.ndarray:
        return self.recording.states[self._present, self._step].copy()

    def traffic_sizes(self) -> np.ndarray:
        return self.recording.sizes[self._present].copy()

    def human_reference(self) -> dict[str, np.ndarray]:
        """The replaced human's recorded drive over the whole window: ``time`` [s], ``state`` (n_steps, 4)
        and ``min_gap_m`` (n_steps,), its exact bumper-to-bumper distance to the nearest other recorded box."""
        rec = self.recording
        states = rec.states[self.replaced]
        length, width = rec.sizes[self.replaced]
        gaps = np.full(rec.n_steps, np.inf)
        for k in range(rec.n_steps):
            rows = self._others[rec.present[self._others, k]]
            if rows.size:
                gaps[k] = min_box_distance(states[k, :3], rec.states[rows, k, :3], length, width,
                                           rec.sizes[rows, 0], rec.sizes[rows, 1])
        return {"time": np.arange(rec.n_steps) * rec.dt, "state": states.copy(), "min_gap_m": gaps}

    # --- internals ---------------------------------------------------------------------------------
    def _select_present(self) -> None:
        rec = self.recording
        self._present = self._others[rec.present[self._others, self._step]]
        self.traffic_ids = rec.ids[self._present].copy()
        self.traffic_static = np.zeros(self._present.size, dtype=bool)


def replay_config(config: ScenarioConfig) -> ScenarioConfig:
    """``config`` with the road and the episode of its scenario file: lane count and widths, road length,
    the ego's desired speed (:attr:`Recording.desired_speed`; ``v_max`` raised to it if needed), and the time
    limit capped at the recorded window. Generated traffic is switched off (the recording is the traffic)."""
    rec = load_recording(config.scenario_file)
    lanes, desired = rec.lane_map, rec.desired_speed
    return dataclasses.replace(
        config, n_lanes=lanes.n_lanes, lane_widths=tuple(float(w) for w in lanes.widths),
        lane_width=float(lanes.lane_width), route_length=float(lanes.route_length),
        ego_desired_speed=desired, v_max=max(config.v_max, float(math.ceil(desired))),
        ego_initial_speed=min(config.ego_initial_speed, max(config.v_max, float(math.ceil(desired)))),
        ego_start_lane=min(config.ego_start_lane, lanes.n_lanes - 1),
        duration_s=min(config.duration_s, round(rec.duration_s, 9)), n_traffic=0, recycle=False)
