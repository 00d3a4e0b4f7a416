"""A tendency trained on a road of one lane count, driving a road of another: it sees a window of lanes around the ego.

The learned tendency network reads two entries per lane (``D_j``, ``L_j``, and the optional per-lane extras),
so a network trained on the 3-lane highway takes exactly 3 lanes. :class:`LaneWindowTendency` shows it
``window`` lanes around the ego's lane -- its own lane, the one to its left and the one to its right:

- **a wider road** (4-6 lanes; the NGSIM US-101 windows have 5-6): the window is lanes of the road, centred on
  the ego's lane and shifted inward at the road's edges (in the rightmost lane the window is lanes 0-2);
- **a narrower road** (2 lanes for a 3-lane network): the window holds every lane of the road, the ego's lane
  as near its middle as the road allows, and the window lanes beyond the road's edge are "no lane" entries:
  every per-lane feature at its closed end -- ``D = 0`` (a car alongside), ``L`` beyond the road on that side
  (0 right of it, 1 left of it: the clipped offset of a lane a lane width away), ``V = -1`` and ``P = -1``
  (:func:`padded_features`). The network reads such a lane as blocked, and a tendency toward it is clipped to
  the road's outermost lane, so the ego never aims off the road.

The network's tendency is a lane coordinate within the window; it is translated to the same lane coordinate on
the whole road (:func:`road_tendency`), so the planner, the lane commitment and the interaction model keep working
on every lane. The network can therefore choose at most one lane to either side per decision, as it did when
it was trained: relative lanes, own / left / right.
"""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from tendency.perception.scene import LaneMap, Scene
from tendency.planning.weights import lane_coordinate, lane_tendency

if TYPE_CHECKING:
    from collections.abc import Sequence

    from tendency.learning.features import LaneBlock, Scalar


