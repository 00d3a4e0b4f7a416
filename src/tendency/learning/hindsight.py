"""The hindsight open lane: which lane actually turned out to be the most open (``reward.open_lane_rule:
hindsight``).

The greedy rule's lane (:func:`tendency.prediction.lane_choice.most_open_lane` on Algorithm 1's roll-out) is a
forecast: every lane's leader is assumed to keep its speed for the whole look-ahead. Whether the leader then
slowed behind a queue, sped up, changed lane or was cut in on, only the episode can tell. Once an episode has
been driven, its recorded traffic answers the question the rule can only guess: for every step ``t`` and
every lane ``j`` the ego could have chosen (its own and the two neighbours), an IDM "ghost" of the ego starts
at the ego's state at ``t`` and follows, for ``hindsight_s``, whatever vehicle actually was ahead of it in
lane ``j`` at each later step (the interaction model's IDM, desired speed and braking limit). The lane whose
ghost got furthest, by ``progress_margin_m`` over the ego's own, is the one ``r_dt`` should have pointed at.

The learner is then taught by its own experience, not by the rule: the rule stays the reference it is
measured against. Its state has to let it anticipate what only hindsight shows (the traffic's flow per lane,
the longer roll-outs, the gaps behind: ``configs/hindsight_learner.yaml``). The ghost is a counterfactual
that does not interact: traffic does not react to it, as the rule's roll-out does not either.

Everything here is plain numpy on the recorded states; :class:`TrafficRecord` is what an env keeps per
episode, :func:`hindsight_progress` and :func:`hindsight_lanes` the computation (vectorised over the
episode's steps).
"""
from __future__ import annotations

import numpy as np

from tendency.perception.scene import D, S, SPEED
from tendency.prediction.idm import IdmParams, idm_acceleration
from tendency.learning.reward import tendency_reward
from tendency.prediction.lane_choice import most_open_lane

NO_LANE = -1  # a step too close to the episode's end to judge: no r_dt for it


class TrafficRecord:
    """The states an episode went through, one snapshot per scene (the scene each tendency was chosen in,
    and the last one): the ego's ``s``, speed and lane, every traffic vehicle's ``s``, ``d``, speed and
    length by its stable id."""

    def __init__(self) -> None:
        self.ego: list[tuple[float, float, int]] = []  # (s, speed, lane) per snapshot
        self.traffic: list[dict[int, tuple[float, float, float]]] = []  # id -> (s, d, speed) per snapshot
        self.lengths: dict[int, float] = {}

    def __len__(self) -> int:
        return len(self.ego)

    def window(self, start: int, stop: int) -> "TrafficRecord":
        """The snapshots ``start .. stop - 1`` as a record of their own."""
        part = TrafficRecord()
        part.ego, part.traffic = self.ego[start:stop], self.traffic[start:stop]
        part.lengths = {vid: self.lengths[vid] for rows in part.traffic for vid in rows}
        return part

    def add(self, scene, default_length: float) -> None:
        ego = scene.ego
        self.ego.append((float(ego[S]), float(ego[SPEED]), int(scene.ego_lane)))
        ids = np.asarray(scene.traffic_ids, dtype=int).reshape(-1)
        if ids.shape[0] != scene.traffic.shape[0]:  # a scene without ids: rows are their own ids
            ids = np.arange(scene.traffic.shape[0])
        lengths = scene.traffic_sizes(default_length, 0.0)[:, 0]
        rows = {}
        for vid, row, length in zip(ids.tolist(), scene.traffic.tolist(), lengths.tolist()):
            rows[vid] = (row[S], row[D], row[SPEED])
            self.lengths.setdefault(vid, length)
        self.traffic.append(rows)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(ego_s, ego_v, ego_lane, traffic (K, N, 3) [s, d, speed] with NaN where absent, lengths (N,))``
        over the K snapshots and the N vehicles ever seen (id order)."""
        ego = np.asarray(self.ego, dtype=float).reshape(-1, 3)
        ids = sorted(self.lengths)
        column = {vid: k for k, vid in enumerate(ids)}
        traffic = np.full((len(self.traffic), len(ids), 3), np.nan)
        for k, rows in enumerate(self.traffic):
            for vid, row in rows.items():
                traffic[k, column[vid]] = row
        lengths = np.asarray([self.lengths[vid] for vid in ids], dtype=float)
        return ego[:, 0], ego[:, 1], ego[:, 2].astype(int), traffic, lengths, np.asarray(ids, dtype=int)


def hindsight_progress(ego_s: np.ndarray, ego_v: np.ndarray, traffic: np.ndarray, lengths: np.ndarray,
                       lane_centres: np.ndarray, lane_width: float, *, horizon: int, dt: float,
                       desired_speed: float, params: IdmParams = IdmParams(), vehicle_length: float = 5.0,
                       vehicle_width: float = 2.0, max_decel: float = 3.0, first_only: bool = False
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``(progress (T, m), steps (T,))``: for each of the ``T = K - 1`` decision steps of a record of ``K``
    snapshots, how far [m] an IDM ghost of the ego gets in each lane in ``steps[t] = min(horizon, T - t)``
    steps, following the vehicle actually ahead of it in that lane at each snapshot.

    A vehicle is in lane ``j`` when its centre is within half a lane and half a vehicle width of the lane's
    centre (a car changing lanes is in both); it leads the ghost when its centre is ahead of the ghost's tail
    less its own half length (a car alongside leads, as in Algorithm 1's roll-out: the ghost has to slot in
    behind it). The gap is bumper to bumper; the ghost brakes at most ``max_decel``. ``first_only``: only the
    first decision step (``T = 1`` rows), what an online learner needs of its oldest waiting transition.
    """
    n_snap = ego_s.shape[0]
    n_steps = n_snap - 1
    m = len(lane_centres)
    if n_steps <= 0:
        return np.zeros((0, m)), np.zeros(0, dtype=int)
    t = np.arange(1 if first_only else n_steps)
    steps = np.minimum(horizon, n_steps - t)
    pos, lat, speed = traffic[..., 0], traffic[..., 1], traffic[..., 2]
    half = (vehicle_length + lengths) / 2.0  # (N,) centre distance of touching bumpers
    progress = np.zeros((t.shape[0], m))
    for j, centre in enumerate(np.asarray(lane_centres, dtype=float)):
        in_lane = np.abs(lat - centre) < (lane_width + vehicle_width) / 2.0  # (K, N); NaN -> False
        s = ego_s[t].astype(float)
        v = np.maximum(ego_v[t].astype(float), 0.0)
        for k in range(horizon):
            live = k < steps
            if not live.any():
                break
            snap = np.minimum(t + k, n_snap - 1)
            ahead = pos[snap] - s[:, None]  # (T, N) centre distances, NaN where absent
            leads = in_lane[snap] & (ahead > -half)
            gaps = np.where(leads, ahead - half, np.inf)
            lead = np.argmin(gaps, axis=1)
            gap = gaps[t, lead]
            lead_speed = np.where(np.isfinite(gap), np.nan_to_num(speed[snap, lead]), 0.0)
            accel = np.maximum(idm_acceleration(v, desired_speed, gap, v - lead_speed, params), -max_decel)
            s = np.where(live, s + v * dt, s)
            v = np.where(live, np.maximum(v + accel * dt, 0.0), v)
        progress[:, j] = s - ego_s[t]
    return progress, steps


