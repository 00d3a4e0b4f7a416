"""A small top-down RGB drawing of a scene, in numpy only (no display, no pygame, no matplotlib).

The view follows the ego: ``[-40, +120]`` m along ``s``, the whole road across, left lane at the top.
"""
from __future__ import annotations

import numpy as np

from tendency.perception.scene import Scene
from tendency.collision import box_corners
from tendency.scenarios.config import ScenarioConfig

PIXELS_PER_M = 5.0
VIEW_BEHIND_M, VIEW_AHEAD_M = 40.0, 120.0
MARGIN_M = 2.0

_GRASS = (90, 140, 80)
_ASPHALT = (100, 100, 100)
_MARKING = (235, 235, 235)
_EGO = (50, 200, 60)
_TRAFFIC = (60, 120, 220)
_OBSTACLE = (200, 70, 60)


def render_top_down(scene: Scene, config: ScenarioConfig, static: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 image of the road around the ego; ``static`` marks obstacle rows of the traffic."""
    lanes = scene.lane_map
    s0 = scene.ego[0] - VIEW_BEHIND_M
    d_top = lanes.left_edge + MARGIN_M
    width = int(round((VIEW_BEHIND_M + VIEW_AHEAD_M) * PIXELS_PER_M))
    height = int(round((lanes.left_edge - lanes.right_edge + 2 * MARGIN_M) * PIXELS_PER_M))
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = _GRASS

    def row(d: float) -> int:
        return int(round((d_top - d) * PIXELS_PER_M))

    img[row(lanes.left_edge):row(lanes.right_edge)] = _ASPHALT
    cols = np.arange(width)
    dashes = ((s0 + cols / PIXELS_PER_M) % 12.0) < 6.0
    for j in range(lanes.n_lanes + 1):
        r = min(row(float(lanes.boundaries[j])), height - 1)
        img[r, dashes if 0 < j < lanes.n_lanes else slice(None)] = _MARKING

    # Pixel centres in (s, d) for the box fill.
    ss = s0 + (cols + 0.5) / PIXELS_PER_M
    dd = d_top - (np.arange(height) + 0.5) / PIXELS_PER_M
    geo = config.vehicle
    boxes = [(scene.traffic[i], _OBSTACLE if static[i] else _TRAFFIC) for i in range(scene.traffic.shape[0])]
    boxes.append((scene.ego, _EGO))
    for state, colour in boxes:
        if not (s0 - geo.length < state[0] < s0 + VIEW_BEHIND_M + VIEW_AHEAD_M + geo.length):
            continue
        corners = box_corners(state[:2], state[2], geo.length, geo.width)
        c_lo, c_hi = np.searchsorted(ss, [corners[:, 0].min(), corners[:, 0].max()])
        r_lo, r_hi = np.searchsorted(-dd, [-corners[:, 1].max(), -corners[:, 1].min()])
        if c_lo >= c_hi or r_lo >= r_hi:
            continue
        ps, pd = np.meshgrid(ss[c_lo:c_hi], dd[r_lo:r_hi])
        rel_s, rel_d = ps - state[0], pd - state[1]
        c, s = np.cos(state[2]), np.sin(state[2])
        inside = (np.abs(c * rel_s + s * rel_d) <= geo.length / 2) & (np.abs(-s * rel_s + c * rel_d) <= geo.width / 2)
        img[r_lo:r_hi, c_lo:c_hi][inside] = colour
    return img
