"""What the agent perceives in a stress episode: the true scene with noise, dropouts and late discovery.

The simulator keeps the truth (collisions and gaps are judged on it); the agent is handed
:meth:`Perception.perceive` of it each step:

- Gaussian noise on every vehicle's ``s``, ``d`` (``position_noise_m``) and speed (``speed_noise_mps``);
- dropouts: each step every visible vehicle starts, with ``drop_probability``, to be missing from the scene for
  a number of steps drawn from ``drop_steps``;
- late discovery: stationary obstacles are left out until their bumper gap to the ego is at most
  ``static_visible_within_m`` (a stopped car behind a crest, or beyond what the sensors resolve).

Actuator delay (``actuator_delay_steps``) is applied by the episode loop: the vehicle gets the control the
agent chose that many steps earlier.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tendency.perception.scene import D, S, SPEED, Scene


@dataclass(frozen=True)
class PerceptionFaults:
    position_noise_m: float = 0.0  # sigma [m] on s and d
    speed_noise_mps: float = 0.0  # sigma [m/s]
    drop_probability: float = 0.0  # per vehicle and step: it starts a dropout
    drop_steps: tuple[int, int] = (2, 5)  # a dropout lasts this many steps (inclusive range)
    static_visible_within_m: float | None = None  # stationary obstacles perceived only within this bumper gap [m]
    actuator_delay_steps: int = 0  # the vehicle applies the control chosen this many steps earlier

    @property
    def active(self) -> bool:
        """Whether the agent's scene differs from the truth at all."""
        return bool(self.position_noise_m or self.speed_noise_mps or self.drop_probability
                    or self.static_visible_within_m is not None)


class Perception:
    """Turns the true scene into the agent's (see the module doc); one per episode, its own random stream."""

    def __init__(self, faults: PerceptionFaults, rng: np.random.Generator, static: np.ndarray,
                 ego_length: float) -> None:
        self.faults, self.rng = faults, rng
        self.static = np.asarray(static, dtype=bool)  # (n,) which traffic rows are stationary obstacles
        self.ego_length = ego_length
        self._dropped_until: dict[int, int] = {}  # vehicle id -> first step it is seen again
        self._step = 0
        self.dropouts = 0  # dropouts started (reported)

    def perceive(self, scene: Scene) -> Scene:
        f = self.faults
        step, self._step = self._step, self._step + 1
        if not f.active or scene.traffic.shape[0] == 0:
            return scene
        n = scene.traffic.shape[0]
        sizes = scene.traffic_sizes(self.ego_length, 2.0)
        visible = np.ones(n, dtype=bool)
        if f.static_visible_within_m is not None and self.static.shape[0] == n:
            gap = np.abs(scene.traffic[:, S] - scene.ego[S]) - (sizes[:, 0] + self.ego_length) / 2.0
            visible &= ~self.static | (gap <= f.static_visible_within_m)
        if f.drop_probability > 0:
            ids = scene.traffic_ids
            starts = self.rng.random(n) < f.drop_probability
            lasts = self.rng.integers(f.drop_steps[0], f.drop_steps[1] + 1, size=n)
            for k in range(n):
                vid = int(ids[k])
                if self._dropped_until.get(vid, -1) > step:
                    visible[k] = False
                elif starts[k]:
                    self._dropped_until[vid] = step + int(lasts[k])
                    self.dropouts += 1
                    visible[k] = False
        traffic = scene.traffic.copy()
        if f.position_noise_m:
            traffic[:, [S, D]] += self.rng.normal(0.0, f.position_noise_m, size=(n, 2))
        if f.speed_noise_mps:
            traffic[:, SPEED] = np.maximum(traffic[:, SPEED] + self.rng.normal(0.0, f.speed_noise_mps, size=n), 0.0)
        return dataclasses.replace(scene, traffic=traffic[visible], traffic_ids=scene.traffic_ids[visible],
                                   traffic_size=sizes[visible])
