"""Potential-impact vehicle selection ``Theta(s^f, H_D)`` (paper Eq. 12).

In each of the ``m`` lanes, the nearest traffic vehicle ahead of the ego's projection and the nearest
behind it: at most ``2m`` vehicles. A vehicle belongs to every lane its box overlaps laterally, so a car
halfway through a lane change counts in both lanes it straddles (the paper's per-lane rule would miss it
in one of them).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tendency.perception.scene import D, S, STATE_DIM, Scene


class ImpactSet(NamedTuple):
    """The selected vehicles, indexed by lane (0 = rightmost). Index -1 = no vehicle in range."""

    front_index: np.ndarray  # (m,) index into scene.traffic of each lane's nearest vehicle ahead
    rear_index: np.ndarray  # (m,) index of each lane's nearest vehicle behind
    front_states: np.ndarray  # (m, 4) their states (zeros where absent)
    rear_states: np.ndarray  # (m, 4)

    @property
    def unique_indices(self) -> np.ndarray:
        """Indices of the distinct selected vehicles (a straddling car may be selected twice)."""
        idx = np.concatenate([self.front_index, self.rear_index])
        return np.unique(idx[idx >= 0])


def lane_membership(scene: Scene, vehicle_width: float = 2.0) -> np.ndarray:
    """(n, m) whether each traffic vehicle belongs to each lane: its box overlaps the lane laterally. The box's
    own width (a truck is wider; ``vehicle_width`` for a scene without sizes), slightly padded; heading ignored
    (a 0.1 rad heading adds < 0.3 m)."""
    lanes = scene.lane_map
    half = scene.traffic_sizes(0.0, vehicle_width)[:, 1, None] / 2.0 + 0.05
    lane_lo = lanes.boundaries[:-1]
    d = scene.traffic[:, D, None]
    return (d + half > lane_lo) & (d - half < lane_lo + lanes.widths)


def select_potential_impact(
    scene: Scene,
    *,
    vehicle_width: float = 2.0,
    ahead_range: float = 200.0,
    behind_range: float = 100.0,
) -> ImpactSet:
    """Nearest vehicle ahead and behind the ego in every lane, within the sensing range [m].

    ``vehicle_width`` [m] is the traffic's width where the scene has no per-vehicle sizes."""
    lanes = scene.lane_map
    m = lanes.n_lanes
    traffic = scene.traffic
    front_index = np.full(m, -1, dtype=int)
    rear_index = np.full(m, -1, dtype=int)
    if len(traffic):
        ds = traffic[:, S] - scene.ego[S]
        in_lane = lane_membership(scene, vehicle_width)
        ahead = (ds > 0) & (ds <= ahead_range)
        behind = (ds <= 0) & (ds >= -behind_range)
        for j in range(m):
            cand = np.flatnonzero(in_lane[:, j] & ahead)
            if cand.size:
                front_index[j] = cand[np.argmin(ds[cand])]
            cand = np.flatnonzero(in_lane[:, j] & behind)
            if cand.size:
                rear_index[j] = cand[np.argmax(ds[cand])]

    def states(index: np.ndarray) -> np.ndarray:
        out = np.zeros((m, STATE_DIM))
        ok = index >= 0
        out[ok] = traffic[index[ok]]
        return out

    return ImpactSet(front_index, rear_index, states(front_index), states(rear_index))
