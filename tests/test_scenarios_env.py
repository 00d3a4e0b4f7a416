"""DrivingEnv behaviour: API conformance, determinism, spawning, episode ends, control, scenarios."""
from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tendency.geometry import VehicleGeometry
from conftest import load_script
from tendency.perception.scene import Scene
from tendency.scenarios import SCENARIOS, make_scenario
from tendency.collision import boxes_overlap
from tendency.scenarios.control import (
    acceleration_for_speed,
    bicycle_steering_for_plant,
    plant_steering_for_bicycle,
)
from tendency.scenarios.highway import StaticObstacle, TrafficVehicle

lane_following_speed = load_script("benchmarks/scenario_benchmark.py").lane_following_speed

GEO = VehicleGeometry()


def _run(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, _, term, trunc, _ = env.step(a)
        out.append(obs)
        if term or trunc:
            break
    return np.array(out)


def weave_action(env, v_cruise: float = 8.0, stop_gap: float = 15.0) -> np.ndarray:
    """Scripted driver for static obstacles: head for a free lane of the next row; stop before a full block."""
    scene, static = env.scene, env.traffic_static
    lanes, ego = scene.lane_map, scene.ego
    obstacles = scene.traffic[static]
    ahead = obstacles[obstacles[:, 0] > ego[0] - 2.0]
    v, target = v_cruise, scene.ego_lane
    if len(ahead):
        row_s = ahead[:, 0].min()
        row = ahead[np.abs(ahead[:, 0] - row_s) < 1.0]
        closed = set(np.atleast_1d(lanes.lane_of(row[:, 1])).tolist())
        free = [j for j in range(lanes.n_lanes) if j not in closed]
        if free:
            target = min(free, key=lambda j: abs(j - scene.ego_lane))
        else:
            v = float(np.clip(0.5 * (row_s - ego[0] - GEO.length - stop_gap), 0.0, v_cruise))
    delta = float(np.clip(0.04 * (lanes.centres[target] - ego[1]) - 0.5 * ego[2], -0.2, 0.2))
    return np.array([v, delta], dtype=np.float32)


# --- API ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "variant"), [(n, v) for n, s in SCENARIOS.items() for v in s.variants
                                               if not {"replay", "interactive"} & set(s.simulators)])
# replays: test_scenarios_replay; the interactive benchmark: test_scenarios_interactive
def test_check_env__every_registered_id_and_variant(name, variant):
    env = gymnasium.make(SCENARIOS[name].env_id, variant=variant, duration_s=2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the action box is in physical units on purpose
        check_env(env.unwrapped)


def test_observation__layout_bounds_and_scene():
    env = make_scenario("dense-highway", max_observed=8)
    obs, info = env.reset(seed=3)
    scene = env.unwrapped.scene
    assert isinstance(scene, Scene) and obs.shape == (9, 5) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[0], np.r_[1.0, scene.ego], rtol=1e-6)
    assert scene.traffic.shape == (len(scene.traffic_ids), 4) and len(scene.traffic) > 8
    dist = np.hypot(*(obs[1:, 1:3] - obs[0, 1:3]).T)
    assert np.all(obs[1:, 0] == 1.0) and np.all(np.diff(dist) >= -1e-4)  # nearest first
    all_dist = np.hypot(*(scene.traffic[:, :2] - scene.ego[:2]).T)
    assert dist.max() <= np.sort(all_dist)[7] + 1e-3
    assert env.observation_space.contains(obs)
    assert set(info) >= {"time", "collided", "off_road", "route_end", "standstill", "completed", "min_gap_m",
                         "ego_speed", "ego_lane"}
    few = make_scenario("static-obstacles")  # 4 obstacles: padded zero rows
    obs, _ = few.reset(seed=0)
    assert obs[1:5, 0].tolist() == [1, 1, 1, 1] and not obs[5:].any()


