"""PID tracking of a :class:`~tendency.e2e.trajectory.LocalTrajectory` on highway-env's plant.

The plant is the ego of :mod:`tendency.scenarios.highway`: a bicycle with slip referenced at the centre of
a car of length ``l``, yaw rate ``v sin(beta) / (l / 2)`` with ``beta = atan(tan(delta_p) / 2)``. Each
0.1 s step :class:`TrajectoryTracker` outputs the plant's steering angle ``delta_p`` [rad] (our frame,
positive = turn left) and its acceleration [m/s^2] (throttle > 0, brake < 0):

- lateral/heading: with ``t_la = lookahead_s`` and the ego's course ``heading + beta``,

  ``e_lat = d_ref(t_la) - (d + v t_la sin(course))`` (where the ego would miss the reference laterally if it
  held its course), ``e_head = heading_ref(t_la) - heading``;
  ``yaw rate = PID_lat(e_lat) / max(v, floor) + PID_head(e_head)`` (no feed-forward of the reference's yaw
  rate: the quintic starts from the ego's own lateral acceleration, so its initial yaw rate is the ego's,
  and feeding it forward turns the yaw rate into an integrator and the loop unstable);

  the steering angle is the plant's angle for that yaw rate at the current speed (inverse of the plant's
  yaw-rate law), clipped to the angle with the same yaw rate as the scenario's bicycle ``max_steer``
  (:func:`tendency.scenarios.control.plant_steering_for_bicycle`), so the baseline has the same steering
  authority as the planner-based agents.
- speed: ``accel = PID_speed(v_ref(speed_lookahead_s) - v)``, clipped to ``[-max_decel, max_accel]`` and to
  ``>= -v / dt`` (braking stops the car, it never reverses it), with conditional integration (no windup
  while saturated).

The trajectory is re-planned from the current state every step, so the reference always starts at the
ego: the loops act on look-ahead errors, not on a drift from an old plan.
"""
from __future__ import annotations

import math

import numpy as np

from tendency.e2e.config import E2EConfig, PIDGains
from tendency.e2e.trajectory import LocalTrajectory
from tendency.perception.scene import D, HEADING, SPEED
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.control import plant_steering_for_bicycle

_MAX_SIN_SLIP = 0.999


class PID:
    """A discrete PID loop: ``u = kp e + ki I + kd de/dt``, ``I`` the clamped integral of ``e``.

    Anti-windup: ``|I| <= integral_limit`` always; and when :meth:`update` is given output bounds, the
    integral is not advanced on a step whose output would saturate in the direction of the error
    (conditional integration). The derivative is the backward difference of ``e`` (0 on the first step).
    """

    def __init__(self, kp: float = 0.0, ki: float = 0.0, kd: float = 0.0, *, dt: float = 0.1,
                 integral_limit: float = math.inf) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.kp, self.ki, self.kd, self.dt = float(kp), float(ki), float(kd), float(dt)
        self.integral_limit = float(integral_limit)
        self.integral = 0.0
        self.previous: float | None = None

    @classmethod
    def from_gains(cls, gains: PIDGains, dt: float) -> PID:
        return cls(gains.kp, gains.ki, gains.kd, dt=dt, integral_limit=gains.integral_limit)

    def reset(self) -> None:
        self.integral, self.previous = 0.0, None

    def update(self, error: float, low: float = -math.inf, high: float = math.inf) -> float:
        """Advance one step with ``error``; the output is clipped to ``[low, high]``."""
        error = float(error)
        derivative = 0.0 if self.previous is None else (error - self.previous) / self.dt
        self.previous = error
        lim = self.integral_limit
        candidate = min(max(self.integral + error * self.dt, -lim), lim)
        out = self.kp * error + self.ki * candidate + self.kd * derivative
        saturated = (out > high and error > 0) or (out < low and error < 0)
        if saturated:
            out = self.kp * error + self.ki * self.integral + self.kd * derivative
        else:
            self.integral = candidate
        return min(max(out, low), high)


class TrajectoryTracker:
    """Lateral/heading and speed PID loops that turn a local trajectory into plant inputs (module doc).

    State: the three loops' integrals and last errors, and the last plant inputs (:attr:`accel`,
    :attr:`steering`), which also give the trajectory's initial lateral speed and acceleration.
    """

    def __init__(self, config: E2EConfig, scenario: ScenarioConfig) -> None:
        self.config = config
        self.dt = scenario.dt
        self.plant_length = scenario.vehicle.length
        self.max_accel, self.max_decel = scenario.max_accel, scenario.max_decel
        self.max_steering = float(plant_steering_for_bicycle(scenario.max_steer, scenario.vehicle.wheelbase,
                                                             scenario.vehicle.length))
        self.lateral = PID.from_gains(config.lateral_pid, self.dt)
        self.heading = PID.from_gains(config.heading_pid, self.dt)
        self.speed = PID.from_gains(config.speed_pid, self.dt)
        self.accel = 0.0  # [m/s^2] last output
        self.steering = 0.0  # [rad] last output, plant angle, positive left

    def reset(self) -> None:
        for loop in (self.lateral, self.heading, self.speed):
            loop.reset()
        self.accel, self.steering = 0.0, 0.0

    def command(self, trajectory: LocalTrajectory, ego: np.ndarray) -> tuple[float, float]:
        """Plant inputs ``(accel [m/s^2], steering [rad])`` for the next step; remembered as the last inputs."""
        c = self.config
        v = float(ego[SPEED])
        v_eff = max(v, c.heading_speed_floor)
        t_la = c.lookahead_s
        course = float(ego[HEADING]) + math.atan(0.5 * math.tan(self.steering))
        e_lat = float(trajectory.d(t_la)) - (float(ego[D]) + v * t_la * math.sin(course))
        e_head = _wrap(float(trajectory.heading(t_la)) - float(ego[HEADING]))
        yaw_rate = self.lateral.update(e_lat) / v_eff + self.heading.update(e_head)
        self.steering = self.steering_for_yaw_rate(yaw_rate, v_eff)
        e_v = float(trajectory.speed.speed(c.speed_lookahead_s)) - v
        # Braking stops the car but does not reverse it (the plant's own rule, applied here so that the
        # remembered input is the applied one).
        self.accel = self.speed.update(e_v, max(-self.max_decel, -max(v, 0.0) / self.dt), self.max_accel)
        return self.accel, self.steering

    def steering_for_yaw_rate(self, yaw_rate: float, speed: float) -> float:
        """The plant angle [rad] with ``yaw_rate`` [rad/s] at ``speed`` [m/s] (> 0), clipped to the bound."""
        sin_beta = min(max(yaw_rate * 0.5 * self.plant_length / speed, -_MAX_SIN_SLIP), _MAX_SIN_SLIP)
        angle = math.atan(2.0 * math.tan(math.asin(sin_beta)))
        return min(max(angle, -self.max_steering), self.max_steering)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
