"""Local trajectories of the end-to-end baseline: a quintic lateral motion and a speed profile.

The action ``[d_s, a_x]`` becomes a local trajectory from the ego's current state (paper Sec. VI):

- lateral: a :class:`QuinticPolynomial` ``d(t)`` from the current lateral offset, lateral speed and lateral
  acceleration to ``d_s`` with zero lateral speed and acceleration after the preview time ``T``;
- longitudinal: a :class:`SpeedProfile` from the current speed with constant acceleration ``a_x``, the
  speed clipped to ``[0, v_max]``.

Time ``t`` is relative to the moment the trajectory is planned. All functions accept scalars or numpy
arrays of times.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tendency.perception.scene import D, HEADING, S, SPEED


class QuinticPolynomial:
    """``x(t) = c0 + c1 t + ... + c5 t^5`` with ``x, x', x''`` prescribed at ``t = 0`` and ``t = T``.

    For ``t > T`` the end state is extrapolated with its own speed and acceleration
    (``x1 + v1 tau + a1 tau^2 / 2``, ``tau = t - T``), so a trajectory sampled past its preview time stays
    smooth (with ``v1 = a1 = 0`` it simply holds ``x1``).
    """

    def __init__(self, x0: float, v0: float, a0: float, x1: float, v1: float, a1: float, duration: float) -> None:
        if not duration > 0:
            raise ValueError(f"duration must be > 0, got {duration!r}")
        T = float(duration)
        self.duration = T
        self.start = (float(x0), float(v0), float(a0))
        self.end = (float(x1), float(v1), float(a1))
        # Closed-form solution of the 3x3 system for c3..c5 (the first three are the initial state).
        h = x1 - x0 - v0 * T - 0.5 * a0 * T**2
        dv = v1 - v0 - a0 * T
        da = a1 - a0
        c3 = (10.0 * h - 4.0 * dv * T + 0.5 * da * T**2) / T**3
        c4 = (-15.0 * h + 7.0 * dv * T - da * T**2) / T**4
        c5 = (6.0 * h - 3.0 * dv * T + 0.5 * da * T**2) / T**5
        self.coefficients = np.array([x0, v0, 0.5 * a0, c3, c4, c5], dtype=float)

    def _eval(self, t: float | np.ndarray, order: int) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        c = self.coefficients
        tc = np.minimum(t, self.duration)
        if order == 0:
            inner = c[0] + tc * (c[1] + tc * (c[2] + tc * (c[3] + tc * (c[4] + tc * c[5]))))
        elif order == 1:
            inner = c[1] + tc * (2 * c[2] + tc * (3 * c[3] + tc * (4 * c[4] + tc * 5 * c[5])))
        elif order == 2:
            inner = 2 * c[2] + tc * (6 * c[3] + tc * (12 * c[4] + tc * 20 * c[5]))
        else:
            inner = 6 * c[3] + tc * (24 * c[4] + tc * 60 * c[5])
        tau = np.maximum(t - self.duration, 0.0)
        if not np.any(tau > 0):
            return inner
        x1, v1, a1 = self.end
        beyond = (x1 + v1 * tau + 0.5 * a1 * tau**2, v1 + a1 * tau, a1 + 0.0 * tau, 0.0 * tau)[order]
        return np.where(t > self.duration, beyond, inner)

    def position(self, t: float | np.ndarray) -> np.ndarray | float:
        return _out(self._eval(t, 0))

    def velocity(self, t: float | np.ndarray) -> np.ndarray | float:
        return _out(self._eval(t, 1))

    def acceleration(self, t: float | np.ndarray) -> np.ndarray | float:
        return _out(self._eval(t, 2))

    def jerk(self, t: float | np.ndarray) -> np.ndarray | float:
        return _out(self._eval(t, 3))


@dataclass(frozen=True)
class SpeedProfile:
    """Speed ``v(t) = clip(v0 + a t, 0, v_max)`` (``v0`` itself clipped first) and the distance it covers."""

    v0: float  # [m/s]
    accel: float  # a_x [m/s^2]
    v_max: float  # [m/s]

    @property
    def _start(self) -> float:
        return min(max(self.v0, 0.0), self.v_max)

    @property
    def saturation_time(self) -> float:
        """[s] when the speed reaches ``v_max`` (``a > 0``) or 0 (``a < 0``); inf if never."""
        v0, a = self._start, self.accel
        if a > 0:
            return (self.v_max - v0) / a
        if a < 0:
            return v0 / -a
        return math.inf

    def speed(self, t: float | np.ndarray) -> np.ndarray | float:
        return _out(np.clip(self._start + self.accel * np.asarray(t, dtype=float), 0.0, self.v_max))

    def acceleration(self, t: float | np.ndarray) -> np.ndarray | float:
        t = np.asarray(t, dtype=float)
        return _out(np.where(t < self.saturation_time, self.accel, 0.0))

    def distance(self, t: float | np.ndarray) -> np.ndarray | float:
        t = np.asarray(t, dtype=float)
        v0, a, ts = self._start, self.accel, self.saturation_time
        tc = np.minimum(t, ts)
        covered = v0 * tc + 0.5 * a * tc**2
        if math.isfinite(ts):
            covered = covered + (self.v_max if a > 0 else 0.0) * np.maximum(t - ts, 0.0)
        return _out(covered)


@dataclass(frozen=True)
class LocalTrajectory:
    """The reference the tracker follows: ``s(t) = s0 + distance(t)``, ``d(t)`` quintic, heading from both."""

    s0: float  # [m] the ego's s when planned
    lateral: QuinticPolynomial
    speed: SpeedProfile
    heading_speed_floor: float = 1.0  # [m/s]

    def s(self, t: float | np.ndarray) -> np.ndarray | float:
        return _out(self.s0 + np.asarray(self.speed.distance(t)))

    def d(self, t: float | np.ndarray) -> np.ndarray | float:
        return self.lateral.position(t)

    def _sdot(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = np.asarray(self.speed.speed(t))
        a = np.asarray(self.speed.acceleration(t))
        floored = v < self.heading_speed_floor
        return np.where(floored, self.heading_speed_floor, v), np.where(floored, 0.0, a)

    def heading(self, t: float | np.ndarray) -> np.ndarray | float:
        """[rad] direction of the reference's motion, ``atan2(d', max(s', floor))``."""
        t = np.asarray(t, dtype=float)
        sdot, _ = self._sdot(t)
        return _out(np.arctan2(np.asarray(self.lateral.velocity(t)), sdot))

    def yaw_rate(self, t: float | np.ndarray) -> np.ndarray | float:
        """[rad/s] time derivative of :meth:`heading`."""
        t = np.asarray(t, dtype=float)
        sdot, sddot = self._sdot(t)
        dd, ddd = np.asarray(self.lateral.velocity(t)), np.asarray(self.lateral.acceleration(t))
        return _out((sdot * ddd - dd * sddot) / (sdot**2 + dd**2))

    def states(self, times: np.ndarray) -> np.ndarray:
        """(n, 3) ``[s, d, heading]`` at ``times`` (the planner's plan layout)."""
        times = np.asarray(times, dtype=float)
        return np.stack([np.asarray(self.s(times)), np.asarray(self.d(times)), np.asarray(self.heading(times))],
                        axis=-1)


def lateral_motion(ego: np.ndarray, accel: float, steering: float, plant_length: float) -> tuple[float, float]:
    """The ego's lateral speed [m/s] and acceleration [m/s^2] under the plant inputs held since the last step.

    highway-env's plant (bicycle with slip, our frame): velocity direction ``heading + beta`` with
    ``beta = atan(tan(steering) / 2)``, yaw rate ``v sin(beta) / (l / 2)``; so ``d' = v sin(heading + beta)``
    and ``d'' = a sin(heading + beta) + v cos(heading + beta) * yaw rate``.
    """
    v, theta = float(ego[SPEED]), float(ego[HEADING])
    beta = math.atan(0.5 * math.tan(steering))
    yaw_rate = v * math.sin(beta) / (0.5 * plant_length)
    course = theta + beta
    return v * math.sin(course), accel * math.sin(course) + v * math.cos(course) * yaw_rate


def plan_local_trajectory(ego: np.ndarray, lateral_speed: float, lateral_accel: float, target_d: float,
                          accel: float, *, preview_time: float, v_max: float,
                          heading_speed_floor: float = 1.0) -> LocalTrajectory:
    """The local trajectory of action ``[target_d, accel]`` from the ego state ``[s, d, heading, speed]``.

    Lateral: quintic from ``(d, lateral_speed, lateral_accel)`` to ``(target_d, 0, 0)`` over ``preview_time``
    [s]; longitudinal: :class:`SpeedProfile` from the ego's speed with ``accel`` [m/s^2], clipped to
    ``[0, v_max]``.
    """
    lateral = QuinticPolynomial(float(ego[D]), lateral_speed, lateral_accel, float(target_d), 0.0, 0.0,
                                preview_time)
    return LocalTrajectory(s0=float(ego[S]), lateral=lateral, speed=SpeedProfile(float(ego[SPEED]), float(accel),
                                                                                 float(v_max)),
                           heading_speed_floor=heading_speed_floor)


def _out(x: np.ndarray) -> np.ndarray | float:
    return float(x) if np.ndim(x) == 0 else x