def test_render__rgb_array_without_display():
    env = make_scenario("cut-in", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert make_scenario("cut-in").render() is None


# --- determinism ----------------------------------------------------------------------------------
def test_determinism__same_seed_and_actions_give_identical_observations():
    rng = np.random.default_rng(7)
    actions = np.column_stack([rng.uniform(6, 12, 150), rng.uniform(-0.02, 0.02, 150)]).astype(np.float32)
    env_a, env_b = make_scenario("dense-highway"), make_scenario("dense-highway")
    first = _run(env_a, actions, seed=11)
    np.testing.assert_array_equal(first, _run(env_b, actions, seed=11))
    np.testing.assert_array_equal(first, _run(env_a, actions, seed=11))  # and after a reset of the same env
    other = _run(env_a, actions, seed=12)
    assert not np.array_equal(first[0], other[0])


# --- spawning -------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reset__dense_traffic_in_window_with_desired_speeds_and_safe_gaps(seed):
    env = make_scenario("dense-highway", "congested")  # 20 vehicles asked for (`paper`: 16)
    env.reset(seed=seed)
    scene, sim, c = env.unwrapped.scene, env.unwrapped._sim, env.unwrapped.config
    lane_map = scene.lane_map
    assert (lane_map.lane_width, lane_map.right_edge, lane_map.n_lanes) == (3.5, -1.75, 3)
    np.testing.assert_allclose(lane_map.centres, [0.0, 3.5, 7.0])
    for j, lane in enumerate(sim.road.network.graph["start"]["end"]):
        assert lane.width == 3.5 and -lane.start[1] == pytest.approx(lane_map.centres[j])
    np.testing.assert_allclose(scene.ego, [0.0, 3.5, 0.0, c.ego_initial_speed])
    traffic = scene.traffic
    assert 17 <= len(traffic) <= 20
    rel = traffic[:, 0] - scene.ego[0]
    assert np.all((rel >= -40.0) & (rel <= 180.0))
    assert np.sum(rel < 0) >= 1  # a few behind
    desired = np.array([v.target_speed for v in sim.traffic if isinstance(v, TrafficVehicle)])
    assert np.all((desired >= 6.0) & (desired <= 12.0))
    np.testing.assert_allclose(traffic[:, 3], desired)  # initial speed = desired speed
    assert set(np.round(traffic[:, 1], 6)) <= set(lane_map.centres)  # on lane centres, all lanes used
    assert len(set(np.round(traffic[:, 1], 6))) == 3
    everyone = np.vstack([scene.ego, traffic])
    for j in lane_map.centres:
        s = np.sort(everyone[np.isclose(everyone[:, 1], j), 0])
        assert np.all(np.diff(s) - GEO.length >= 5.0)  # at least IDM's 5 m jam gap, bumper to bumper
    ahead_in_lane = rel[np.isclose(traffic[:, 1], scene.ego[1]) & (rel > 0)]
    assert ahead_in_lane.min() - GEO.length >= c.ego_free_gap_m
    assert len(np.unique(scene.traffic_ids)) == len(traffic)


# --- episode ends ---------------------------------------------------------------------------------
def test_collision__full_speed_into_stationary_obstacle_terminates():
    env = make_scenario("static-obstacles")
    env.reset(seed=0)
    for _ in range(200):
        _, _, term, trunc, info = env.step(np.array([20.0, 0.0], dtype=np.float32))
        if term or trunc:
            break
    assert term and info["collided"] and not info["completed"] and info["min_gap_m"] == 0.0
    scene = env.unwrapped.scene
    assert 50.0 < scene.ego[0] < 60.0  # the obstacle in the ego's lane is at s = 60 +- 2
    assert boxes_overlap(scene.ego[:3], scene.traffic[:, :3], GEO.length, GEO.width).any()


def test_road_departure__steering_off_the_left_edge_terminates():
    env = make_scenario("static-obstacles", obstacle_rows=())
    env.reset(seed=0)
    for _ in range(100):
        _, _, term, _, info = env.step(np.array([8.0, 0.1], dtype=np.float32))
        if term:
            break
    scene = env.unwrapped.scene
    assert term and info["off_road"] and not info["collided"] and not info["completed"]
    assert scene.ego[1] + GEO.width / 2 > scene.lane_map.left_edge - GEO.length / 2  # near the edge


def test_truncation__time_limit_counts_as_completed():
    env = make_scenario("static-obstacles", obstacle_rows=(), duration_s=1.0)
    env.reset(seed=0)
    for k in range(10):
        _, _, term, trunc, info = env.step(np.array([8.0, 0.0], dtype=np.float32))
        assert not term and trunc == (k == 9) and info["completed"] == (k == 9)
    assert info["time"] == pytest.approx(1.0)


def test_static_obstacles__layout_is_passable_and_scripted_weave_reaches_route_end():
    env = make_scenario("static-obstacles")
    for seed in range(3):
        env.reset(seed=seed)
        obstacles = env.unwrapped.scene.traffic
        rows = np.unique(np.round(obstacles[:, 0], 6))
        assert np.all(np.diff(rows) >= 40.0)
        for s in rows:
            assert len(obstacles[np.isclose(obstacles[:, 0], s)]) < 3  # a lane stays free
        assert np.all(obstacles[:, 3] == 0.0)
    env.reset(seed=0)
    obstacles = env.unwrapped.scene.traffic.copy()
    for _ in range(800):
        _, _, term, trunc, info = env.step(weave_action(env.unwrapped))
        if term or trunc:
            break
    assert info["route_end"] and info["completed"] and not info["collided"]
    np.testing.assert_array_equal(env.unwrapped.scene.traffic, obstacles)  # obstacles never moved


def test_static_obstacles_blocked__safe_standstill_before_the_block_completes():
    env = make_scenario("static-obstacles", "blocked")
    env.reset(seed=0)
    obstacles = env.unwrapped.scene.traffic
    block_s = obstacles[:, 0].max()
    assert len(obstacles[np.isclose(obstacles[:, 0], block_s)]) == 3  # all lanes closed
    stopped_since = None
    for _ in range(800):
        obs, _, term, trunc, info = env.step(weave_action(env.unwrapped))
        if info["ego_speed"] < 0.1 and stopped_since is None:
            stopped_since = info["time"]
        if term or trunc:
            break
    assert term and info["standstill"] and info["completed"] and not info["collided"]
    assert info["time"] - stopped_since >= 2.0 - 1e-6
    assert env.unwrapped.scene.ego[0] < block_s - GEO.length


def test_standstill__does_not_end_an_episode_on_an_open_road():
    env = make_scenario("static-obstacles", obstacle_rows=(), duration_s=5.0)
    env.reset(seed=0)
    for _ in range(50):
        _, _, term, trunc, info = env.step(np.array([0.0, 0.0], dtype=np.float32))
        assert not term and not info["standstill"]
    assert trunc


# --- control --------------------------------------------------------------------------------------
def test_control_conversion__plant_yaw_rate_equals_kinematic_bicycle():
    delta_f = np.linspace(-0.5, 0.5, 21)
    delta_p = plant_steering_for_bicycle(delta_f, GEO.wheelbase, 5.0)
    beta = np.arctan(0.5 * np.tan(delta_p))
    np.testing.assert_allclose(np.sin(beta) / 2.5, np.tan(delta_f) / GEO.wheelbase, atol=1e-12)
    np.testing.assert_allclose(bicycle_steering_for_plant(delta_p, GEO.wheelbase, 5.0), delta_f, atol=1e-12)
    assert acceleration_for_speed(0.0, 8.0, 0.1, 3.0, 6.0) == -6.0
    assert acceleration_for_speed(8.2, 8.0, 0.1, 3.0, 6.0) == pytest.approx(2.0)


@pytest.mark.parametrize("delta_f", [0.01, -0.03, 0.08])
def test_control__constant_command_tracks_kinematic_yaw_rate_and_speed(delta_f):
    env = make_scenario("static-obstacles", obstacle_rows=(), route_length=2000.0, sim_frequency=20)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([10.0, 0.0], dtype=np.float32))
    assert env.unwrapped.scene.ego[3] == pytest.approx(10.0)
    heading_0 = env.unwrapped.scene.ego[2]
    for _ in range(10):
        env.step(np.array([10.0, delta_f], dtype=np.float32))
    yaw_rate = (env.unwrapped.scene.ego[2] - heading_0) / 1.0
    assert yaw_rate == pytest.approx(10.0 * np.tan(delta_f) / GEO.wheelbase, rel=0.02)
    _, _, _, _, info = env.step(np.array([0.0, 0.0], dtype=np.float32))  # braking is limited to 6 m/s^2
    assert info["ego_speed"] == pytest.approx(10.0 - 0.6)
    np.testing.assert_allclose(env.unwrapped.scene.ego_control, [0.0, 0.0])


