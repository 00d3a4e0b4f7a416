"""Kinematic bicycle model (paper Eq. 16-17): state [s, d, heading], input [v, delta_f], Euler at dt."""
from __future__ import annotations

import casadi as ca
import numpy as np


def bicycle_step_casadi(state: ca.SX, control: ca.SX, dt: float, wheelbase: float) -> ca.SX:
    s, d, heading = state[0], state[1], state[2]
    v, steer = control[0], control[1]
    return ca.vertcat(
        s + dt * v * ca.cos(heading),
        d + dt * v * ca.sin(heading),
        heading + dt * v * ca.tan(steer) / wheelbase,
    )


def bicycle_rollout(state: np.ndarray, controls: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """Roll the model out over ``controls`` (n, 2); returns states (n + 1, 3)."""
    out = np.empty((len(controls) + 1, 3))
    out[0] = state[:3]
    for k, (v, steer) in enumerate(controls):
        s, d, heading = out[k]
        out[k + 1] = (
            s + dt * v * np.cos(heading),
            d + dt * v * np.sin(heading),
            heading + dt * v * np.tan(steer) / wheelbase,
        )
    return out
