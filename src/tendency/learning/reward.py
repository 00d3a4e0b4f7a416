"""Reward of the tendency learner, ``r = r_s + r_n + r_dt`` (paper Eqs. 28-31); ``docs/reward.md`` explains it.

Every term is a pure function of plain numbers so it can be tested on hand-made scenes:

- :func:`speed_reward` ``r_s = rho_s v / v_max``;
- :func:`proximity_penalty` ``r_n = sum_i rho_n / (ds_i^2 + dd_i^2)`` over the distinct selected vehicles,
  centre distances floored at ``proximity_min_distance_m``;
- :func:`tendency_reward` ``r_dt``: "tend toward the more wide-open direction". The lane the tendency should
  point at is chosen by ``reward.open_lane_rule`` (:func:`tendency.learning.env.open_lane`): by default the
  interaction model's most open lane (:func:`tendency.prediction.lane_choice.most_open_lane`), or
  :func:`preferred_lane` here (the freest lane by front gap); ``r_dt`` is largest when the tendency's lane
  coordinate ``c(eps)`` is that lane and falls linearly with the distance in lanes.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tendency.learning.config import RewardConfig
from tendency.perception.scene import D, S
from tendency.planning.weights import lane_coordinate


class RewardTerms(NamedTuple):
    speed: float  # r_s
    proximity: float  # r_n
    tendency: float  # r_dt

    @property
    def total(self) -> float:
        return self.speed + self.proximity + self.tendency


def speed_reward(speed: float, v_max: float, weight: float = 1.3) -> float:
    """``r_s = rho_s * v / v_max`` (Eq. 28); ``speed`` [m/s], ``v_max`` [m/s]."""
    return float(weight * speed / v_max)


def proximity_penalty(ego: np.ndarray, others: np.ndarray, weight: float = -0.08,
                      min_distance: float = 1.0) -> float:
    """``r_n = sum_i rho_n / (ds_i^2 + dd_i^2)`` (Eq. 29) over the rows of ``others`` ([s, d, ...]).

    ``ds``, ``dd`` are centre-to-centre longitudinal and lateral distances [m]; a squared distance below
    ``min_distance^2`` counts as ``min_distance^2`` so the term stays bounded by ``n * rho_n / min_distance^2``.
    """
    others = np.asarray(others, dtype=float).reshape(-1, np.asarray(ego).shape[-1])
    if others.shape[0] == 0:
        return 0.0
    dist2 = (others[:, S] - ego[S]) ** 2 + (others[:, D] - ego[D]) ** 2
    return float(weight * np.sum(1.0 / np.maximum(dist2, min_distance**2)))


def preferred_lane(front_gaps: np.ndarray, ego_lane: int, *, max_distance: float, margin: float = 10.0,
                   enter_gap: float = 5.0) -> int:
    """The lane the tendency should point at: the freest lane the ego can reach.

    Parameters
    ----------
    front_gaps : (m,) bumper gap [m] to each lane's front vehicle, ``inf`` for none.
    ego_lane : the ego's lane.
    max_distance : gaps are capped here [m] (``D_max``: beyond it every lane is equally open).
    margin : another lane must be this much freer [m] than the ego's own lane to be preferred (no lane
        change for a few metres).
    enter_gap : a lane whose front gap is below this [m] (a car alongside or just ahead) cannot be entered,
        and the lanes beyond it cannot be reached through it.

    Among equally free other lanes the nearer wins, then the left one (overtaking on the left).
    """
    openness = np.minimum(np.asarray(front_gaps, dtype=float), max_distance)
    m = openness.shape[0]
    reachable = []
    for step in (1, -1):
        j = ego_lane + step
        while 0 <= j < m and openness[j] >= enter_gap:
            reachable.append(j)
            j += step
    if not reachable:
        return int(ego_lane)
    best = min(reachable, key=lambda j: (-openness[j], abs(j - ego_lane), -j))
    return int(best) if openness[best] > openness[ego_lane] + margin else int(ego_lane)


def tendency_reward(tendency: float, target_lane: int, n_lanes: int, weight: float = 20.0,
                    scale: float = 0.025) -> float:
    """``r_dt = rho_dt * scale * (1/2 - |c(eps) - j*| / (m - 1))``, in ``[-rho_dt scale / 2, +rho_dt scale / 2]``.

    ``c(eps) = (eps + 1) / 2 * (m - 1)`` is the tendency's lane coordinate (the planner's Eq. 19 map) and
    ``j*`` the preferred lane. With ``scale = 1`` and two lanes this is exactly paper Eq. 31 read on the
    lane coordinate ``c in [0, 1]``: ``-rho_dt c + 10`` when the right lane is the open one, ``rho_dt c - 10``
    when the left one is. A one-lane road has no direction to prefer: 0.
    """
    if n_lanes < 2:
        return 0.0
    c = lane_coordinate(tendency, n_lanes)
    return float(weight * scale * (0.5 - abs(c - target_lane) / (n_lanes - 1)))


def reward_terms(*, speed: float, v_max: float, ego: np.ndarray, neighbours: np.ndarray, tendency: float,
                 target_lane: int, n_lanes: int, config: RewardConfig) -> RewardTerms:
    """All three terms of one transition with the weights of ``config``."""
    return RewardTerms(
        speed=speed_reward(speed, v_max, config.speed_weight),
        proximity=proximity_penalty(ego, neighbours, config.proximity_weight, config.proximity_min_distance_m),
        tendency=tendency_reward(tendency, target_lane, n_lanes, config.tendency_weight, config.tendency_scale),
    )
