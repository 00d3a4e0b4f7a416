"""The failure ladder's last rung: a fixed manoeuvre, pure numpy, cannot fail.

Three longitudinal laws — brake at ``emergency_decel`` (the default), hold the speed, or speed up at
``accel_rate`` — each with three lateral laws: steer back to the current lane's centre (the default), keep
the lateral position the ego has now (straighten up where it is), or, in the middle of a lane change (more
than ``MID_CHANGE_FRACTION`` of a lane width off its lane's centre), steer to the centre of the lane on the
other side of the line it is crossing: the lane it came from, or the one it was going to (a car changing into
the same lane from the far side leaves only that way open); those replace braking to the lane centre only to
meet the traffic later, never for clearance alone. Braking is right for a threat ahead and wrong
for one closing in from behind or the side (a car cutting in diagonally alongside the ego); steering back to
the lane centre is right unless the car closing in comes from the side the centre lies on (a car merging in
from the neighbouring lane while the ego sits off-centre toward the other edge). So when the predicted traffic
of this step is at hand, each candidate is rolled out against it, and another one replaces braking to the
lane centre only if it meets the predicted traffic at least ``EMERGENCY_SWITCH_STEPS`` steps later (a
predicted contact is pessimistic: traffic brakes too, and the next step plans again). A car moving sideways is
predicted both ways, at constant velocity and settling on the centre of the lane it moves into
(prediction/motion.py), and "later" is later at the nearer of the two, or later by one and sooner by neither: a
car cutting across the lane the ego is changing into, at constant velocity, drives on into the ego's lane and
leaves the one it enters free, where it stops. When no candidate meets the step's predicted traffic, another one
replaces braking if it keeps ``EMERGENCY_SWITCH_GAIN_M`` more exact box clearance to it, meets the other
prediction no sooner and keeps out of the road margin (a candidate that does not brake, not while the ego is
closer behind its leader than the stopping rule allows: that clearance is measured against traffic at constant
speed, blind to the leader braking); among those, the latest contact at the nearer prediction, then at the step's
own, then the most clearance wins, the lane-centre variants first on a tie.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from tendency.perception.scene import D, HEADING, S, SPEED, Scene
from tendency.planning import checks
from tendency.planning.config import PlannerConfig
from tendency.planning.model import bicycle_step
from tendency.planning.step import StepData

EMERGENCY_SWITCH_STEPS = 3  # [steps] how much later another emergency candidate must meet the traffic to replace braking
IN_FLIGHT_TOLERANCE = 0.05  # [m/s] see start_speed
EMERGENCY_SWITCH_GAIN_M = 0.3  # [m] ... or, when no candidate meets it, how much more clearance it must keep
MID_CHANGE_FRACTION = 0.25  # of a lane width off the lane's centre: the ego is crossing into a neighbour lane


def emergency_plan(cfg: PlannerConfig, scene: Scene, step: StepData | None, speed_command: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, str]:
    """``(controls (N_p, 2), states (N_p + 1, 3) with absolute s, candidate name)`` of the emergency plan.
    ``step``: this step's data, for the candidates' clearances (``None``: no usable prediction, brake).
    ``speed_command``: the speed the planner commanded last step (see :func:`start_speed`)."""
    v0 = start_speed(scene, speed_command)
    candidates = emergency_candidates(cfg)
    rollouts = emergency_rollouts(cfg, scene, [(accel, lateral) for _, accel, lateral in candidates], v0)
    choice = 0
    profiles = emergency_clearances(cfg, scene, rollouts, step)
    if profiles is not None:
        # per prediction of the traffic (see emergency_clearances), each candidate's first contact
        contacts = [[first_contact(c) for c in clearances] for clearances in profiles]
        worst = [first_contact(c) for c in np.min(profiles, axis=0)]  # at the nearer prediction, step by step
        lowest = [float(np.min(c)) for c in profiles[0]]
        # Closer behind the leader than the stopping rule allows, more clearance to the traffic predicted at
        # constant speed is no reason not to brake: that prediction leaves out the leader's braking, the one
        # threat the rule is about (holding 18 m/s 1-5 m behind a leader, the ego met it when it braked)
        close = leader_too_close(cfg, step)
        # a candidate that would take the ego's box further toward a road edge than the lane-centre braking does
        # (or at all, where that one keeps the road margin) never replaces it: a "keep offset" law holds a drift
        # toward the edge while it straightens up; for clearance alone, none that comes inside the road margin at
        # all: held for several steps where the road narrows ahead (the scene's edges are those of the next car
        # length), it leaves the road, where braking toward the lane centre steers away from the edge
        out = [road_excursion(cfg, states, step) for _, states in rollouts]
        # later: at the nearer prediction, or by one prediction and by none sooner (a car cutting across is met
        # later in the lane it enters if it drives on, sooner if it stops there: no reason to leave the ego's lane);
        # the next lane's laws only evade: they replace braking to the lane centre where that meets the traffic
        # later, never for clearance alone
        ks = range(len(candidates))
        none_sooner = [all(c[k] >= c[0] for c in contacts) for k in ks]
        later = [worst[k] >= worst[0] + EMERGENCY_SWITCH_STEPS
                 or (none_sooner[k] and any(c[k] >= c[0] + EMERGENCY_SWITCH_STEPS for c in contacts)) for k in ks]
        # for clearance alone: neither meets the step's own prediction (the other met no sooner), and this one
        # keeps the margin and more clearance
        clearer = [candidates[k][2] != "next" and (candidates[k][1] < 0 or not close)
                   and contacts[0][k] == contacts[0][0] == len(profiles[0][0]) and none_sooner[k] and out[k] <= 0.0
                   and lowest[k] > lowest[0] + EMERGENCY_SWITCH_GAIN_M for k in ks]
        better = [k for k in ks[1:] if out[k] <= max(out[0], 0.0) and (later[k] or clearer[k])]
        if better:
            choice = max(better, key=lambda k: (worst[k], contacts[0][k], lowest[k]))
    controls, states = rollouts[choice]
    return controls, states, candidates[choice][0]


def emergency_candidates(cfg: PlannerConfig) -> list[tuple[str, float, str]]:
    """``(name, acceleration [m/s^2], lateral law)`` of every candidate, braking to the lane centre first."""
    longitudinal = [("brake", -cfg.emergency_decel), ("hold", 0.0), ("accelerate", cfg.accel_rate)]
    return ([(name, accel, "centre") for name, accel in longitudinal]
            + [(f"{name}, keep offset", accel, "keep") for name, accel in longitudinal]
            + [(f"{name}, to the next lane", accel, "next") for name, accel in longitudinal])


def next_lane_centre(scene: Scene) -> float:
    """d of the centre of the lane across the line the ego is crossing, when it is more than
    ``MID_CHANGE_FRACTION`` of a lane width off its own lane's centre and that lane is there; else its own lane's
    centre (the law is then the lane-centre law, and never replaces it: the same rollout, found first)."""
    lanes = scene.lane_map
    own = scene.ego_lane
    centre = float(lanes.centres[own])
    d = float(np.nan_to_num(scene.ego[D]))
    if abs(d - centre) <= MID_CHANGE_FRACTION * float(lanes.widths[own]):
        return centre
    other = own + (1 if d > centre else -1)
    if not 0 <= other < lanes.n_lanes or not lanes.lane_exists(other, float(np.nan_to_num(scene.ego[S]))):
        return centre
    return float(lanes.centres[other])


def start_speed(scene: Scene, speed_command: float | None) -> float:
    """[m/s] the speed the emergency candidates ramp from: the measured one, or last step's speed command where
    that is lower by more than ``IN_FLIGHT_TOLERANCE``. The plant reaches a speed command within the step, so
    the two agree unless the vehicle lags its commands (actuator delay): then the measured speed is one step
    old, a ramp from it would re-command speeds already passed, and the braking would halve."""
    v = max(float(np.nan_to_num(scene.ego[SPEED])), 0.0)
    if speed_command is not None and np.isfinite(speed_command) and speed_command < v - IN_FLIGHT_TOLERANCE:
        return max(float(speed_command), 0.0)
    return v


def emergency_rollout(cfg: PlannerConfig, scene: Scene, accel: float, v0: float, lateral: str = "centre"
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Controls and states of one emergency candidate: speed changing at ``accel`` [m/s^2] (within
    ``[0, max_speed]``) from ``v0`` (:func:`start_speed`), steering heading first toward the lane centre
    (``lateral="centre"``), toward the ego's present lateral position (``"keep"``) or toward the centre of the
    lane across the line it is crossing (``"next"``, :func:`next_lane_centre`).

    Heading first: a car that brakes hard while still pointing out of its lane drifts sideways, so the
    lateral loop asks for at most 0.08 rad toward the centre and the heading loop closes in about 0.5 s,
    with the steering allowed to move at ``emergency_steer_rate``.
    """
    return emergency_rollouts(cfg, scene, [(accel, lateral)], v0)[0]