# --- traffic --------------------------------------------------------------------------------------
def test_cut_in__scripted_vehicle_moves_into_the_ego_lane_after_5_6_s():
    env = make_scenario("cut-in", duration_s=12.0)
    env.reset(seed=0)
    scene = env.unwrapped.scene
    cut = int(np.flatnonzero(np.isclose(scene.traffic[:, 1], 7.0) & (scene.traffic[:, 0] > 0))[0])
    bumper_gap = scene.traffic[cut, 0] - scene.ego[0] - GEO.length
    assert 8.0 <= bumper_gap <= 12.0 and scene.traffic[cut, 3] == pytest.approx(scene.ego[3])
    v, trace = 8.0, []
    for _ in range(100):
        v = max(v - 0.1, 5.0)  # brake gently (1 m/s^2)
        _, _, term, _, info = env.step(np.array([v, 0.0], dtype=np.float32))
        trace.append((info["time"], env.unwrapped.scene.traffic[cut, 1]))
        assert not info["collided"]
    t, d = np.array(trace).T
    assert np.all(np.abs(d[t <= 5.6 + 1e-9] - 7.0) < 0.05)  # keeps its lane until the event
    assert d[np.isclose(t, 6.6)][0] < 5.25  # across the lane line within a second
    assert np.all(np.abs(d[t >= 8.0] - 3.5) < 0.3)  # settled in the ego's lane ~2 s later


