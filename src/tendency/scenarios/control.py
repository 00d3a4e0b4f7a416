"""Conversion of the planner's command ``[v, delta_f]`` into the simulated plant's inputs.

The planner models the ego as a kinematic bicycle with wheelbase ``L``: yaw rate ``v tan(delta_f) / L``.
highway-env's plant is a bicycle with slip, referenced at the centre of a car of length ``l``:
``beta = atan(tan(delta_p) / 2)`` and yaw rate ``v sin(beta) / (l / 2)``. The conversion chooses the plant
angle ``delta_p`` that gives the same yaw rate, so a plan's heading evolution is reproduced by the plant.
(The plant's velocity points along ``heading + beta``, a small sideslip the planner's model does not have.)
"""
from __future__ import annotations

import numpy as np

_MAX_SIN_SLIP = 0.999  # keeps beta below pi/2 when a huge command is asked of the plant


def plant_steering_for_bicycle(delta_f: float | np.ndarray, wheelbase: float,
                               plant_length: float) -> float | np.ndarray:
    """Plant steering angle [rad] whose yaw rate equals the kinematic bicycle's for ``delta_f`` [rad].

    Solves ``sin(beta) / (plant_length / 2) = tan(delta_f) / wheelbase`` for ``beta`` and returns
    ``delta_p = atan(2 tan(beta))``. Independent of speed, so it holds at every speed.
    """
    sin_beta = np.clip(0.5 * plant_length * np.tan(delta_f) / wheelbase, -_MAX_SIN_SLIP, _MAX_SIN_SLIP)
    out = np.arctan(2.0 * np.tan(np.arcsin(sin_beta)))
    return float(out) if np.ndim(out) == 0 else out


def bicycle_steering_for_plant(delta_p: float | np.ndarray, wheelbase: float,
                               plant_length: float) -> float | np.ndarray:
    """Inverse of :func:`plant_steering_for_bicycle`: the kinematic front-wheel angle [rad]."""
    beta = np.arctan(0.5 * np.tan(delta_p))
    out = np.arctan(wheelbase * np.sin(beta) / (0.5 * plant_length))
    return float(out) if np.ndim(out) == 0 else out


def acceleration_for_speed(v_command: float, speed: float, dt: float, max_accel: float,
                           max_decel: float) -> float:
    """Constant acceleration [m/s^2] that reaches ``v_command`` after ``dt``, within the plant's limits."""
    return float(np.clip((v_command - speed) / dt, -max_decel, max_accel))
