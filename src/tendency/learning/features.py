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

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from tendency.learning.config import FeatureConfig
from tendency.perception.scene import D, S, SPEED, Scene
from tendency.perception.selection import ImpactSet, lane_membership
from tendency.planning.weights import most_open_tendency

if TYPE_CHECKING:
    from tendency.planning.config import PlannerConfig

LATERAL_CLIP_M = 3.0  # [m] |l| beyond this reads as 0 or 1 (paper Eq. 27)


class LaneBlock(NamedTuple):
    """One per-lane block of ``s^eps`` after the ``D_j, L_j`` core: its name prefix, its bounds, and the value a
    "no lane" entry reads (the block's closed end: what a blocked lane would show; agents/lane_window.py)."""

    prefix: str
    low: float
    high: float
    closed: float


class Scalar(NamedTuple):
    """One entry of ``s^eps`` that is not per lane: its name and bounds. ``tendency``: the entry is a tendency on
    the road's lanes (a lane window translates it to its own lanes)."""

    name: str
    low: float
    high: float
    tendency: bool = False


RULE_TENDENCY = "rule_tendency"  # the greedy rule's tendency, the base a residual network adds to


def progress_prefix(horizon_s: float) -> str:
    """Name prefix of an extra progress block: ``P16s`` for a 16 s roll-out."""
    return f"P{horizon_s:g}s"


def layout(config: FeatureConfig) -> list[LaneBlock | Scalar]:
    """The blocks after the core, in order."""
    blocks: list[LaneBlock | Scalar] = []
    if config.relative_speeds:
        blocks.append(LaneBlock("V", -1.0, 1.0, -1.0))
    if config.ego_speed:
        blocks.append(Scalar("ego_speed", 0.0, 1.0))
    if config.interaction_progress:
        blocks.append(LaneBlock("P", -1.0, 1.0, -1.0))
    blocks += [LaneBlock(progress_prefix(h), -1.0, 1.0, -1.0) for h in config.progress_horizons_s]
    if config.rear:
        blocks += [LaneBlock("R", 0.0, 1.0, 0.0), LaneBlock("W", -1.0, 1.0, 1.0)]
    if config.lane_flow:
        blocks.append(LaneBlock("F", -1.0, 1.0, -1.0))
    if config.residual:
        blocks.append(Scalar(RULE_TENDENCY, -1.0, 1.0, tendency=True))
    return blocks


def feature_names(n_lanes: int, config: FeatureConfig) -> tuple[str, ...]:
    """Names of the entries of ``s^eps``, in order (lane 0 = rightmost)."""
    names = [n for j in range(n_lanes) for n in (f"D_{j}", f"L_{j}")]
    for block in layout(config):
        names += [block.name] if isinstance(block, Scalar) else [f"{block.prefix}_{j}" for j in range(n_lanes)]
    return tuple(names)