def hindsight_lanes(record: TrafficRecord, *, lane_centres: np.ndarray, lane_width: float, horizon: int,
                    min_steps: int, margin: float, dt: float, desired_speed: float, params: IdmParams,
                    vehicle_length: float, max_decel: float, first_only: bool = False) -> np.ndarray:
    """(T,) the hindsight open lane of each decision step of ``record`` (:data:`NO_LANE` where fewer than
    ``min_steps`` steps of the episode followed it): the ego's lane or the neighbour whose ghost got furthest,
    by more than ``margin`` [m] (:func:`most_open_lane`, the rule's own choice on the hindsight progress).
    ``first_only``: the first step's only (:func:`hindsight_progress`)."""
    ego_s, ego_v, ego_lane, traffic, lengths, _ = record.arrays()
    if traffic.shape[1] == 0:
        traffic = np.full((ego_s.shape[0], 1, 3), np.nan)
        lengths = np.full(1, vehicle_length)
    progress, steps = hindsight_progress(ego_s, ego_v, traffic, lengths, lane_centres, lane_width,
                                         horizon=horizon, dt=dt, desired_speed=desired_speed, params=params,
                                         vehicle_length=vehicle_length, max_decel=max_decel, first_only=first_only)
    return np.asarray([most_open_lane(p, int(lane), margin) if n >= min_steps else NO_LANE
                       for p, lane, n in zip(progress, ego_lane[:-1], steps)], dtype=int)


def hindsight_steps(reward, dt: float) -> int:
    """How many control steps of ``dt`` [s] a ghost follows the recorded traffic (``reward.hindsight_s``)."""
    return max(int(round(reward.hindsight_s / dt)), 1)


def hindsight_tendency_rewards(record: TrafficRecord, tendencies, reward, planner, lane_map, *,
                               first_only: bool = False) -> np.ndarray:
    """The ``r_dt`` of each decision step of ``record`` whose tendency is ``tendencies[t]``, against its hindsight
    open lane (0 where too little of the episode followed the step to judge), with the settings of a
    ``RewardConfig`` (``hindsight_s``, ``hindsight_min_s``, ``progress_margin_m``, the ``r_dt`` weights) and the
    interaction model of a ``PlannerConfig`` (IDM, desired speed, braking limit, step), on the lanes of
    ``lane_map``. ``first_only``: the first step's only."""
    lanes = hindsight_lanes(record, lane_centres=lane_map.centres, lane_width=lane_map.lane_width,
                            horizon=hindsight_steps(reward, planner.dt),
                            min_steps=int(round(reward.hindsight_min_s / planner.dt)),
                            margin=reward.progress_margin_m, dt=planner.dt, desired_speed=planner.desired_speed,
                            params=planner.idm, vehicle_length=planner.geometry.length,
                            max_decel=planner.accel_rate, first_only=first_only)
    return np.asarray([0.0 if lane == NO_LANE else
                       tendency_reward(eps, int(lane), lane_map.n_lanes, reward.tendency_weight, reward.tendency_scale)
                       for eps, lane in zip(tendencies, lanes)], dtype=float)
