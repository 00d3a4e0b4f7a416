"""The highway-env adapter: its speed-ups keep highway-env's behaviour exactly; frames; spawning."""
from __future__ import annotations

import types

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork

from tendency.scenarios import ScenarioConfig, make_scenario
from tendency.scenarios.placement import FixedVehicle, safe_gap, spawn_traffic


def _with_stock_highway_env(env):
    """Swap the adapter's fast Road/RoadNetwork methods back to highway-env's own, after reset."""
    road = env.unwrapped._sim.road
    road.act = types.MethodType(Road.act, road)
    road.step = types.MethodType(Road.step, road)
    road.neighbour_vehicles = types.MethodType(Road.neighbour_vehicles, road)
    road.network.get_closest_lane_index = types.MethodType(RoadNetwork.get_closest_lane_index, road.network)


@pytest.mark.parametrize("name", ["dense-highway", "cut-in"])
def test_fast_road__reproduces_stock_highway_env_trajectories_exactly(name):
    actions = np.column_stack([np.linspace(8, 13, 120), 0.01 * np.sin(np.arange(120) / 9.0)]).astype(np.float32)
    fast, stock = make_scenario(name), make_scenario(name)
    fast.reset(seed=5)
    stock.reset(seed=5)
    _with_stock_highway_env(stock)
    for a in actions:
        o_fast, *_ = fast.step(a)
        o_stock, *_ = stock.step(a)
        np.testing.assert_array_equal(o_fast, o_stock)
    np.testing.assert_array_equal(fast.unwrapped.scene.traffic, stock.unwrapped.scene.traffic)


def test_fast_road__neighbours_and_closest_lane_match_highway_env_in_random_states():
    env = make_scenario("dense-highway")
    env.reset(seed=1)
    for _ in range(40):  # let lane changes start so vehicles sit between lanes
        env.step(np.array([10.0, 0.0], dtype=np.float32))
    road = env.unwrapped._sim.road
    for v in road.vehicles:
        assert road.network.get_closest_lane_index(v.position, v.heading) == \
            RoadNetwork.get_closest_lane_index(road.network, v.position, v.heading)
        for lane_index in road.network.all_side_lanes(v.lane_index):
            assert road.neighbour_vehicles(v, lane_index) == Road.neighbour_vehicles(road, v, lane_index)


def test_frames__frenet_d_is_minus_highway_env_y_and_heading_is_negated():
    env = make_scenario("static-obstacles", obstacle_rows=())
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([8.0, 0.05], dtype=np.float32))  # steer left: d and heading grow
    ego_he = env.unwrapped._sim.ego
    s, d, heading, _ = env.unwrapped.scene.ego
    assert d > 3.5 and heading > 0
    assert (s, d, heading) == pytest.approx((ego_he.position[0], -ego_he.position[1], -ego_he.heading))
    assert env.unwrapped.scene.ego_lane == ego_he.lane_index[2]  # our lane j is highway-env's lane index j


def test_spawn__every_gap_is_idm_safe_and_deterministic():
    config = ScenarioConfig()
    fixed = [FixedVehicle(1, 0.0, 8.0, config.ego_free_gap_m)]
    a = spawn_traffic(np.random.default_rng(3), config, fixed)
    b = spawn_traffic(np.random.default_rng(3), config, fixed)
    assert a == b and len(a) >= 17
    for lane in range(3):
        cars = sorted([(v.s, v.speed) for v in a if v.lane == lane] + ([(0.0, 8.0)] if lane == 1 else []))
        for (s_f, v_f), (s_l, v_l) in zip(cars[:-1], cars[1:]):
            assert s_l - s_f >= safe_gap(config, v_f, v_l) - 1e-9


def test_sim_frequency_20__two_substeps_and_same_time():
    env = make_scenario("dense-highway", sim_frequency=20, duration_s=1.0)
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, trunc, info = env.step(np.array([10.0, 0.0], dtype=np.float32))
    assert trunc and info["time"] == pytest.approx(1.0) and info["ego_speed"] == pytest.approx(10.0)
