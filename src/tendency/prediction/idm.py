"""Traffic interaction model (paper Algorithm 1): IDM roll-outs of the ego behind each lane's leader.

For every lane ``j`` the ego is rolled forward ``N_p`` steps with the Intelligent Driver Model, following
lane ``j``'s front vehicle, which is assumed to keep its speed. The terminal state gives that lane's
target pose ``tau_j = [s_j(N_p), d_centre_j, 0]`` for the planner's terminal cost, and the whole roll-out
serves as a hot start.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from tendency.perception.scene import S, SPEED, Scene
from tendency.perception.selection import ImpactSet


@dataclass(frozen=True)
class IdmParams:
    """IDM parameters; defaults are the paper's Table (Table "IDM model parameters")."""

    time_headway: float = 1.0  # T [s]
    max_accel: float = 3.0  # a_max [m/s^2]
    exponent: float = 10.0  # delta [-]
    comfort_decel: float = 1.7  # b [m/s^2]
    min_gap: float = 20.0  # s0 [m], bumper to bumper


def idm_acceleration(
    speed: np.ndarray | float,
    desired_speed: float,
    gap: np.ndarray | float,
    approach_rate: np.ndarray | float,
    params: IdmParams = IdmParams(),
) -> np.ndarray:
    """IDM acceleration [m/s^2] (Treiber et al. 2000).

    Parameters
    ----------
    speed : ego speed ``v`` [m/s].
    desired_speed : ``v0`` [m/s].
    gap : bumper-to-bumper distance to the leader [m]; ``inf`` for free road.
    approach_rate : ``v - v_lead`` [m/s], positive when closing in.
    """
    v = np.maximum(np.asarray(speed, dtype=float), 0.0)
    gap = np.maximum(np.asarray(gap, dtype=float), 1e-3)
    p = params
    s_star = p.min_gap + np.maximum(
        0.0, v * p.time_headway + v * np.asarray(approach_rate) / (2.0 * np.sqrt(p.max_accel * p.comfort_decel))
    )
    free = 1.0 - (v / max(desired_speed, 1e-3)) ** p.exponent
    interaction = np.where(np.isfinite(gap), (s_star / gap) ** 2, 0.0)
    return p.max_accel * (free - interaction)


def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN if either is NaN)."""
    return a if a >= b or a != a else b


def _braking_scale(p: IdmParams) -> float:
    """``2 sqrt(a b)`` of the IDM's desired gap, as :func:`idm_acceleration` computes it."""
    return 2.0 * float(np.sqrt(p.max_accel * p.comfort_decel))


def _idm_float(v: float, desired_speed: float, gap: float, approach_rate: float, p: IdmParams,
               braking_scale: float) -> float:
    """:func:`idm_acceleration` of one car on Python floats, bit for bit (tests/test_prediction.py);
    ``braking_scale``: :func:`_braking_scale` of ``p`` (computed once per roll-out, not per step)."""
    v = _maximum(v, 0.0)
    gap = _maximum(gap, 1e-3)
    s_star = p.min_gap + _maximum(0.0, v * p.time_headway + v * approach_rate / braking_scale)
    free = 1.0 - float(np.power(v / max(desired_speed, 1e-3), p.exponent))
    interaction = (s_star / gap) * (s_star / gap) if math.isfinite(gap) else 0.0
    return p.max_accel * (free - interaction)


class LaneTargets(NamedTuple):
    """Per-lane outcome of the interaction model, all relative to the scene's frame (absolute s)."""

    target: np.ndarray  # (m, 3): terminal pose [s, d, heading] per lane
    terminal_speed: np.ndarray  # (m,) [m/s]
    s_rollout: np.ndarray  # (m, N_p + 1): ego s over the roll-out per lane
    v_rollout: np.ndarray  # (m, N_p + 1): ego speed over the roll-out per lane
    leader_s: np.ndarray | None = None  # (m,) the lane leader's predicted s at the end of the roll-out (inf: none)


