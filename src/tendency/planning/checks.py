"""The planner's checks: numpy tests of a step's data (:class:`~tendency.planning.step.StepData`) before a
solve (can the rows be met at all?) and of a solution after it (does the plan keep what the NLP's rows cannot
express: exact boxes, the lanes it enters, the followers there?). Each is a function of the step data.
"""
from __future__ import annotations

import functools

import numpy as np

from tendency.collision import paired_box_distance
from tendency.planning.config import PlannerConfig
from tendency.planning.step import NO_LEADER, StepData, lateral_half_extent, past_lane_line

# A lane change is attempted only if braking at this fraction of the rate limit would satisfy the target-lane
# rows: one that needs the full rate leaves the NLP at the edge of feasibility (IPOPT then runs out of
# iterations on every rung), and a driver would not brake hard to enter a lane either.
ENTER_BRAKE_FRACTION = 0.5


def braking(step: StepData, cfg: PlannerConfig, decel: float) -> tuple[np.ndarray, np.ndarray]:
    """The ego braking at ``decel`` [m/s^2] from now on: (N_p,) its s at steps 1..N_p (relative, along its
    heading) and (N_p,) its speed at those steps (read-only)."""
    return _braking(float(step.u_prev[0]), float(step.x0[2]), float(decel), cfg.horizon, float(cfg.dt))