def window_start(ego_lane: int, n_lanes: int, window: int) -> int:
    """The lowest lane of the ``window`` lanes centred on ``ego_lane``, kept inside ``0..n_lanes - 1``."""
    return int(np.clip(ego_lane - window // 2, 0, max(n_lanes - window, 0)))


def padded_window_start(ego_lane: int, n_lanes: int, window: int) -> int:
    """On a road of fewer lanes than ``window``: the window's lowest lane (negative: "no lane" entries right of the
    road), the ego's lane as near the window's middle as keeps every lane of the road inside the window."""
    return int(np.clip(ego_lane - window // 2, n_lanes - window, 0))


def padded_features(obs: np.ndarray, n_lanes: int, first_lane: int, window: int,
                    blocks: Sequence[LaneBlock | Scalar]) -> np.ndarray:
    """``obs`` (the features of a road of ``n_lanes`` lanes, :func:`tendency.learning.features.tendency_features`)
    as the features of the window lanes ``first_lane .. first_lane + window - 1``; lanes outside the road are
    "no lane" entries (module doc): ``D = 0``, ``L = 0`` right of the road / ``1`` left of it, every other per-lane
    block at its closed end (``LaneBlock.closed``: ``V = P = F = -1``, no gap behind, a follower closing fast).
    ``blocks``: the state's layout after the core (:func:`tendency.learning.features.layout`)."""
    obs = np.asarray(obs, dtype=np.float32)
    m = n_lanes
    lanes = np.arange(first_lane, first_lane + window)
    missing = (lanes < 0) | (lanes >= m)
    idx = np.clip(lanes, 0, m - 1)
    if obs.size < 2 * m:
        raise ValueError(f"features of {obs.size} entries do not match {m} lanes and the feature settings")
    core = obs[:2 * m].reshape(m, 2)[idx].copy()
    core[missing, 0] = 0.0
    core[missing, 1] = np.where(lanes[missing] < 0, 0.0, 1.0)
    parts, pos = [core.ravel()], 2 * m
    for block in blocks:
        if not hasattr(block, "closed"):  # an entry that is not per lane
            value = obs[pos:pos + 1]
            if block.tendency:  # a tendency on the road's lanes: the same lane coordinate in the window
                value = np.array([road_to_window_tendency(float(value[0]), first_lane, window, m)], dtype=np.float32)
            parts.append(value)
            pos += 1
            continue
        values = obs[pos:pos + m][idx].copy()
        values[missing] = block.closed
        parts.append(values)
        pos += m
    if pos != obs.size:
        raise ValueError(f"features of {obs.size} entries do not match {m} lanes and the feature settings")
    return np.concatenate(parts).astype(np.float32)


def road_to_window_tendency(tendency: float, first_lane: int, window: int, n_lanes: int) -> float:
    """A tendency on the road as the window's tendency toward the same lane coordinate (:func:`road_tendency`'s
    inverse on the road's lanes)."""
    coordinate = (lane_coordinate(tendency, n_lanes) if n_lanes >= 2 else 0.0) - first_lane
    return float(np.clip(2.0 * coordinate / (window - 1) - 1.0, -1.0, 1.0))


def road_tendency(window_tendency: float, first_lane: int, window: int, n_lanes: int) -> float:
    """The window's tendency as a tendency on the road: the same lane coordinate, clipped to the road's lanes."""
    if n_lanes < 2:
        return 0.0
    coordinate = first_lane + lane_coordinate(window_tendency, window)
    return 2.0 * float(np.clip(coordinate, 0.0, n_lanes - 1)) / (n_lanes - 1) - 1.0


def window_scene(scene: Scene, first_lane: int, window: int) -> Scene:
    """``scene`` on the road made of lanes ``first_lane .. first_lane + window - 1`` (same coordinates: the
    window's lane ``j`` is the road's lane ``first_lane + j``, at the same ``d``). Traffic outside the window's
    lanes stays in the scene; the potential-impact selection only picks vehicles that overlap a window lane."""
    lanes = scene.lane_map
    widths = lanes.widths[first_lane:first_lane + window]
    sub = LaneMap.from_widths(widths, right_edge=float(lanes.boundaries[first_lane]), route_length=lanes.route_length)
    if lanes.lane_widths is None:  # uniform road: keep the uniform representation (same floats as the road's)
        sub = LaneMap(n_lanes=window, lane_width=lanes.lane_width, right_edge=sub.right_edge,
                      route_length=lanes.route_length)
    return dataclasses.replace(scene, lane_map=sub)


class LaneWindowTendency:
    """Tendency source: ``inner`` (trained on ``window`` lanes) applied to the window around the ego (module doc).

    On a narrower road ``inner`` must be a :class:`~tendency.learning.policy.LearnedTendency` (its features are
    padded with "no lane" entries); on a wider one any tendency source taking a scene will do.

    ``planner`` is set by :class:`~tendency.agents.planner_agents.TendencyAgent` (the inner source's
    interaction-model features use its settings); the window's potential-impact set comes from its selection.
    """

    def __init__(self, inner, window: int = 3) -> None:
        self.inner, self.window = inner, int(window)
        self._planner = None

    @property
    def planner(self):
        return self._planner

    @planner.setter
    def planner(self, planner) -> None:
        self._planner = planner
        self.inner.planner = planner

    def reset(self) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        m = scene.lane_map.n_lanes
        if m == self.window:
            return self.inner(scene, impact, lane_targets)
        if m > self.window:
            first = window_start(scene.ego_lane, m, self.window)
            sub = window_scene(scene, first, self.window)
            tendency = float(self.inner(sub, self._planner.select(sub), None))
        else:
            first = padded_window_start(scene.ego_lane, m, self.window)
            obs = padded_features(self.inner.observe(scene, impact), m, first, self.window,
                                  self.inner.feature_layout)
            tendency = float(self.inner.decide(obs))
        if not np.isfinite(tendency):  # a broken network output: keep the own lane
            return lane_tendency(scene.ego_lane, m)
        return road_tendency(tendency, first, self.window, m)
