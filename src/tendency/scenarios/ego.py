"""The ego's plant for backends that do not simulate it themselves (replay, SUMO).

It is the same plant the highway-env backend drives: highway-env's kinematic bicycle with slip
(:class:`highway_env.vehicle.kinematics.Vehicle`, no road attached), with the same conversion of the planner's
``[v, delta_f]`` and the same clipping of raw plant inputs as
:meth:`~tendency.scenarios.highway.HighwaySimulator.apply_control` / ``apply_plant_input``, so an agent meets
one vehicle whatever moves the traffic. Frames as in :mod:`tendency.scenarios.highway`: ``x = s``, ``y = -d``,
highway-env's heading and steering negated.
"""
from __future__ import annotations

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.control import acceleration_for_speed, plant_steering_for_bicycle


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


class EgoPlant:
    """The ego vehicle in Frenet coordinates, stepped ``config.substeps`` times per policy step."""

    def __init__(self, config: ScenarioConfig, state: np.ndarray) -> None:
        """``state``: the initial ``[s, d, heading, speed]``."""
        self.config = config
        s, d, heading, speed = (float(x) for x in state)
        self.vehicle = Vehicle(None, np.array([s, 0.0 - d]), heading=-heading, speed=speed)
        self.vehicle.LENGTH, self.vehicle.WIDTH = config.vehicle.length, config.vehicle.width

    def apply_control(self, v_command: float, delta_f: float) -> None:
        """Plant inputs for the next policy step from the planner's ``[v, delta_f]``."""
        c, ego = self.config, self.vehicle
        accel = acceleration_for_speed(v_command, ego.speed, c.dt, c.max_accel, c.max_decel)
        steering = -plant_steering_for_bicycle(delta_f, c.vehicle.wheelbase, ego.LENGTH)
        ego.act({"acceleration": accel, "steering": steering})

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        """Raw plant inputs, clipped as :meth:`HighwaySimulator.apply_plant_input` clips them; returns them."""
        c, ego = self.config, self.vehicle
        accel = float(np.clip(accel, max(-c.max_decel, -max(ego.speed, 0.0) / c.dt), c.max_accel))
        bound = plant_steering_for_bicycle(c.max_steer, c.vehicle.wheelbase, ego.LENGTH)
        steering = float(np.clip(steering, -bound, bound))
        ego.act({"acceleration": accel, "steering": -steering})
        return accel, steering

    def advance(self) -> None:
        """One policy step: ``substeps`` integration steps of ``1 / sim_frequency``."""
        dt = 1.0 / self.config.sim_frequency
        for _ in range(self.config.substeps):
            self.vehicle.step(dt)

    def state(self) -> np.ndarray:
        """(4,) ``[s, d, heading, speed]``."""
        e = self.vehicle
        return np.array([e.position[0], 0.0 - e.position[1], _wrap(-e.heading), e.speed])
