"""Replay of recorded traffic (a CommonRoad scenario): the ego replaces one recorded vehicle.

An episode: the ego takes the place of one vehicle that is recorded over the whole window (episode ``k`` of
an evaluation takes the ``k``-th of :attr:`Recording.tracked`, ascending obstacle id; ``reset`` without the
``ego_vehicle`` option draws one from the episode's seed), starts from that vehicle's recorded state and
is driven by the agent through :class:`~tendency.scenarios.ego.EgoPlant` (moved sideways where the ego's wider
box would start over a road edge: :meth:`ReplaySimulator.start_state`). Every other vehicle follows its
recording, whatever the ego does (non-reactive traffic), with its own length and width. The replaced
human's recorded drive is kept as the reference an episode is paired with (:meth:`human_reference`).

Reactive replay (``config.reactive``): a recorded vehicle **hands over** to the Intelligent Driver Model once it
comes within its braking distance of the ego or of a vehicle that already handed over: it is behind that
vehicle, their lateral extents (box corners' ``d``, each widened by ``LATERAL_MARGIN_M``) overlap, and its bumper
gap to it is below ``v**2 / (2 b) + s0`` (its speed ``v``; ``b`` and ``s0`` the comfortable deceleration and
minimum gap of ``REACTIVE_IDM``). From then on it is simulated: IDM car-following
(:func:`tendency.prediction.idm.idm_acceleration` with ``REACTIVE_IDM``, braking at most ``REACTIVE_MAX_DECEL``)
behind the nearest vehicle ahead whose lateral extent overlaps its own (the ego, a recorded or a simulated
car), starting from its recorded speed, with its largest recorded speed as desired speed; it keeps its lateral
position with its heading along the road (lane-keeping, no lane changes) and stays on the road after its
recording ends. Handovers chain within one step (a car behind a car that just handed over may hand over too).
Every other vehicle follows its recording. :meth:`ReplaySimulator.handovers` lists who handed over, when and
behind whom; ``traffic_crashes`` counts contacts between a simulated car and any other traffic vehicle.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from tendency.collision import box_corners, boxes_overlap, min_box_distance
from tendency.errors import ConfigError
from tendency.perception.scene import D, HEADING, S, SPEED, LaneMap, local_road
from tendency.prediction.idm import IdmParams, idm_acceleration
from tendency.scenarios.commonroad import Recording, load_recording
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.ego import EgoPlant

_S_MARGIN_M = 500.0  # [m] the observation's s bounds beyond the recorded road
START_EDGE_CLEARANCE_M = 0.1  # [m] the ego's box starts at least this far inside the road edges (the planner's
# road margin)
# Handed-over vehicles (reactive replay): highway-env's IDM traffic parameters (a = 3 m/s^2, b = 5 m/s^2, delta = 4,
# T = 1.5 s, s0 = 5 m bumper to bumper)
REACTIVE_IDM = IdmParams(time_headway=1.5, max_accel=3.0, exponent=4.0, comfort_decel=5.0, min_gap=5.0)
REACTIVE_MAX_DECEL = 9.0  # [m/s^2] a handed-over car's hardest braking (the planner's assumed leader braking)
LATERAL_MARGIN_M = 0.3  # [m] two vehicles share a lane corridor when their lateral extents, each widened by this,
# overlap


def start_band(lanes: LaneMap, s: float, length: float) -> tuple[float, float]:
    """``(low, high)`` [m]: where the ego's box may start across the road at ``s``, ``START_EDGE_CLEARANCE_M`` inside
    the edges its first scene has (:func:`~tendency.perception.scene.local_road`): a replay's and an interactive
    folder's start."""
    road = local_road(lanes, s, length)
    return road.right_edge + START_EDGE_CLEARANCE_M, road.left_edge - START_EDGE_CLEARANCE_M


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
        self.reactive = bool(config.reactive)
        self._sim: dict[int, np.ndarray] = {}  # row -> simulated [s, d, heading, speed] of a handed-over vehicle
        self._desired = np.nanmax(rec.states[:, :, SPEED], axis=1)  # a handed-over car's desired speed [m/s]
        self._handovers: list[tuple[int, float, int]] = []  # (obstacle id, time [s], id of the vehicle ahead; -1 ego)
        self._touching: set[tuple[int, int]] = set()  # pairs of rows in contact (one of them simulated)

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
        self._sim, self._handovers, self._touching, self.traffic_crashes = {}, [], set(), 0
        self._select_present()
        if self.reactive:
            self._hand_over()

    def start_state(self, row: int) -> np.ndarray:
        """The ego's start: the replaced vehicle's recorded state at the first step, moved sideways just enough
        that the ego's box keeps ``START_EDGE_CLEARANCE_M`` inside the road's edges (a recorded car narrower
        than the ego may hug an edge line; the ego's box would start off the road)."""
        state = self.recording.states[row, 0].copy()
        geo, lanes = self.config.vehicle, self.lane_map
        d = box_corners(state[:2], state[HEADING], geo.length, geo.width)[:, 1]
        low, high = start_band(lanes, float(state[S]), geo.length)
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
        accel = self._idm_accelerations() if self._sim else {}  # from the scene before the step
        self._ego.advance()
        self._step = min(self._step + 1, self.recording.n_steps - 1)
        dt = self.recording.dt
        for row, a in accel.items():
            state = self._sim[row]
            v = float(state[SPEED])
            if v + a * dt >= 0.0:
                state[S] += v * dt + 0.5 * a * dt * dt
                state[SPEED] = v + a * dt
            else:  # stops within the step
                state[S] += v * v / (-2.0 * a)
                state[SPEED] = 0.0
        self._select_present()
        if self.reactive:
            self._hand_over()
            self._count_traffic_contacts()

    def cut_in_event(self) -> None:
        """A replay has no scripted cut-in."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    # --- states ------------------------------------------------------------------------------------
    def ego_state(self) -> np.ndarray:
        return self._ego.state()

    def traffic_states(self) -> np.ndarray:
        states = self.recording.states[self._present, self._step].copy()
        for i, row in enumerate(self._present.tolist()):
            if row in self._sim:
                states[i] = self._sim[row]
        return states

    def handovers(self) -> dict[str, np.ndarray]:
        """The episode's handovers so far, in order: ``vehicle_id`` (obstacle id), ``time_s`` and ``behind_id``
        (the vehicle it came within its braking distance of; -1 for the ego). Empty without ``reactive``."""
        rows = self._handovers
        return {"vehicle_id": np.array([r[0] for r in rows], dtype=int),
                "time_s": np.array([r[1] for r in rows], dtype=float),
                "behind_id": np.array([r[2] for r in rows], dtype=int)}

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
        recorded = rec.present[self._others, self._step]
        if self._sim:  # a handed-over vehicle stays after its recording ends
            recorded = recorded | np.isin(self._others, list(self._sim))
        self._present = self._others[recorded]
        self.traffic_ids = rec.ids[self._present].copy()
        self.traffic_static = np.zeros(self._present.size, dtype=bool)


    # --- reactive traffic ----------------------------------------------------------------------------
    def _vehicles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The scene's vehicles, the ego first: rows (-1: the ego), states (n, 4), sizes (n, 2) and lateral
        extents (n, 2) [lowest, highest corner d]."""
        geo = self.config.vehicle
        rows = np.concatenate([[-1], self._present]).astype(int)
        states = np.vstack([self._ego.state()[None, :], self.traffic_states()])
        sizes = np.vstack([[[geo.length, geo.width]], self.recording.sizes[self._present]])
        d = box_corners(states[:, :2], states[:, HEADING], sizes[:, 0], sizes[:, 1])[..., 1]
        return rows, states, sizes, np.stack([d.min(axis=1), d.max(axis=1)], axis=1)

    @staticmethod
    def _corridor(extent: np.ndarray, extents: np.ndarray) -> np.ndarray:
        """Which ``extents`` (n, 2) overlap ``extent`` (2,) laterally, both widened by ``LATERAL_MARGIN_M``."""
        return (extents[:, 0] < extent[1] + 2 * LATERAL_MARGIN_M) & (extent[0] < extents[:, 1] + 2 * LATERAL_MARGIN_M)

    def _hand_over(self) -> None:
        """Hand every recorded vehicle within its braking distance of the ego or of a simulated vehicle over to
        IDM (module doc), repeated until no more do in this scene."""
        p = REACTIVE_IDM
        while True:
            rows, states, sizes, extents = self._vehicles()
            simulated = np.array([r == -1 or r in self._sim for r in rows.tolist()])
            new = []
            for i in np.flatnonzero(~simulated):
                v = max(float(states[i, SPEED]), 0.0)
                ahead = simulated & (states[:, S] > states[i, S]) & self._corridor(extents[i], extents)
                if not ahead.any():
                    continue
                gaps = np.where(ahead, states[:, S] - states[i, S] - 0.5 * (sizes[:, 0] + sizes[i, 0]), np.inf)
                j = int(np.argmin(gaps))
                if gaps[j] < v * v / (2.0 * p.comfort_decel) + p.min_gap:
                    new.append((int(rows[i]), int(rows[j])))
            if not new:
                return
            for row, leader in new:
                state = self.recording.states[row, self._step].copy()
                state[HEADING] = 0.0
                self._sim[row] = state
                self._handovers.append((int(self.recording.ids[row]), round(self.time, 9),
                                        -1 if leader == -1 else int(self.recording.ids[leader])))

    def _idm_accelerations(self) -> dict[int, float]:
        """Each simulated vehicle's IDM acceleration [m/s^2] behind the nearest vehicle ahead in its corridor."""
        rows, states, sizes, extents = self._vehicles()
        accel = {}
        for i, row in enumerate(rows.tolist()):
            if row not in self._sim:
                continue
            ahead = (states[:, S] > states[i, S]) & self._corridor(extents[i], extents)
            ahead[i] = False
            gap, closing = math.inf, 0.0
            if ahead.any():
                gaps = np.where(ahead, states[:, S] - states[i, S] - 0.5 * (sizes[:, 0] + sizes[i, 0]), np.inf)
                j = int(np.argmin(gaps))
                gap = float(gaps[j])
                closing = float(states[i, SPEED] - states[j, SPEED] * math.cos(states[j, HEADING]))
            desired = max(float(self._desired[row]), float(states[i, SPEED]))
            a = float(idm_acceleration(float(states[i, SPEED]), desired, gap, closing, REACTIVE_IDM))
            accel[row] = min(max(a, -REACTIVE_MAX_DECEL), REACTIVE_IDM.max_accel)
        return accel

    def _count_traffic_contacts(self) -> None:
        """Count each new contact between a simulated vehicle and another traffic vehicle in ``traffic_crashes``."""
        if not self._sim:
            return
        rows, states, sizes, _ = self._vehicles()
        rows, states, sizes = rows[1:], states[1:], sizes[1:]
        touching = set()
        for i, row in enumerate(rows.tolist()):
            if row not in self._sim:
                continue
            hit = boxes_overlap(states[i, :3], states[:, :3], sizes[i, 0], sizes[i, 1], sizes[:, 0], sizes[:, 1])
            hit[i] = False
            touching |= {tuple(sorted((row, int(other)))) for other in rows[hit].tolist()}
        self.traffic_crashes += len(touching - self._touching)
        self._touching = touching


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