def test_traffic__mobil_changes_lanes_both_ways():
    env = make_scenario("dense-highway", end_on_collision=False)
    env.reset(seed=0)
    lane_of = env.unwrapped.scene.lane_map.lane_of
    prev = lane_of(env.unwrapped.scene.traffic[:, 1])
    moves = set()
    for _ in range(300):
        env.step(np.array([10.0, 0.0], dtype=np.float32))
        now = lane_of(env.unwrapped.scene.traffic[:, 1])
        moves |= set(np.sign(now - prev)[now != prev].tolist())
        prev = now
    assert moves == {-1, 1}


def test_recycling__keeps_traffic_ahead_dense_for_80_s_with_constant_speed_ego():
    # end_on_collision=False: a constant-speed ego would soon hit slower traffic; here it drives through.
    env = make_scenario("dense-highway", "congested", end_on_collision=False)
    env.reset(seed=0)
    ids = env.unwrapped.scene.traffic_ids.copy()

    def ahead() -> int:
        scene = env.unwrapped.scene
        rel = scene.traffic[:, 0] - scene.ego[0]
        return int(np.sum((rel >= 0.0) & (rel <= 180.0)))

    start, counts = ahead(), []
    for _ in range(800):
        _, _, term, trunc, info = env.step(np.array([12.0, 0.0], dtype=np.float32))
        counts.append(ahead())
    assert trunc and not term and info["time"] == pytest.approx(80.0)
    counts = np.array(counts)
    assert env.unwrapped.scene.ego[0] == pytest.approx(12.0 * 80.0, abs=5.0)  # (accelerates from 8 m/s)
    assert counts.min() >= 0.6 * start and abs(counts[400:].mean() - start) <= 0.25 * start
    np.testing.assert_array_equal(env.unwrapped.scene.traffic_ids, ids)  # ids stable through recycling
    assert info["traffic_crashes"] == 0


def test_paper_variant__finite_flow_is_deterministic_and_never_respawned_ahead():
    """`paper`: traffic spawned within 180 m ahead (40 m behind), never moved; same seed, same traffic."""
    runs = []
    for _ in range(2):
        env = make_scenario("dense-highway", "paper", end_on_collision=False)
        env.reset(seed=3)
        scene = env.unwrapped.scene
        rel = scene.traffic[:, 0] - scene.ego[0]
        assert scene.traffic.shape[0] > 0 and rel.max() <= 180.0 and rel.min() >= -40.0
        s_prev, jumps, track = scene.traffic[:, 0].copy(), 0, []
        for _ in range(300):
            env.step(np.array([14.0, 0.0], dtype=np.float32))
            s_now = env.unwrapped.scene.traffic[:, 0]
            jumps += int(np.sum(np.abs(s_now - s_prev) > 3.0))  # a re-spawn moves a car tens of metres at once
            s_prev = s_now.copy()
            track.append(s_now.copy())
        assert jumps == 0
        runs.append(np.array(track))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_dense_highway__default_variant_is_paper():
    assert make_scenario("dense-highway").config.variant == "paper"
    assert make_scenario("dense-highway", "congested").config.recycle is True


@pytest.mark.slow
def test_traffic__no_traffic_crashes_in_20_dense_episodes():
    env = make_scenario("dense-highway", end_on_collision=False)
    crashes = 0
    for seed in range(20):
        env.reset(seed=seed)
        for _ in range(800):
            _, _, term, trunc, info = env.step(np.array([12.0, 0.0], dtype=np.float32))
            if term or trunc:
                break
        crashes += info["traffic_crashes"]
    assert crashes == 0


def test_obstacles__are_highway_env_obstacles_seen_by_traffic():
    env = make_scenario("static-obstacles")
    env.reset(seed=0)
    sim = env.unwrapped._sim
    assert all(isinstance(o, StaticObstacle) for o in sim.road.objects) and env.unwrapped.traffic_static.all()