def emergency_rollouts(cfg: PlannerConfig, scene: Scene, laws: list[tuple[float, str]], v0: float
                       ) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`emergency_rollout` of every ``(accel, lateral)`` in ``laws`` at once: the candidates advance
    step by step side by side, so each step's arctan and tan are one numpy call for all of them (numpy's
    values for an array are its values for each scalar)."""
    n, dt, wheelbase = cfg.horizon, cfg.dt, cfg.geometry.wheelbase
    ego = np.nan_to_num(np.asarray(scene.ego, dtype=float))
    centre = float(scene.lane_map.centres[scene.ego_lane])
    targets = {"centre": centre, "keep": float(ego[D])}
    if any(lateral == "next" for _, lateral in laws):
        targets["next"] = next_lane_centre(scene)
    lane_d = [targets[lateral] for _, lateral in laws]
    accels = [accel for accel, _ in laws]
    start = (float(ego[S]), float(ego[D]), float(ego[HEADING]))
    k = len(laws)
    poses, speeds = [start] * k, [v0] * k
    steers = [float(np.nan_to_num(scene.ego_control[1]))] * k
    dsteer = cfg.emergency_steer_rate * dt
    controls, states = [[] for _ in range(k)], [[start] for _ in range(k)]
    # Python floats (numpy's per-scalar calls cost more than the arithmetic); min/max are np.clip's values,
    # while arctan and tan come from numpy (libm's differ in the last bit)
    for _ in range(n):
        turn = []
        for c in range(k):
            _, d, heading = poses[c]
            v = speeds[c] = min(max(speeds[c] + accels[c] * dt, 0.0), cfg.max_speed)
            desired_heading = min(max(-0.25 * (d - lane_d[c]), -0.08), 0.08)
            yaw_rate = 2.0 * (desired_heading - heading)  # [rad/s]
            turn.append(wheelbase * yaw_rate / max(v, 1.0))
        for c, wanted in enumerate(np.arctan(turn).tolist()):
            wanted = min(max(wanted, -cfg.max_steer), cfg.max_steer)
            steers[c] = min(max(wanted, steers[c] - dsteer), steers[c] + dsteer)
            controls[c].append((speeds[c], steers[c]))
        for c, tan_steer in enumerate(np.tan(steers).tolist()):
            poses[c] = bicycle_step(poses[c], speeds[c], tan_steer, dt, wheelbase)
            states[c].append(poses[c])
    return [(np.array(u), np.array(x)) for u, x in zip(controls, states)]


def emergency_clearances(cfg: PlannerConfig, scene: Scene, rollouts, step: StepData | None
                         ) -> list[np.ndarray] | None:
    """Per prediction of the traffic, per candidate, the exact box clearance [m] at every horizon step: against
    this step's predicted selected vehicles, and, where a selected car moves sideways, against the other lateral
    prediction of them (:meth:`StepData.obstacles_predicted_otherwise`); ``None`` when there is no usable
    prediction (then the emergency plan brakes).

    One prediction alone misleads: a car cutting across at constant velocity leaves free the lane it is entering,
    where it stops, and an evasion into that lane ends behind it with a gap braking cannot close in time; one
    settling on that lane's centre misses the car that drives on."""
    if step is None or not step.finite():
        return None
    try:
        rel = np.stack([states for _, states in rollouts])  # (candidates, N_p + 1, 3)
        rel[:, :, 0] -= scene.ego[S]
        profiles = [checks.clearance_profile(step, rel, cfg)]  # every candidate in one call
        otherwise = step.obstacles_predicted_otherwise(scene.lane_map, cfg)
        if otherwise is not None:
            profiles.append(checks.clearance_profile(dataclasses.replace(step, obstacles=otherwise), rel, cfg))
        return profiles if all(np.all(np.isfinite(c)) for c in profiles) else None
    except Exception:  # noqa: BLE001 - choosing a candidate must never stop the emergency plan
        return None


