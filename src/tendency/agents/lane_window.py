"""A tendency trained on a road of few lanes, driving a road of more: it sees a window of lanes around the ego.

The learned tendency network reads two entries per lane (``D_j``, ``L_j``, and the optional per-lane extras),
so a network trained on the 3-lane highway takes exactly 3 lanes. On a wider road (the NGSIM US-101 windows
have 5-6 lanes) :class:`LaneWindowTendency` shows it the ``window`` lanes centred on the ego's lane -- its own
lane, the one to its left and the one to its right -- shifted inward at the road's edges (in the rightmost
lane the window is lanes 0-2). The network's tendency is a lane coordinate within that window; it is
translated to the same lane coordinate on the whole road, so the planner, the lane commitment and the
interaction model keep working on every lane. The network can therefore choose at most one lane to either
side per decision, as it did when it was trained: relative lanes, own / left / right.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from tendency.perception.scene import LaneMap, Scene
from tendency.planning.weights import lane_coordinate, lane_tendency


def window_start(ego_lane: int, n_lanes: int, window: int) -> int:
    """The lowest lane of the ``window`` lanes centred on ``ego_lane``, kept inside ``0..n_lanes - 1``."""
    return int(np.clip(ego_lane - window // 2, 0, max(n_lanes - window, 0)))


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
        if m <= self.window:
            return self.inner(scene, impact, lane_targets)
        first = window_start(scene.ego_lane, m, self.window)
        sub = window_scene(scene, first, self.window)
        sub_impact = self._planner.select(sub)
        tendency = float(self.inner(sub, sub_impact, None))
        if not np.isfinite(tendency):  # a broken network output: keep the own lane
            return lane_tendency(scene.ego_lane, m)
        coordinate = first + lane_coordinate(tendency, self.window)  # the same lane coordinate on the whole road
        return 2.0 * coordinate / (m - 1) - 1.0
