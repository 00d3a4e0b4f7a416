"""Potential-impact vehicle selection Theta."""
from __future__ import annotations

import numpy as np
from conftest import make_scene

from tendency.perception.scene import LaneMap
from tendency.perception.selection import select_potential_impact


def test_select__nearest_ahead_and_behind_per_lane():
    traffic = [[30, 0, 0, 8], [15, 0, 0, 8], [-10, 0, 0, 8], [-30, 0, 0, 8],  # right lane
               [12, 3.5, 0, 8], [-8, 3.5, 0, 8],  # ego lane
               [50, 7, 0, 8]]  # left lane, only ahead
    imp = select_potential_impact(make_scene([0, 3.5, 0, 10], traffic))
    assert list(imp.front_index) == [1, 4, 6]
    assert list(imp.rear_index) == [2, 5, -1]
    np.testing.assert_allclose(imp.front_states[2], traffic[6])
    np.testing.assert_allclose(imp.rear_states[2], 0.0)


def test_select__straddling_vehicle_counts_in_both_lanes():
    # halfway between lanes 1 and 2 (d = 5.25): must be seen as the front car of both
    imp = select_potential_impact(make_scene([0, 3.5, 0, 10], [[20, 5.25, 0.05, 9], [40, 7.0, 0, 9]]))
    assert imp.front_index[1] == 0 and imp.front_index[2] == 0
    assert list(imp.unique_indices) == [0]


def test_select__empty_road_and_range():
    imp = select_potential_impact(make_scene([0, 0, 0, 10]))
    assert (imp.front_index == -1).all() and (imp.rear_index == -1).all()
    imp = select_potential_impact(make_scene([0, 0, 0, 10], [[500, 0, 0, 8]]), ahead_range=200)
    assert imp.front_index[0] == -1


def test_lane_map__centres_and_lane_of():
    lm = LaneMap()
    np.testing.assert_allclose(lm.centres, [0, 3.5, 7])
    assert lm.left_edge == 8.75
    assert lm.lane_of(0.0) == 0 and lm.lane_of(1.8) == 1 and lm.lane_of(8.0) == 2 and lm.lane_of(-5) == 0