def feature_bounds(n_lanes: int, config: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of every entry (the observation space's box)."""
    low, high = [0.0] * (2 * n_lanes), [1.0] * (2 * n_lanes)
    for block in layout(config):
        k = 1 if isinstance(block, Scalar) else n_lanes
        low += [block.low] * k
        high += [block.high] * k
    return np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)


def network_tendency(obs: np.ndarray, output: float, config: FeatureConfig) -> float:
    """The tendency a network output stands for: the output itself, or with ``features.residual`` the greedy rule's
    tendency (the state's last entry) plus the output, clipped to ``[-1, 1]``."""
    if not config.residual:
        return float(output)
    return float(np.clip(float(obs[-1]) + float(output), -1.0, 1.0))


def front_gaps(scene: Scene, impact: ImpactSet, vehicle_length: float) -> np.ndarray:
    """(m,) bumper-to-bumper gap [m] to each lane's front vehicle; ``inf`` where the lane has none."""
    has_front = impact.front_index >= 0
    gap = impact.front_states[:, S] - scene.ego[S] - vehicle_length
    return np.where(has_front, gap, np.inf)


def tendency_features(scene: Scene, impact: ImpactSet, config: FeatureConfig, *, vehicle_length: float,
                      v_max: float, progress: np.ndarray | None = None,
                      horizon_progress: list[np.ndarray] | None = None) -> np.ndarray:
    """``s^eps`` of one scene, float32, inside :func:`feature_bounds`.

    ``progress``: (m,) the interaction model's look-ahead progress per lane [m]
    (:func:`tendency.planning.nmpc.interaction_progress` over ``config.progress_lookahead_s``); required
    when ``config.interaction_progress`` is on. ``horizon_progress``: the same over each of
    ``config.progress_horizons_s``, in order. :func:`scene_features` computes both.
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
        parts.append(_relative_progress(progress, scene.ego_lane, config.progress_scale_m))
    if config.progress_horizons_s:
        if horizon_progress is None or len(horizon_progress) != len(config.progress_horizons_s):
            raise ValueError("features.progress_horizons_s needs the interaction model's progress at each horizon")
        parts += [_relative_progress(p, scene.ego_lane, config.progress_scale_m) for p in horizon_progress]
    if config.rear:
        has_rear = impact.rear_index >= 0
        rear_gap = np.where(has_rear, scene.ego[S] - impact.rear_states[:, S] - vehicle_length, np.inf)
        parts.append(np.clip(rear_gap / config.max_distance_m, 0.0, 1.0))
        closing = np.where(has_rear, (impact.rear_states[:, SPEED] - v_ego) / v_max, -1.0)  # none: nothing closes
        parts.append(np.clip(closing, -1.0, 1.0))
    if config.lane_flow:
        parts.append(lane_flow(scene, config.max_distance_m, v_max))
    if config.residual:
        if progress is None:
            raise ValueError("features.residual needs the interaction model's progress per lane")
        parts.append([most_open_tendency(progress, scene.ego_lane)])
    return np.concatenate(parts).astype(np.float32)


def _relative_progress(progress: np.ndarray, ego_lane: int, scale_m: float) -> np.ndarray:
    progress = np.asarray(progress, dtype=float)
    return np.clip((progress - progress[ego_lane]) / scale_m, -1.0, 1.0)


def lane_flow(scene: Scene, reach_m: float, v_max: float) -> np.ndarray:
    """(m,) per lane, the mean speed of its vehicles ahead of the ego within ``reach_m`` (bumper to centre is not
    needed here: centres) relative to the ego's speed, ``/ v_max`` clipped to ``[-1, 1]``; a lane with none reads
    1 (nothing holds it back). Where the nearest leader says how the next seconds go, the flow says how the lane
    moves beyond it: a fast lane behind one slow car, a queue behind a fast one."""
    m = scene.lane_map.n_lanes
    v_ego = float(scene.ego[SPEED])
    if scene.traffic.shape[0] == 0:
        return np.ones(m)
    ds = scene.traffic[:, S] - scene.ego[S]
    ahead = (ds > 0) & (ds <= reach_m)
    member = lane_membership(scene) & ahead[:, None]
    counts = member.sum(axis=0)
    speeds = (member * scene.traffic[:, SPEED, None]).sum(axis=0)
    mean = np.divide(speeds, counts, out=np.zeros(m), where=counts > 0)
    return np.where(counts > 0, np.clip((mean - v_ego) / v_max, -1.0, 1.0), 1.0)


def scene_features(planner_config: PlannerConfig, scene: Scene, impact: ImpactSet, config: FeatureConfig, *,
                   vehicle_length: float, v_max: float) -> tuple[np.ndarray, np.ndarray | None]:
    """``s^eps`` of ``scene`` with every interaction-model roll-out it needs (the planner's IDM, desired speed and
    braking limit), and the progress over ``config.progress_lookahead_s`` (None when not part of the state) --
    the one way the training env and the learned tendency build the network's input."""
    from tendency.planning.nmpc import interaction_progress  # casadi-free callers (reward tests) skip the planner

    progress = (interaction_progress(planner_config, scene, impact, config.progress_lookahead_s)
                if config.interaction_progress else None)
    horizons = [interaction_progress(planner_config, scene, impact, h) for h in config.progress_horizons_s]
    obs = tendency_features(scene, impact, config, vehicle_length=vehicle_length, v_max=v_max, progress=progress,
                            horizon_progress=horizons)
    return obs, progress
