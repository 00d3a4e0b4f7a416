"""The tendency network's input ``s^eps`` (paper Eq. 27, DESIGN.md).

Per lane ``j`` (0 = rightmost), from that lane's nearest front vehicle in the potential-impact set:

- ``D_j = clip(gap_j / D_max, 0, 1)`` with ``gap_j`` the bumper-to-bumper longitudinal gap [m]
  (``s_front - s_ego - a``). A car alongside (negative gap) reads 0; the paper's ``min(d / D_max, 1)``
  would go negative.
- ``L_j = (clip(l_j, -3, 3) + 3) / 6`` with ``l_j = d_front - d_ego`` [m] its lateral offset from the ego.

A lane **without a front vehicle** in sensing range reads ``D_j = 1`` (as open as it gets) and ``L_j`` of
that lane's centre line's offset from the ego, so ``L`` still tells where the lane lies.

Optional extras, in this order after the ``2m`` core entries: per-lane relative speeds
``(v_front - v_ego) / v_max`` clipped to ``[-1, 1]`` (a free lane reads 1), then ``v_ego / v_max``
clipped to ``[0, 1]``, then per lane the interaction model's look-ahead progress relative to the ego's own
lane, ``P_j = clip((progress_j - progress_own) / progress_scale_m, -1, 1)`` (Algorithm 1 rolled out over
``progress_lookahead_s``: how much further the ego would get behind lane ``j``'s leader; docs/learning.md). :func:`feature_names` lists what a config produces; it is stored in checkpoints
so that a policy is never fed features it was not trained on.
"""
from __future__ import annotations

import numpy as np

from tendency.learning.config import FeatureConfig
from tendency.perception.scene import D, S, SPEED, Scene
from tendency.perception.selection import ImpactSet

LATERAL_CLIP_M = 3.0  # [m] |l| beyond this reads as 0 or 1 (paper Eq. 27)


def feature_names(n_lanes: int, config: FeatureConfig) -> tuple[str, ...]:
    """Names of the entries of ``s^eps``, in order (lane 0 = rightmost)."""
    names = [n for j in range(n_lanes) for n in (f"D_{j}", f"L_{j}")]
    if config.relative_speeds:
        names += [f"V_{j}" for j in range(n_lanes)]
    if config.ego_speed:
        names.append("ego_speed")
    if config.interaction_progress:
        names += [f"P_{j}" for j in range(n_lanes)]
    return tuple(names)


def feature_bounds(n_lanes: int, config: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of every entry (the observation space's box)."""
    low = [0.0] * (2 * n_lanes) + [-1.0] * (n_lanes if config.relative_speeds else 0) + (
        [0.0] if config.ego_speed else []) + [-1.0] * (n_lanes if config.interaction_progress else 0)
    return np.array(low, dtype=np.float32), np.ones(len(low), dtype=np.float32)


def front_gaps(scene: Scene, impact: ImpactSet, vehicle_length: float) -> np.ndarray:
    """(m,) bumper-to-bumper gap [m] to each lane's front vehicle; ``inf`` where the lane has none."""
    has_front = impact.front_index >= 0
    gap = impact.front_states[:, S] - scene.ego[S] - vehicle_length
    return np.where(has_front, gap, np.inf)


def tendency_features(scene: Scene, impact: ImpactSet, config: FeatureConfig, *, vehicle_length: float,
                      v_max: float, progress: np.ndarray | None = None) -> np.ndarray:
    """``s^eps`` of one scene, float32, inside :func:`feature_bounds`.

    ``progress``: (m,) the interaction model's look-ahead progress per lane [m]
    (:func:`tendency.planning.nmpc.interaction_progress` over ``config.progress_lookahead_s``); required
    when ``config.interaction_progress`` is on.
    """
    lanes = scene.lane_map
    has_front = impact.front_index >= 0
    gap = front_gaps(scene, impact, vehicle_length)
    dist = np.clip(gap / config.max_distance_m, 0.0, 1.0)  # inf / D_max -> 1
    lateral = np.where(has_front, impact.front_states[:, D], lanes.centres) - scene.ego[D]
    lat = (np.clip(lateral, -LATERAL_CLIP_M, LATERAL_CLIP_M) + LATERAL_CLIP_M) / (2 * LATERAL_CLIP_M)
    parts = [np.stack([dist, lat], axis=1).ravel()]
    v_ego = float(scene.ego[SPEED])
    if config.relative_speeds:
        rel = np.where(has_front, (impact.front_states[:, SPEED] - v_ego) / v_max, 1.0)
        parts.append(np.clip(rel, -1.0, 1.0))
    if config.ego_speed:
        parts.append([np.clip(v_ego / v_max, 0.0, 1.0)])
    if config.interaction_progress:
        if progress is None:
            raise ValueError("features.interaction_progress needs the interaction model's progress per lane")
        progress = np.asarray(progress, dtype=float)
        parts.append(np.clip((progress - progress[scene.ego_lane]) / config.progress_scale_m, -1.0, 1.0))
    return np.concatenate(parts).astype(np.float32)