def test_cut_in__shadows_an_accelerating_ego_and_stays_avoidable():
    env = make_scenario("cut-in", duration_s=10.0)
    for seed in range(3):
        env.reset(seed=seed)
        gaps = []
        for _ in range(100):
            v = lane_following_speed(env.unwrapped.scene, 15.0)  # speeds up, brakes for its lane's leader
            _, _, term, _, info = env.step(np.array([v, 0.0], dtype=np.float32))
            scene = env.unwrapped.scene
            gaps.append(scene.traffic[0, 0] - scene.ego[0] - GEO.length)
            assert not info["collided"]
        assert 5.0 <= gaps[54] <= 12.0  # still just ahead when it cuts in at 5.6 s
        assert abs(env.unwrapped.scene.traffic[0, 1] - 3.5) < 0.3  # and it did cut in


@pytest.mark.parametrize("gap_m", [3.0, 10.0])
def test_cut_in__cuts_in_at_the_drawn_gap_however_late(gap_m):
    # The shadowing must hold the gap it was given (the stress families draw it): a late cut-in, beside an ego
    # that follows its lane's traffic, still starts from that bumper gap at the ego's speed (within the lag of its
    # speed loop while the ego speeds up at 3 m/s²).
    env = make_scenario("cut-in", cut_in_gap_m=gap_m, cut_in_time_s=12.0, duration_s=14.0)
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(119):
            v = lane_following_speed(env.unwrapped.scene, 15.0)
            env.step(np.array([v, 0.0], dtype=np.float32))
        scene = env.unwrapped.scene
        assert abs(scene.traffic[0, 1] - scene.ego[1]) > 3.0  # not cut in yet
        assert scene.traffic[0, 0] - scene.ego[0] - GEO.length == pytest.approx(gap_m, abs=1.0)
        assert scene.traffic[0, 3] == pytest.approx(scene.ego[3], abs=0.6)


def test_cut_in__starts_only_from_the_drawn_gap_at_about_the_ego_speed():
    from tendency.scenarios import cut_in
    from tendency.scenarios.config import ScenarioConfig

    c = ScenarioConfig(cut_in_gap_m=5.0)
    assert cut_in.in_position(4.6, 10.0, 10.5, c)
    assert not cut_in.in_position(4.0, 10.0, 10.0, c)  # closer than drawn
    assert not cut_in.in_position(6.0, 8.0, 10.0, c)  # held back: the ego closes in at 2 m/s
    env = make_scenario("cut-in", cut_in_gap_m=5.0, cut_in_time_s=4.0, duration_s=10.0)
    started = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(100):
            v = lane_following_speed(env.unwrapped.scene, 15.0)
            env.step(np.array([v, 0.0], dtype=np.float32))
        event = env.unwrapped._sim.cut_in_event()
        if event is not None:
            started += 1
            assert event["time_s"] >= 4.0 and event["gap_m"] >= 4.5 and event["closing_speed_mps"] <= 1.0
    assert started >= 2


def test_cut_in__waits_while_the_target_lane_is_occupied_alongside():
    # Shadowing at a 0 m gap keeps it alongside the ego's front bumper: it must not merge into the ego.
    env = make_scenario("cut-in", n_traffic=0, cut_in_gap_m=0.0, duration_s=12.0)
    env.reset(seed=0)
    d = []
    for k in range(120):
        v = 8.0 if k < 70 else 4.0  # the ego drops back from t = 7 s
        _, _, _, _, info = env.step(np.array([v, 0.0], dtype=np.float32))
        d.append(env.unwrapped.scene.traffic[0, 1])
        assert not info["collided"]
    assert np.all(np.abs(np.array(d[:70]) - 7.0) < 0.05) and abs(d[-1] - 3.5) < 0.3


