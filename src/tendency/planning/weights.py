"""Tendency -> lane weights (paper Eq. 19 and Remark 1).

The tendency ``eps`` in [-1, 1] maps to a continuous lane coordinate ``c = (eps + 1) / 2 * (m - 1)``
(-1 = rightmost lane, 0 = middle, +1 = leftmost); lane ``j`` gets the normalised Gaussian weight
``exp(-(c - j)^2 / (2 sigma^2))``. One knob slides smoothly between "keep right", "keep this lane" and
"go left".
"""
from __future__ import annotations

import numpy as np

from tendency.prediction.lane_choice import most_open_lane

GREEDY_MARGIN_M = 2.0  # [m] the greedy rule's margin: a neighbour must promise this much more progress


def lane_coordinate(tendency: float, n_lanes: int) -> float:
    return (float(np.clip(tendency, -1.0, 1.0)) + 1.0) / 2.0 * (n_lanes - 1)


def lane_tendency(lane: int, n_lanes: int) -> float:
    """The tendency whose lane coordinate is ``lane`` (inverse of :func:`lane_coordinate`); 0 on one lane."""
    return 0.0 if n_lanes < 2 else 2.0 * lane / (n_lanes - 1) - 1.0


def most_open_tendency(progress: np.ndarray, ego_lane: int, margin_m: float = GREEDY_MARGIN_M) -> float:
    """The greedy rule: the tendency toward the interaction model's most open lane
    (:func:`~tendency.prediction.lane_choice.most_open_lane` of the per-lane ``progress``)."""
    progress = np.asarray(progress, dtype=float)
    return lane_tendency(most_open_lane(progress, ego_lane, margin_m), progress.shape[0])


def tendency_lane_weights(tendency: float, n_lanes: int, sigma: float = 0.3) -> np.ndarray:
    """Normalised lane weights (sum 1), lane 0 = rightmost."""
    c = lane_coordinate(tendency, n_lanes)
    w = np.exp(-((c - np.arange(n_lanes)) ** 2) / (2.0 * sigma**2))
    return w / w.sum()


def committed_lane(tendency: float, n_lanes: int, current: int, hysteresis: float) -> int:
    """The lane a tendency commits the ego to, with hysteresis against ``current`` (the committed lane so far).

    The lane coordinate ``c(eps)`` must pass the half-way point between lanes by ``hysteresis`` [lanes] before
    the commitment moves to the nearest lane. Without it (``hysteresis = 0`` and the continuous weights of
    :func:`tendency_lane_weights`) a tendency near a half-way point splits the terminal weight between two lanes
    and the weighted terminal cost parks the car on the lane line between them (docs/design.md).
    """
    c = lane_coordinate(tendency, n_lanes)
    if abs(c - current) <= 0.5 + hysteresis:
        return int(current)
    return int(np.clip(np.round(c), 0, n_lanes - 1))