def rollout_lane_targets(
    scene: Scene,
    impact: ImpactSet,
    *,
    horizon: int,
    dt: float,
    desired_speed: float,
    params: IdmParams = IdmParams(),
    vehicle_length: float = 5.0,
    max_decel: float = 3.0,
) -> LaneTargets:
    """Algorithm 1, vectorised over lanes: IDM roll-out of the ego behind each lane's front vehicle.

    ``max_decel`` [m/s^2] bounds the roll-out's braking (the planner's own rate limit).
    """
    lanes = scene.lane_map
    m = lanes.n_lanes
    ego = scene.ego
    front = impact.front_states.copy()  # (m, 4), rows of lanes without a front vehicle are zeros
    has_front = impact.front_index >= 0
    # Each vehicle's own length (a truck's rear bumper is further back than a car's); vehicle_length without sizes.
    lengths = scene.traffic_sizes(vehicle_length, 0.0)[:, 0]
    front_length = np.where(has_front, lengths[np.maximum(impact.front_index, 0)] if len(lengths) else vehicle_length,
                            vehicle_length)
    rear_length = np.where(impact.rear_index >= 0,
                           lengths[np.maximum(impact.rear_index, 0)] if len(lengths) else vehicle_length, vehicle_length)
    # In another lane, a car alongside (centre behind the ego's, nose ahead of the ego's tail) is the one the
    # ego would have to slot in behind: it leads that lane's roll-out, not the car further ahead.
    alongside = ((impact.rear_index >= 0) & (np.arange(m) != scene.ego_lane)
                 & (impact.rear_states[:, S] > ego[S] - (vehicle_length + rear_length) / 2.0))
    front[alongside] = impact.rear_states[alongside]
    front_length = np.where(alongside, rear_length, front_length)
    has_front = has_front | alongside
    lead_speed = np.where(has_front, np.maximum(front[:, SPEED], 0.0), 0.0)
    # bumper to bumper: centre distance less the two half lengths
    gap = np.where(has_front, front[:, S] - ego[S] - (vehicle_length + front_length) / 2.0, np.inf)

    # Each lane on Python floats: numpy's per-call cost on 3-element arrays is most of the time of the vectorised
    # loop. The same arithmetic as idm_acceleration, operation by operation (np.power kept for the exponent:
    # libm's pow differs from numpy's in the last bit; _maximum is np.maximum's, NaN included).
    s_rows, v_rows = [], []
    braking_scale = _braking_scale(params)
    for lane_gap, lead in zip(gap.tolist(), lead_speed.tolist()):
        s, v = float(ego[S]), float(max(ego[SPEED], 0.0))
        s_row, v_row = [s], [v]
        for _ in range(horizon):
            # IDM alone would demand any deceleration behind a close leader; the ego cannot brake harder than
            # ``max_decel`` within the planner's limits, so the roll-out (and its target) respects that.
            accel = _maximum(_idm_float(v, desired_speed, lane_gap, v - lead, params, braking_scale), -max_decel)
            v_next = _maximum(v + accel * dt, 0.0)
            s = s + v * dt
            lane_gap = lane_gap + (lead - v) * dt  # inf stays inf on free lanes
            v = v_next
            s_row.append(s)
            v_row.append(v)
        s_rows.append(s_row)
        v_rows.append(v_row)
    s_hist = np.array(s_rows, dtype=float).reshape(m, horizon + 1)
    v_hist = np.array(v_rows, dtype=float).reshape(m, horizon + 1)

    target = np.stack([s_hist[:, -1], lanes.centres, np.zeros(m)], axis=1)
    leader_s = np.where(has_front, front[:, S] + lead_speed * horizon * dt, np.inf)
    return LaneTargets(target=target, terminal_speed=v_hist[:, -1], s_rollout=s_hist, v_rollout=v_hist,
                       leader_s=leader_s)
