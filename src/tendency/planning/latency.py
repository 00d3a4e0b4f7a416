"""Actuator latency: detected from the vehicle's own feedback and compensated before planning.

A vehicle may apply a command one or more control steps after the planner sent it (an actuator or bus delay).
A planner that ignores this plans from a state that its last commands will already have moved on from, and
its rate limits start from a steering angle the vehicle is about to leave: closed-loop, a hard lateral
manoeuvre (a relaxed plan pulling back to the lane centre, an emergency plan straightening up) overshoots,
and near a road edge the overshoot can take a corner over it.

:class:`LatencyCompensator` keeps the last few commands the planner sent. Each step the scene reports the
control the vehicle applied over the last step (``Scene.ego_control``, as a steering sensor would); the
smallest lag ``j`` whose sent steering equals it is the delay, and the ``j`` commands sent since are still in
flight. The planner then plans from the scene those commands will bring about: the ego rolled through them
by the kinematic bicycle, the traffic moved on at constant velocity for the same time, the applied control
being the last command in flight — the standard latency compensation of vehicle MPC, with the delay read
from the feedback rather than configured. With no delay (the applied steering is the last one sent), or when
nothing matches (the plant clipped a command, the first steps of an episode), the scene is left as it is, so a
vehicle without latency drives exactly as before.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from tendency.perception.scene import D, HEADING, S, SPEED, Scene
from tendency.planning.model import bicycle_step

MAX_LAG_STEPS = 3  # the longest delay looked for [control steps]
# [rad] a sent and an applied steering angle are the same command within this (the simulators receive float32)
STEER_MATCH_TOLERANCE = 1e-5


class LatencyCompensator:
    """Detects the delay between sent and applied commands and rolls the scene forward through the commands
    still in flight (module doc). One per planner; :meth:`reset` at the start of every episode."""

    def __init__(self, dt: float, wheelbase: float, max_lag: int = MAX_LAG_STEPS) -> None:
        self.dt, self.wheelbase, self.max_lag = float(dt), float(wheelbase), int(max_lag)
        self._sent: deque[tuple[float, float]] = deque(maxlen=self.max_lag + 1)
        self.lag = 0  # the delay detected at the last call [steps]

    def reset(self) -> None:
        self._sent.clear()
        self.lag = 0

    def sent(self, control: np.ndarray) -> None:
        """Record the command this step sends to the vehicle."""
        v, steer = (float(x) for x in np.asarray(control, dtype=float)[:2])
        if math.isfinite(v) and math.isfinite(steer):
            self._sent.append((v, steer))
        else:  # never happens for a ladder's answer; keep the history aligned with the steps all the same
            self._sent.append((float("nan"), float("nan")))

    def detect(self, scene: Scene) -> int:
        """The delay [steps] the last applied control shows: the smallest ``j`` such that the command sent
        ``j + 1`` steps ago has the applied steering; 0 when the last one has it or none has."""
        applied = float(np.asarray(scene.ego_control, dtype=float)[1])
        sent = list(self._sent)
        if not math.isfinite(applied):
            return 0
        for j in range(min(len(sent), self.max_lag + 1)):
            if abs(sent[-1 - j][1] - applied) <= STEER_MATCH_TOLERANCE:
                return j
        return 0

    def compensate(self, scene: Scene) -> Scene:
        """The scene the commands in flight will bring about (``scene`` itself when none are)."""
        self.lag = lag = self.detect(scene)
        if lag == 0:
            return scene
        in_flight = list(self._sent)[-lag:]
        ego = np.asarray(scene.ego, dtype=float)
        pose = (float(ego[S]), float(ego[D]), float(ego[HEADING]))
        for v, steer in in_flight:
            pose = bicycle_step(pose, max(v, 0.0), float(np.tan(steer)), self.dt, self.wheelbase)
        new_ego = np.array([pose[0], pose[1], pose[2], max(in_flight[-1][0], 0.0)])
        horizon = lag * self.dt
        traffic = np.array(scene.traffic, dtype=float, copy=True)
        if traffic.size:
            traffic[:, S] += traffic[:, SPEED] * np.cos(traffic[:, HEADING]) * horizon
            traffic[:, D] += traffic[:, SPEED] * np.sin(traffic[:, HEADING]) * horizon
        return dataclasses.replace(scene, time=float(scene.time) + horizon, ego=new_ego, traffic=traffic,
                                   ego_control=np.array(in_flight[-1], dtype=float))