@functools.lru_cache(maxsize=16)
def _braking(v0: float, heading: float, decel: float, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`braking` of the ego at speed ``v0`` and ``heading``. Kept for the last few starts: one step asks
    for the same braking up to four times (the following and stopping pre-checks, the relaxed rung's and the
    emergency plan's stopping gap)."""
    v, s = v0, 0.0
    along = float(np.cos(heading))
    path, speeds = [], []
    for _ in range(horizon):
        v = max(v - decel * dt, 0.0)
        s += v * dt * along
        path.append(s)
        speeds.append(v)
    path, speeds = np.array(path), np.array(speeds)
    path.flags.writeable = speeds.flags.writeable = False  # shared by every caller with the same start
    return path, speeds


def following_reachable(step: StepData, cfg: PlannerConfig) -> bool:
    """Can the ego keep the following distance at all? Brake at the rate limit vs the predicted leader."""
    path, _ = braking(step, cfg, cfg.accel_rate)
    return bool(np.min(step.lead_s - (cfg.safety_distance + cfg.geometry.length) - path) >= -1e-3)


def stopping_reachable(step: StepData, cfg: PlannerConfig) -> bool:
    """The every-step stopping rows (``stopping_rows: every-step``) with the ego braking at the rate limit:
    at every step its emergency stop (``emergency_decel``) must end ``d_s`` behind the leader's hard stop
    (``lead_brake_decel``). False: only braking harder than the NLP can (the emergency plan) keeps the rule."""
    return braking_stop_gap(step, cfg) >= cfg.safety_distance - 1e-3


def braking_stop_gap(step: StepData, cfg: PlannerConfig) -> float:
    """[m] :func:`stop_gap` of the ego braking at the rate limit from now on, along its current heading: the
    largest stopping gap a plan of the NLP can keep behind the leader (braking at the rate limit keeps both
    its position and its speed smallest at every step; only a sharper heading would shorten the path, by
    its cosine, as in :func:`following_reachable`); ``inf`` without a leader."""
    path, v = braking(step, cfg, cfg.accel_rate)
    return _stop_gap(step, path, v, cfg)


def lane_excursion(step: StepData, states: np.ndarray, cfg: PlannerConfig) -> float:
    """[m] how far the ego's box (heading included) reaches beyond the edges of its lane, at worst over
    ``states`` (rows ``[s, d, heading]``); <= 0 inside."""
    geo = cfg.geometry
    states = np.asarray(states, dtype=float)
    d, heading = states[:, 1], states[:, 2]
    half_extent = lateral_half_extent(heading, geo)
    half_lane = 0.5 * float(step.lane_widths[step.ego_lane])
    return float(np.max(np.abs(d - step.lane_d) + half_extent - half_lane))


def own_follower_clearance(step: StepData, states: np.ndarray, cfg: PlannerConfig) -> float:
    """[m] smallest exact box distance between a plan (``states`` (N_p + 1, 3), relative s) and the
    predicted follower of the ego's own lane (``inf`` without one). The NLP leaves that car out (it brakes
    for the ego); a plan that leaves the lane is checked against it: the car no longer follows the ego
    then, and the ego's rear swings across its path."""
    if step.own_follower is None:
        return float("inf")
    geo = cfg.geometry
    n = step.own_follower.shape[0]
    return float(np.min(paired_box_distance(np.asarray(states, dtype=float)[1:n + 1, :3], step.own_follower,
                                            np.array([geo.length, geo.width]),
                                            np.broadcast_to(step.own_follower_size, (n, 2)))))


def stop_gap(step: StepData, states: np.ndarray, speeds: np.ndarray, cfg: PlannerConfig) -> float:
    """[m] smallest bumper-to-bumper gap, over the plan's steps, between the ego's emergency stop
    (``emergency_decel`` from each step's state and commanded speed) and the leader's hard stop
    (``lead_brake_decel`` from its predicted position there); ``inf`` without a leader. The every-step
    stopping rows without their ``d_s``: what a relaxed plan that gives up following distance must keep."""
    return _stop_gap(step, states[1:, 0], np.asarray(speeds, dtype=float), cfg)


def _stop_gap(step: StepData, ego_s: np.ndarray, speeds: np.ndarray, cfg: PlannerConfig) -> float:
    """:func:`stop_gap` of the ego at ``ego_s`` (N_p,) with ``speeds`` (N_p,) at steps 1..N_p."""
    if np.all(step.lead_stop >= NO_LEADER):
        return float("inf")
    ego_stop = ego_s + speeds**2 / (2 * cfg.emergency_decel)
    lead_stop = step.lead_stop - cfg.geometry.length
    return float(np.min(lead_stop - ego_stop))


def clearance_profile(step: StepData, states: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """(N_p,) exact box distance [m] at every horizon step between ``states`` (s relative to the ego's, as
    in the NLP) and the step's predicted selected vehicles; ``states`` (C, N_p + 1, 3), several plans at
    once: (C, N_p)."""
    geo = cfg.geometry
    K, n = step.obstacles.shape[:2]
    states = np.asarray(states, dtype=float)
    plans = states.reshape(-1, *states.shape[-2:])[:, 1:n + 1, :3]  # (C, N_p, 3)
    ego = np.repeat(plans[:, :, None, :], K, axis=2)  # (C, N_p, K, 3)
    others = np.broadcast_to(step.obstacles.transpose(1, 0, 2), ego.shape)  # (C, N_p, K, 3)
    sizes = np.broadcast_to(step.obstacle_size, (*ego.shape[:3], 2))
    # Only the pairs that can be a step's nearest get the exact test (paired_box_distance is elementwise, so
    # the minimum is the same): each box lies inside its circumscribed circle and holds its inscribed one,
    # so the circles' gaps bound a pair's distance from below and above. A NaN keeps its pair (whose exact
    # test counts it as touching).
    gap = np.hypot(ego[..., 0] - others[..., 0], ego[..., 1] - others[..., 1])  # (C, N_p, K) centres
    lower = gap - np.hypot(geo.length, geo.width) / 2.0 - np.hypot(sizes[..., 0], sizes[..., 1]) / 2.0
    upper = np.maximum(gap - min(geo.length, geo.width) / 2.0 - np.minimum(sizes[..., 0], sizes[..., 1]) / 2.0,
                       0.0)
    exact = ~(lower > upper.min(axis=-1, keepdims=True) + 1e-9)
    dist = np.full(exact.shape, np.inf)
    dist[exact] = paired_box_distance(ego[exact], others[exact], [geo.length, geo.width], sizes[exact])
    return dist.reshape(*states.shape[:-2], n, K).min(axis=-1)


def box_clearance(step: StepData, states: np.ndarray, cfg: PlannerConfig) -> float:
    """Smallest exact box-to-box distance [m] between a plan and the predicted selected vehicles."""
    return float(np.min(clearance_profile(step, states, cfg)))


def terminal_conflict(step: StepData, states: np.ndarray, v_n: float, cfg: PlannerConfig) -> int | None:
    """The lane (other than the ego's) whose leader a plan's end state could not stop behind, or None.

    ``states``: the plan (relative s), ``v_n``: its last speed. The NLP's following and stopping rows only
    know the leader of the lane the ego is in now; a plan that changes lane must also end able to stop
    behind the car it then follows: ``s_N + v_N^2 / (2 a) <= s_lead,N + v_lead^2 / (2 a_lead) - gap`` for
    every lane whose area the terminal box overlaps and whose leader's predicted position is ahead of the
    ego's end (a plan that passes that car has it as a follower, which the circles and the follower's own
    braking handle). This is a check of the solution, not a constraint: as a constraint it needs a lane
    gate with flat regions that stall the solver.
    """
    s_n, d_n = float(states[-1, 0]), float(states[-1, 1])
    stop_pos = s_n + v_n**2 / (2 * cfg.accel_rate)
    for j in range(len(step.leader_index)):
        half_overlap = 0.5 * step.lane_widths[j] + 0.5 * cfg.geometry.width
        if j == step.ego_lane or abs(d_n - step.lane_centres[j]) >= half_overlap:
            continue
        if stop_pos > step.stop_limit(j, cfg, ends_at=s_n) + 1e-3:
            return j
    return None


def crosses_lane_line(step: StepData, states: np.ndarray, cfg: PlannerConfig) -> bool:
    """Whether a plan (``states`` (N_p + 1, 3), relative s) ends with the ego's box over its lane's line toward
    the target lane: what a plan past a lane's waiting line (:func:`~tendency.planning.step.waiting_line`) must
    do, or wait at the line."""
    side = np.sign(step.target_lane - step.ego_lane)
    toward = side * (float(states[-1, 1]) - float(step.lane_d))
    return bool(side != 0 and past_lane_line(toward, float(states[-1, 2]), float(step.lane_widths[step.ego_lane]),
                                             cfg.geometry) > 0.0)


# [m] how far the ego's box must reach into a lane to have entered it, for the follower check (the rear corner of a
# box 5 m long yawing 0.08 rad swings 0.2 m sideways)
LANE_ENTRY_SLIVER_M = 0.2


def follower_conflict(step: StepData, states: np.ndarray, speeds: np.ndarray, cfg: PlannerConfig) -> int | None:
    """The lane a plan moves into in front of a follower that could not stay behind it, or None.

    The mirror of :func:`terminal_conflict` for the car behind. The NLP's circles keep the ego clear of
    the follower's constant-speed prediction, and nothing else stops a plan from pushing its nose, slow,
    into another lane in front of a faster car — safe only if that car brakes for the ego, which recorded
    (and inattentive) drivers do not. At every step of the plan (``states`` (N_p + 1, 3), relative s;
    ``speeds`` (N_p,) the speed commanded into each step) whose box (heading included) overlaps a lane the
    ego's box does not overlap now, every follower of that lane still behind the ego's centre must be able
    to stop behind the ego's stopping point braking at ``follower_brake_decel`` (the ego braking at the rate
    limit), ``follower_gap`` short of its rear bumper:
    ``front_f + v_f^2 / (2 b_f) + gap <= rear + v^2 / (2 a)`` — MOBIL's safety criterion in stopping
    distances. Every car behind in that lane, not only the nearest the NLP's circles know. Lanes the ego
    already overlaps are left to the circles: rejecting every plan there would leave the ego on the lane
    line. A box that reaches less than ``LANE_ENTRY_SLIVER_M`` into a lane has not entered it: an ego whose box
    ends just short of a lane line (a recorded driver's place, the ego started there) swings a rear corner over
    the line when it steers back toward its lane's centre, and every such plan was turned down.
    """
    geo = cfg.geometry
    s, d, heading = states[1:, 0], states[1:, 1], states[1:, 2]
    half_extent = lateral_half_extent(heading, geo)
    half_now = lateral_half_extent(float(step.x0[2]), geo)
    rear_stop = s - 0.5 * geo.length + np.asarray(speeds, dtype=float) ** 2 / (2 * cfg.accel_rate)
    for j, (front, v_f) in enumerate(zip(step.follower_front, step.follower_v)):
        if j == step.ego_lane or v_f.size == 0:
            continue
        half_lane, centre = 0.5 * step.lane_widths[j], step.lane_centres[j]
        if abs(float(step.x0[1]) - centre) < half_lane + half_now:
            continue
        inside = np.abs(d - centre) < half_lane + half_extent - LANE_ENTRY_SLIVER_M  # (N_p,) steps the box is in it
        if not inside.any():
            continue
        stop = front + (v_f**2 / (2 * cfg.follower_brake_decel) + cfg.follower_gap)[:, None]  # (n_j, N_p)
        if np.any(inside & (front < s) & (stop > rear_stop + 1e-3)):
            return j
    return None


def target_enterable(step: StepData, cfg: PlannerConfig) -> bool:
    """Can the NLP's lane-change rows be met with moderate braking? Brake at ``ENTER_BRAKE_FRACTION`` of
    the rate limit from now on: the following distance behind the leaders of the lanes entered
    (:meth:`entered_leaders`) must hold at every step, and the end state must be able to stop behind them
    (with ``stopping_rows: every-step``, every step's emergency stop behind their hard stops, as the NLP's
    rows). True when the target is the ego's lane."""
    if not step.entered_leaders():
        return True
    stop_limit, lead_s, lead_stop = step.entered_limits(cfg)
    path, speeds = braking(step, cfg, ENTER_BRAKE_FRACTION * cfg.accel_rate)
    gap = cfg.safety_distance + cfg.geometry.length
    keeps_distance = bool(np.all(path <= lead_s - gap + 1e-3))
    if cfg.stopping_rows == "every-step":
        keeps_distance = keeps_distance and bool(
            np.all(path + speeds**2 / (2 * cfg.emergency_decel) <= lead_stop - gap + 1e-3))
    return bool(keeps_distance and path[-1] + speeds[-1]**2 / (2 * cfg.accel_rate) <= stop_limit)