def road_excursion(cfg: PlannerConfig, states: np.ndarray, step: StepData) -> float:
    """[m] how far the ego's box (heading included) comes inside the NLP's ``road_margin`` of this step's road
    edges (``step.edges``), at worst along ``states`` (rows ``[s, d, heading]``); <= 0: it keeps the margin."""
    states = np.asarray(states, dtype=float)
    half = checks.lateral_half_extent(states[:, 2], cfg.geometry)
    right, left = step.edges
    return float(max(np.max(right + cfg.road_margin - (states[:, 1] - half)),
                     np.max(states[:, 1] + half - (left - cfg.road_margin))))


def leader_too_close(cfg: PlannerConfig, step: StepData) -> bool:
    """Whether even braking at the NLP's rate limit breaks the stopping rule behind the (predicted) leader
    (:func:`~tendency.planning.checks.stopping_reachable`); False where that cannot be told."""
    try:
        return not checks.stopping_reachable(step, cfg)
    except Exception:  # noqa: BLE001 - choosing a candidate must never stop the emergency plan
        return False


def first_contact(clearance: np.ndarray, touching: float = 0.05) -> int:
    """Index of the first horizon step whose clearance is below ``touching`` [m]; ``len`` if none."""
    hit = np.flatnonzero(np.asarray(clearance) < touching)
    return int(hit[0]) if hit.size else len(clearance)
