"""Object permanence for the planner: vehicles that drop out of the scene for a moment are kept.

Perception loses vehicles for a few frames (a missed detection, an occlusion behind a truck, a sensor glitch:
the stress suite's ``noisy`` family drops each vehicle for 2-5 steps with probability 0.02 per step). Planning on
each step's scene alone, a leader that vanishes for 0.4 s turns its lane into an open road: the planner commits
to it and speeds up, and finds the car again at a gap it can no longer stop in. :class:`TrackMemory` keeps every
vehicle seen within the last ``hold_s`` seconds: one that is missing from this step's scene is put back,
predicted at constant velocity (its heading and speed) from where it was last seen, with its last size. A
vehicle that truly left (the end of a recording, a car gone out of range) is kept as long, a conservative
ghost for at most ``hold_s``.

The memory only adds vehicles that were seen and are missing now; a scene in which no vehicle ever goes missing
is planned on unchanged.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from tendency.perception.scene import D, HEADING, S, SPEED, Scene


class TrackMemory:
    """The vehicles seen in the last ``hold_s`` seconds, by id (:meth:`fill` puts the missing ones back)."""

    def __init__(self, hold_s: float, default_size: tuple[float, float]) -> None:
        self.hold_s = float(hold_s)
        self.default_size = (float(default_size[0]), float(default_size[1]))
        self._seen: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}  # id -> (time, state [s d h v], size)
        self._time: float | None = None
        self.held = 0  # vehicle-steps put back so far (for inspection)

    def reset(self) -> None:
        self._seen.clear()
        self._time = None

    def fill(self, scene: Scene) -> Scene:
        """``scene`` with every vehicle seen within ``hold_s`` that it is missing, predicted to ``scene.time``."""
        if self.hold_s <= 0:
            return scene
        now = float(scene.time)
        if self._time is not None and now < self._time:  # a new episode without a reset
            self._seen.clear()
        self._time = now
        ids = np.asarray(scene.traffic_ids, dtype=int).reshape(-1)
        if ids.shape[0] != scene.traffic.shape[0]:  # a scene without ids: nothing to track
            return scene
        sizes = scene.traffic_sizes(*self.default_size)
        for k, vid in enumerate(ids.tolist()):
            self._seen[vid] = (now, scene.traffic[k].copy(), sizes[k].copy())
        present = set(ids.tolist())
        rows, row_ids, row_sizes = [], [], []
        for vid in list(self._seen):
            seen_at, state, size = self._seen[vid]
            age = now - seen_at
            if age > self.hold_s + 1e-9:
                del self._seen[vid]
            elif vid not in present:
                predicted = state.copy()
                predicted[S] += state[SPEED] * math.cos(state[HEADING]) * age
                predicted[D] += state[SPEED] * math.sin(state[HEADING]) * age
                rows.append(predicted)
                row_ids.append(vid)
                row_sizes.append(size)
        if not rows:
            return scene
        self.held += len(rows)
        traffic = np.vstack([scene.traffic.reshape(-1, 4), np.array(rows)])
        traffic_size = None
        if scene.traffic_size is not None or any(tuple(z) != self.default_size for z in row_sizes):
            traffic_size = np.vstack([sizes.reshape(-1, 2), np.array(row_sizes)])
        return dataclasses.replace(scene, traffic=traffic, traffic_ids=np.concatenate([ids, row_ids]).astype(int),
                                   traffic_size=traffic_size)