@pytest.mark.parametrize("other,lane_held_s,at_fault", [
    ([96.0, 3.5, 0.0, 12.0], 5.0, False),  # rear-ended in its own lane after holding it: the follower's fault
    ([96.0, 3.5, 0.0, 12.0], 0.5, True),  # ... but it had just cut in in front of that car
    ([104.0, 3.5, 0.0, 8.0], 5.0, True),  # ran into its leader
    ([100.0, 1.8, 0.0, 10.0], 5.0, True),  # side contact
    ([97.0, 1.6, 0.1, 12.0], 5.0, False),  # a car behind changing into its lane hits its rear side
    ([97.0, 1.6, 0.1, 12.0], 0.5, True),  # ... but the ego had just changed lane itself
    ([97.0, 1.6, 0.0, 12.0], 5.0, True),  # a car behind in the next lane, not moving over: the ego's side swerved
    ([97.0, 1.6, -0.1, 12.0], 5.0, True),  # ... or moving away
    ([102.0, 1.6, 0.1, 12.0], 5.0, True),  # a car cutting in ahead: the ego's front side, its fault
])
def test_at_fault__only_being_hit_from_behind_in_a_held_lane_is_excused(other, lane_held_s, at_fault):
    from tendency.perception.scene import LaneMap

    env = make_scenario("dense-highway").unwrapped
    env.reset(seed=0)
    lanes = LaneMap(n_lanes=3, lane_width=3.5, right_edge=-1.75)
    scene = Scene(time=10.0, ego=np.array([100.0, 3.5, 0.0, 10.0]), traffic=np.array([other]), lane_map=lanes,
                  traffic_ids=np.arange(1), ego_control=np.array([10.0, 0.0]))
    env._lane, env._lane_since = scene.ego_lane, 10.0 - lane_held_s
    assert env.at_fault(scene) is at_fault


@pytest.mark.parametrize("ego,other,at_fault", [
    ([100.0, 3.5, 0.0, 10.0], [104.0, 3.5, 0.0, 0.0], True),  # ran into a stopped track
    ([100.0, 3.5, 0.0, 0.0], [96.0, 3.5, 0.0, 5.0], False),  # the ego stopped: hit while standing
    ([100.0, 3.5, 0.0, 0.0], [104.0, 3.5, 0.0, 8.0], False),  # ... whoever moves into whom
    ([100.0, 3.5, 0.0, 10.0], [104.0, 3.5, 0.0, 8.0], True),  # active front collision: the ego's front bumper
    ([100.0, 3.5, 0.0, 10.0], [96.0, 3.5, 0.0, 12.0], False),  # active rear collision: the other hits its rear
    ([100.0, 3.5, 0.0, 10.0], [100.0, 1.6, 0.1, 10.0], False),  # lateral, the ego within its lane
    ([100.0, 1.9, 0.0, 10.0], [100.0, 0.2, 0.1, 10.0], True),  # lateral while the ego straddles lanes 0 and 1
    ([100.0, -0.8, 0.0, 10.0], [100.0, 1.1, -0.1, 10.0], True),  # lateral while the ego is off the road
])
def test_at_fault_nuplan__classifies_contacts_as_nuplan_does(ego, other, at_fault):
    from tendency.perception.scene import LaneMap

    env = make_scenario("dense-highway").unwrapped
    env.reset(seed=0)
    lanes = LaneMap(n_lanes=3, lane_width=3.5, right_edge=-1.75)
    scene = Scene(time=10.0, ego=np.array(ego), traffic=np.array([other]), lane_map=lanes,
                  traffic_ids=np.arange(1), ego_control=np.array([10.0, 0.0]))
    assert env._touching(scene).all()  # every case is a contact
    assert env.at_fault_nuplan(scene) is at_fault
    assert env.at_fault_nuplan(scene, np.zeros(1, dtype=bool)) is False  # a contact not judged (not new)


def test_at_fault_nuplan__differs_from_ours_where_the_rules_differ():
    from tendency.perception.scene import LaneMap

    env = make_scenario("dense-highway").unwrapped
    env.reset(seed=0)
    lanes = LaneMap(n_lanes=3, lane_width=3.5, right_edge=-1.75)

    def scene(other):
        return Scene(time=10.0, ego=np.array([100.0, 3.5, 0.0, 10.0]), traffic=np.array([other]), lane_map=lanes,
                     traffic_ids=np.arange(1), ego_control=np.array([10.0, 0.0]))

    env._lane, env._lane_since = 1, 9.5  # the ego entered its lane 0.5 s ago
    rear = scene([96.0, 3.5, 0.0, 12.0])
    assert env.at_fault(rear) and not env.at_fault_nuplan(rear)  # ours: it may just have cut in; nuPlan: rear
    side = scene([100.0, 1.6, 0.1, 10.0])
    assert env.at_fault(side) and not env.at_fault_nuplan(side)  # ours: any side contact; nuPlan: in its lane
    assert env.at_fault_nuplan(side, static=np.ones(1, dtype=bool))  # a stationary obstacle is a stopped track
