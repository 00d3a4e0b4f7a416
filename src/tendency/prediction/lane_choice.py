"""Which lane is "more wide open": the interaction model's own answer (numpy only).

The interaction model (Algorithm 1) already predicts how far the ego would get behind each lane's leader;
run over a longer look-ahead than the planner's 3 s horizon, that progress weighs both how far away the
leader is and how fast it drives, which a front gap alone does not (a close but fast leader beats a far but
slow one after a few seconds). Two users share this rule so they cannot drift apart:

- the reward's tendency term ``r_dt`` (``tendency.learning.reward``) points the learner at this lane;
- the rule-based ``GreedyTendency`` (``tendency.agents``) drives toward it, a reference for the learner.

Only the ego's lane and its two neighbours compete (one lane change at a time; the planner's constraints
decide whether and when the move is safe), and a neighbour must promise ``margin`` metres more than the
ego's own lane, which keeps the choice from dithering between two nearly equal lanes.
"""
from __future__ import annotations

import numpy as np

from tendency.perception.scene import S, Scene
from tendency.perception.selection import ImpactSet
from tendency.prediction.idm import IdmParams, rollout_lane_targets


def lane_progress(scene: Scene, impact: ImpactSet, *, lookahead_s: float, dt: float, desired_speed: float,
                  params: IdmParams = IdmParams(), vehicle_length: float = 5.0, max_decel: float = 3.0) -> np.ndarray:
    """(m,) distance [m] the ego would cover in ``lookahead_s`` following each lane's leader by IDM."""
    steps = max(int(round(lookahead_s / dt)), 1)
    rollout = rollout_lane_targets(scene, impact, horizon=steps, dt=dt, desired_speed=desired_speed, params=params,
                                   vehicle_length=vehicle_length, max_decel=max_decel)
    return rollout.target[:, 0] - scene.ego[S]


def most_open_lane(progress: np.ndarray, ego_lane: int, margin: float = 2.0) -> int:
    """The neighbour of ``ego_lane`` with the largest ``progress`` if it beats the ego's lane by more than
    ``margin`` [m], else ``ego_lane``. Between two equally good neighbours the left one wins (overtaking side)."""
    progress = np.asarray(progress, dtype=float)
    m = progress.shape[0]
    neighbours = [j for j in (ego_lane - 1, ego_lane + 1) if 0 <= j < m]
    if not neighbours:
        return int(ego_lane)
    best = max(neighbours, key=lambda j: (progress[j], j))
    return int(best) if progress[best] > progress[ego_lane] + margin else int(ego_lane)
