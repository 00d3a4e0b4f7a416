"""The ego's plant for backends that do not simulate it themselves (replay, SUMO).

It is the same plant the highway-env backend drives: highway-env's kinematic bicycle with slip
(:class:`highway_env.vehicle.kinematics.Vehicle`, no road attached), with the same conversion of the planner's
``[v, delta_f]`` and the same clipping of raw plant inputs (:func:`act_on_command`, :func:`act_on_plant_input`,
which the highway-env backend calls for its own ego), so an agent meets
one vehicle whatever moves the traffic. Frames as in :mod:`tendency.scenarios.highway`: ``x = s``, ``y = -d``,
highway-env's heading and steering negated.
"""
from __future__ import annotations

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.control import acceleration_for_speed, plant_steering_for_bicycle


def act_on_command(config: ScenarioConfig, ego: Vehicle, v_command: float, delta_f: float) -> None:
    """Set ``ego``'s plant inputs for the next policy step from the planner's ``[v, delta_f]``."""
    accel = acceleration_for_speed(v_command, ego.speed, config.dt, config.max_accel, config.max_decel)
    # Our heading is highway-env's negated, so is the steering angle.
    steering = -plant_steering_for_bicycle(delta_f, config.vehicle.wheelbase, ego.LENGTH)
    ego.act({"acceleration": accel, "steering": steering})


def act_on_plant_input(config: ScenarioConfig, ego: Vehicle, accel: float, steering: float) -> tuple[float, float]:
    """Set ``ego``'s raw plant inputs for the next policy step (no planner command in between).

    ``accel`` [m/s^2] is clipped to ``[-max_decel, max_accel]`` and, as a brake holds a car at a standstill (no
    reverse gear), to ``>= -speed / dt``; ``steering`` [rad] is the plant's wheel angle in our frame (positive =
    turn left), clipped to the angle with the same yaw rate as the bicycle's ``max_steer``, and negated for
    highway-env. Returns the ``(accel, steering)`` applied, our frame.
    """
    c = config
    accel = float(np.clip(accel, max(-c.max_decel, -max(ego.speed, 0.0) / c.dt), c.max_accel))
    bound = plant_steering_for_bicycle(c.max_steer, c.vehicle.wheelbase, ego.LENGTH)
    steering = float(np.clip(steering, -bound, bound))
    ego.act({"acceleration": accel, "steering": -steering})
    return accel, steering


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


def curve_step(vehicle: Vehicle, x_before: float, y_before: float, kappa: float, *, turn: bool) -> None:
    """Put a road's curvature ``kappa`` [1/m] into the step ``vehicle`` just took in road coordinates (``x = s``,
    ``y = -d``), from ``(x_before, y_before)``.

    The highway-env step moved the vehicle as on a straight road; on a curve of curvature kappa at distance ``d``
    from the reference line a world distance ``ds (1 - kappa d)`` is covered per ``ds`` of road, so ``ds`` is
    the straight step over ``1 - kappa d``. ``turn``: the road also turns under the vehicle (the heading relative
    to the road falls by ``kappa ds``): the ego, whose planner steers into the bend; traffic is modelled as
    following its lane exactly, its lateral controller holding the lane's heading.
    """
    if kappa == 0.0:
        return
    ds = (float(vehicle.position[0]) - x_before) / (1.0 + kappa * y_before)  # 1 - kappa d with d = -y
    vehicle.position[0] = x_before + ds
    if turn:
        vehicle.heading += kappa * ds  # our heading is highway-env's negated
    vehicle.on_state_update()


class EgoPlant:
    """The ego vehicle in Frenet coordinates, stepped ``config.substeps`` times per policy step."""

    def __init__(self, config: ScenarioConfig, state: np.ndarray, curvature_at=None) -> None:
        """``state``: the initial ``[s, d, heading, speed]``; ``curvature_at``: s -> the road's curvature [1/m] on a
        curved road (``LaneMap.curvature_at``; the plant's steps follow it, :func:`curve_step`), None: straight."""
        self.config = config
        self.curvature_at = curvature_at
        s, d, heading, speed = (float(x) for x in state)
        self.vehicle = Vehicle(None, np.array([s, 0.0 - d]), heading=-heading, speed=speed)
        self.vehicle.LENGTH, self.vehicle.WIDTH = config.vehicle.length, config.vehicle.width

    def apply_control(self, v_command: float, delta_f: float) -> None:
        """Plant inputs for the next policy step from the planner's ``[v, delta_f]``."""
        act_on_command(self.config, self.vehicle, v_command, delta_f)

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        """Raw plant inputs, clipped (:func:`act_on_plant_input`); returns them."""
        return act_on_plant_input(self.config, self.vehicle, accel, steering)

    def advance(self) -> None:
        """One policy step: ``substeps`` integration steps of ``1 / sim_frequency``."""
        dt = 1.0 / self.config.sim_frequency
        for _ in range(self.config.substeps):
            x, y = float(self.vehicle.position[0]), float(self.vehicle.position[1])
            self.vehicle.step(dt)
            if self.curvature_at is not None:
                curve_step(self.vehicle, x, y, float(self.curvature_at(x)), turn=True)

    def state(self) -> np.ndarray:
        """(4,) ``[s, d, heading, speed]``."""
        e = self.vehicle
        return np.array([e.position[0], 0.0 - e.position[1], _wrap(-e.heading), e.speed])
