"""Kinematic bicycle model (paper Eq. 16-17): state [s, d, heading], input [v, delta_f], Euler at dt."""
from __future__ import annotations

import math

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
    # Python floats in the loop (numpy scalars cost several times more per operation); math.cos / math.sin give
    # numpy's values bit for bit, tan does not, so it comes from numpy (one vectorised call)
    controls = np.asarray(controls, dtype=float)
    speeds = controls[:, 0].tolist()
    tan_steer = np.tan(controls[:, 1]).tolist()
    pose = tuple(float(x) for x in state[:3])
    rows = [pose]
    for v, tan_k in zip(speeds, tan_steer):
        pose = bicycle_step(pose, v, tan_k, dt, wheelbase)
        rows.append(pose)
    return np.array(rows)


def bicycle_step(pose: tuple[float, float, float], v: float, tan_steer: float, dt: float, wheelbase: float
                 ) -> tuple[float, float, float]:
    """One Euler step of the model on Python floats: ``pose`` ``(s, d, heading)``, speed ``v``, ``tan(delta_f)``
    (numpy's: libm's tan differs in the last bit)."""
    s, d, heading = pose
    return (s + dt * v * math.cos(heading), d + dt * v * math.sin(heading), heading + dt * v * tan_steer / wheelbase)
