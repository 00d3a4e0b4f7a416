"""Tendency -> lane weights (paper Eq. 19 and Remark 1).

The tendency ``eps`` in [-1, 1] maps to a continuous lane coordinate ``c = (eps + 1) / 2 * (m - 1)``
(-1 = rightmost lane, 0 = middle, +1 = leftmost); lane ``j`` gets the normalised Gaussian weight
``exp(-(c - j)^2 / (2 sigma^2))``. One knob slides smoothly between "keep right", "keep this lane" and
"go left".
"""
from __future__ import annotations

import numpy as np


def lane_coordinate(tendency: float, n_lanes: int) -> float:
    return (float(np.clip(tendency, -1.0, 1.0)) + 1.0) / 2.0 * (n_lanes - 1)


def lane_tendency(lane: int, n_lanes: int) -> float:
    """The tendency whose lane coordinate is ``lane`` (inverse of :func:`lane_coordinate`); 0 on one lane."""
    return 0.0 if n_lanes < 2 else 2.0 * lane / (n_lanes - 1) - 1.0


def tendency_lane_weights(tendency: float, n_lanes: int, sigma: float = 0.3) -> np.ndarray:
    """Normalised lane weights (sum 1), lane 0 = rightmost."""
    c = lane_coordinate(tendency, n_lanes)
    w = np.exp(-((c - np.arange(n_lanes)) ** 2) / (2.0 * sigma**2))
    return w / w.sum()
