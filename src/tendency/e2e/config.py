"""Settings of the SAC end-to-end baseline (``sac-e2e``): action scaling, local trajectory, PID tracking,
observation and reward, with units.

In a YAML file they are one mapping (section ``e2e``); every key is a field of :class:`E2EConfig` (the PID
gains are nested mappings ``{kp, ki, kd, integral_limit}``). An unknown key or an out-of-range value is a
one-line :class:`~tendency.errors.ConfigError` naming the field.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from tendency.config import from_dict, to_dict
from tendency.validation import Bound, check_fields, count, fail, non_negative, positive, register

LATERAL_REFERENCES = ("road", "ego")


@dataclass(frozen=True)
class PIDGains:
    """Gains of one PID loop (units depend on the loop, see :class:`E2EConfig`)."""

    kp: float = 0.0  # proportional gain
    ki: float = 0.0  # integral gain [.../s]
    kd: float = 0.0  # derivative gain [... s]
    integral_limit: float = 1.0  # bound on |integral of the error| [error unit * s] (anti-windup clamp)


@dataclass(frozen=True)
class E2EConfig:
    """Everything the end-to-end baseline adds to a scenario (see ``tendency.e2e`` for the pipeline).

    Action ``[u_d, u_a]`` in ``[-1, 1]^2``:

    - ``lateral_reference = "road"`` (default): ``d_s = d_mid + u_d * half_span``, an absolute lateral position
      of the trajectory's end point across the road; ``d_mid`` is the road's centre line and ``half_span =
      (road width - vehicle width) / 2 - edge_margin_m``, so ``u_d = +-1`` puts the ego's side
      ``edge_margin_m`` inside a road edge and a constant action holds a constant target (lane keeping is a
      constant action; lane ``j``'s centre is ``u_d = (d_j - d_mid) / half_span``, e.g. 0 and +-0.875 on
      three 3.5 m lanes).
    - ``lateral_reference = "ego"`` (the paper's literal "lateral distance to the end point"):
      ``d_s = d + u_d * lateral_range_m``, clipped to the same road span.
    - ``a_x = u_a * a_max`` for ``u_a >= 0`` and ``u_a * |a_min|`` for ``u_a < 0`` (piecewise linear, so
      ``u_a = 0`` is zero acceleration); ``(a_min, a_max) = accel_range`` or the scenario's
      ``(-max_decel, max_accel)``.
    """

    # --- action -> local trajectory ----------------------------------------------------------------
    preview_time_s: float = 3.0  # T [s]: the quintic reaches d_s with zero lateral speed/acceleration at T
    lateral_reference: str = "road"  # "road" (absolute end point) or "ego" (offset from the ego's d)
    lateral_range_m: float = 4.0  # [m] "ego": |d_s - d| at |u_d| = 1 (one lane width plus a bit)
    edge_margin_m: float = 0.25  # [m] clearance of the ego's side from the road edge at the extreme d_s
    accel_range: tuple[float, float] | None = None  # [m/s^2] (a_min < 0 < a_max) of a_x; None = the scenario's
    # (-max_decel, max_accel) (the plant inputs are clipped to those in any case)
    heading_speed_floor: float = 1.0  # [m/s] floor of the speed used in heading = atan2(d', s') and in
    # the yaw-rate -> steering conversion (keeps both finite at a standstill)

    # --- PID tracking ------------------------------------------------------------------------------
    lookahead_s: float = 0.6  # [s] the lateral loops compare the ego with the reference this far ahead
    speed_lookahead_s: float = 0.5  # [s] the speed loop's reference is the profile's speed this far ahead
    # lateral miss at the look-ahead [m] -> lateral acceleration [m/s^2] (divided by speed: a yaw rate)
    lateral_pid: PIDGains = field(default_factory=lambda: PIDGains(kp=2.0, ki=0.1, kd=0.0, integral_limit=1.0))
    # heading error at the look-ahead [rad] -> yaw rate [rad/s]
    heading_pid: PIDGains = field(default_factory=lambda: PIDGains(kp=1.0, ki=0.0, kd=0.0, integral_limit=0.5))
    # speed error at the speed look-ahead [m/s] -> acceleration [m/s^2]; kp = 1 / speed_lookahead_s
    # reproduces a_x exactly while the profile is not saturated (the receding reference starts at the
    # current speed, so the error is a look-ahead error and integral action would wind up: ki = 0)
    speed_pid: PIDGains = field(default_factory=lambda: PIDGains(kp=2.0, ki=0.0, kd=0.0, integral_limit=1.0))

    # --- observation -------------------------------------------------------------------------------
    max_distance_m: float = 100.0  # [m] sensing range; relative s is divided by it and clipped to [-1, 1]

    # --- reward (per step; see tendency.e2e.env) -----------------------------------------------------
    speed_weight: float = 1.0  # w_speed [-]: r_speed = w_speed * v / v_max
    jerk_weight: float = 0.1  # [-]: r_jerk = -w * min((jerk / jerk_scale)^2, 1)
    jerk_scale: float = 30.0  # [m/s^3] jerk = change of the plant acceleration per second
    steer_rate_weight: float = 0.1  # [-]: r_steer = -w * min((steer rate / steer_rate_scale)^2, 1)
    steer_rate_scale: float = 0.5  # [rad/s] plant steering-angle rate
    lane_centre_weight: float = 0.0  # [-]: r_lane = -w * (distance to the nearest lane centre / (w_lane/2))^2
    collision_penalty: float = 10.0  # [-] subtracted on every step that ends in contact
    off_road_penalty: float = 10.0  # [-] subtracted on the step that leaves the road

    # --- logging -----------------------------------------------------------------------------------
    plan_horizon: int = 30  # [steps] the reference is logged as a "plan" of plan_horizon + 1 points

    def __post_init__(self) -> None:
        _validate(self)

    def to_dict(self) -> dict[str, Any]:
        """Plain YAML/JSON data (tuples become lists)."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None, *, where: str = "e2e") -> E2EConfig:
        """Inverse of :meth:`to_dict`; unknown keys and wrong types raise ``ConfigError``."""
        return from_dict(cls, data, where=where)


def _validate(c: E2EConfig) -> None:
    def check(ok: bool, name: str, why: str) -> None:
        if not ok:
            raise fail(f"e2e.{name}", getattr(c, name), why)

    for name in ("lateral_pid", "heading_pid", "speed_pid"):
        check(isinstance(getattr(c, name), PIDGains), name, "must be a mapping of kp, ki, kd, integral_limit")
    check_fields(c, "e2e")
    check(c.lateral_reference in LATERAL_REFERENCES, "lateral_reference",
          f"allowed: {', '.join(LATERAL_REFERENCES)}")
    if c.accel_range is not None:
        check(c.accel_range[0] < 0 < c.accel_range[1], "accel_range",
              "must be null or (a_min, a_max) with a_min < 0 < a_max [m/s^2]")


# Bounds of every numeric setting (tendency.validation); accel_range's sign rule is in _validate.
register(PIDGains, {name: non_negative() for name in ("kp", "ki", "kd", "integral_limit")})
register(E2EConfig, {
    "preview_time_s": positive("s"),
    "lateral_range_m": positive("m"),
    "edge_margin_m": non_negative("m"),
    "accel_range": Bound(pair=True, optional=True, unit="m/s^2", null_means="the scenario's"),
    "heading_speed_floor": positive("m/s"),
    "lookahead_s": positive("s"),
    "speed_lookahead_s": positive("s"),
    "max_distance_m": positive("m"),
    "speed_weight": non_negative(),
    "jerk_weight": non_negative(),
    "jerk_scale": positive("m/s^3"),
    "steer_rate_weight": non_negative(),
    "steer_rate_scale": positive("rad/s"),
    "lane_centre_weight": non_negative(),
    "collision_penalty": non_negative(),
    "off_road_penalty": non_negative(),
    "plan_horizon": count(1, 1000, "steps"),
})
