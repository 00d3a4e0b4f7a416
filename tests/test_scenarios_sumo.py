"""The SUMO backend: gymnasium conformance, determinism per seed, shared placement, the scripted cut-in,
and a CLI smoke episode; plus the backend-free placement constants."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tendency.cli import main
from tendency.scenarios import make_scenario

pytest.importorskip("libsumo", reason="the SUMO backend needs eclipse-sumo and libsumo (tendency[sumo])")


def _drive(env, seed, steps, action=(10.0, 0.0)):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(np.array(action, dtype=np.float32))
        out.append(obs)
        if terminated or truncated:
            break
    return np.array(out)


def test_sumo__passes_check_env():
    env = make_scenario("dense-highway", simulator="sumo", duration_s=2.0, n_traffic=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the action box is in physical units on purpose
        check_env(env.unwrapped)
    env.close()


def test_sumo__same_seed_same_episode_other_seed_other_traffic():
    env = make_scenario("dense-highway", "congested", simulator="sumo", duration_s=8.0)
    a, b = _drive(env, 4, 60), _drive(env, 4, 60)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(_drive(env, 5, 1)[0], a[0])
    assert a.shape[0] == 61 and np.any(a[-1, 1:, 1] != a[0, 1:, 1])  # the traffic moved
    env.close()


def test_sumo__starts_from_the_same_traffic_as_highway_env():
    sumo = make_scenario("dense-highway", simulator="sumo", duration_s=2.0)
    highway = make_scenario("dense-highway", duration_s=2.0)
    sumo.reset(seed=9)
    highway.reset(seed=9)
    s, h = sumo.unwrapped.scene, highway.unwrapped.scene
    np.testing.assert_allclose(s.traffic, h.traffic, atol=1e-5)  # SUMO takes 6-decimal positions
    np.testing.assert_array_equal(s.traffic_ids, h.traffic_ids)
    np.testing.assert_allclose(s.ego, h.ego)
    np.testing.assert_allclose(sumo.unwrapped.simulator.traffic_sizes(), highway.unwrapped.simulator.traffic_sizes())
    sumo.close()


def test_sumo__traffic_follows_a_braking_ego_without_running_into_it():
    # one lane: SUMO's followers cannot overtake, they must see the ego and queue behind it
    env = make_scenario("dense-highway", simulator="sumo", duration_s=12.0, n_traffic=4, n_lanes=1, ego_start_lane=0,
                        traffic_behind_m=60.0)
    env.reset(seed=2)
    assert (env.unwrapped.scene.traffic[:, 0] < 0).any()  # someone starts behind the ego
    queued = 0
    for _ in range(120):  # the ego brakes to a stop in its lane and waits
        _, _, terminated, _, info = env.step(np.array([0.0, 0.0], dtype=np.float32))
        scene = env.unwrapped.scene
        assert not info["collided"], "SUMO traffic drove into the stopped ego"
        assert not terminated
        t = scene.traffic
        # in the ego's lane behind it and not changing lanes: queued behind the stopped ego
        queued = (t[:, 0] < scene.ego[0]) & (np.abs(t[:, 1] - scene.ego[1]) < 0.5) & (np.abs(t[:, 2]) < 0.01)
    assert queued.any() and np.all(t[queued, 3] < 0.5)  # SUMO's followers saw the ego and stopped behind it
    env.close()


def test_sumo__a_recycled_vehicle_drives_on_behind_its_new_leader():
    """Recycling moved a vehicle along its lane past the vehicles ahead (``moveTo``): SUMO kept its old leader,
    now 200 m behind it, and braked it at 9 m/s^2 to a standstill in the middle of the road for good (the ego of a
    congested episode met it), and one moved in the middle of a lane change crashed the process. Re-inserted at
    its slot, every recycled vehicle drives on at its speed and no vehicle's leader is ever far behind it (SUMO's
    own lane changes may overlap two cars by up to a car length)."""
    env = make_scenario("dense-highway", "congested", simulator="sumo", duration_s=30.0, recycle_behind_m=15.0)
    env.reset(seed=3)
    simulator = env.unwrapped.simulator
    traci, veh = simulator._sumo, simulator._sumo.vehicle
    stale, recycled_speeds = [], []
    before = simulator.traffic_states()
    for _ in range(300):
        *_, terminated, truncated, _ = env.step(np.array([8.0, 0.0], dtype=np.float32))
        assert set(simulator._sumo_ids) <= set(traci.vehicle.getIDList())  # none left pending
        after = simulator.traffic_states()
        recycled_speeds += after[after[:, 0] - before[:, 0] > 50.0, 3].tolist()  # jumped ahead this step
        before = after
        for vid in simulator._sumo_ids:
            leader = veh.getLeader(vid, 300.0)
            if leader and leader[1] < -2.0 * simulator.config.vehicle.length:
                stale.append((vid, leader))
        if terminated or truncated:
            break
    assert len(recycled_speeds) >= 3, "the test drove no recycling"
    assert not stale
    # each was recycled at a speed of traffic_speed_range and, a step later, still drives at about it
    assert min(recycled_speeds) > 0.8 * simulator.config.traffic_speed_range[0]
    env.close()


def test_sumo__cut_in_shadows_then_cuts_into_the_ego_lane():
    env = make_scenario("cut-in", simulator="sumo", duration_s=10.0)
    env.reset(seed=1)
    c = env.unwrapped.config
    before = after = None
    for _ in range(100):
        env.step(np.array([10.0, 0.0], dtype=np.float32))
        scene = env.unwrapped.scene
        cutter = scene.traffic[list(scene.traffic_ids).index(0)]
        if abs(scene.time - 5.0) < 1e-9:
            before = cutter, scene.ego.copy()
        if abs(scene.time - 9.0) < 1e-9:
            after = cutter
    cutter, ego = before
    assert scene.lane_map.lane_of(cutter[1]) == c.cut_in_lane
    assert cutter[0] - ego[0] - c.vehicle.length == pytest.approx(c.cut_in_gap_m, abs=1.5)  # shadowing
    assert scene.lane_map.lane_of(after[1]) == c.ego_start_lane and abs(after[1] - scene.ego[1]) < 0.3
    event = env.unwrapped.cut_in_event()  # recorded as on the highway backend
    assert event is not None and c.cut_in_time_s - 1e-9 <= event["time_s"] < 9.0
    assert event["gap_m"] == pytest.approx(c.cut_in_gap_m, abs=1.5)
    env.close()


def test_sumo__a_second_env_takes_over_libsumo():
    first = make_scenario("dense-highway", simulator="sumo", duration_s=2.0, n_traffic=3)
    second = make_scenario("dense-highway", simulator="sumo", duration_s=2.0, n_traffic=3)
    first.reset(seed=0)
    second.reset(seed=0)
    with pytest.raises(RuntimeError, match="taken over"):
        first.step(np.array([5.0, 0.0], dtype=np.float32))
    second.step(np.array([5.0, 0.0], dtype=np.float32))
    first.close()
    second.close()


def test_evaluate__sumo_smoke_episode(tmp_path):
    # (same seed, same episode: test_sumo__same_seed_same_episode_other_seed_other_traffic)
    args = ["evaluate", "--agent", "mpc", "--scenario", "cut-in", "--simulator", "sumo", "--episodes", "1",
            "--duration", "3", "--seed", "3"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert a["collisions"] == 0 and a["at_fault_collision_rate"] == 0.0 and a["steps"] == 30
    import yaml

    assert yaml.safe_load((tmp_path / "a" / "config.yaml").read_text())["scenario_config"]["simulator"] == "sumo"


def test_placement__spawn_gaps_use_highway_envs_idm_parameters():
    from highway_env.vehicle.behavior import IDMVehicle

    from tendency.scenarios import placement

    assert placement.SPAWN_TIME_HEADWAY == IDMVehicle.TIME_WANTED
    assert placement.SPAWN_COMFORT_ACCEL == IDMVehicle.COMFORT_ACC_MAX
    assert placement.SPAWN_COMFORT_DECEL == IDMVehicle.COMFORT_ACC_MIN


def test_sumo__a_curved_road_s_lanes_lie_on_the_road_frame_and_traffic_starts_as_on_highway_env():
    sumo = make_scenario("curved-highway", "r250", simulator="sumo", duration_s=2.0)
    highway = make_scenario("curved-highway", "r250", duration_s=2.0)
    sumo.reset(seed=3)
    highway.reset(seed=3)
    import libsumo

    frame = sumo.unwrapped.simulator._frame
    for j, centre in enumerate(sumo.unwrapped.lane_map.centres):
        shape = np.array(libsumo.lane.getShape(f"road_{j}"))
        road = frame.to_road(shape[2:-2:50])
        # lane j's centre line within 2 cm (SUMO offsets the edge's polyline into lanes)
        np.testing.assert_allclose(road[:, 1], centre, atol=0.02)
    s, h = sumo.unwrapped.scene, highway.unwrapped.scene
    np.testing.assert_allclose(s.traffic, h.traffic, atol=0.02)
    np.testing.assert_array_equal(s.traffic_ids, h.traffic_ids)
    np.testing.assert_allclose(s.ego, h.ego)
    sumo.close()


def test_sumo__the_ego_s_plant_follows_the_curve_as_on_highway_env():
    sumo = make_scenario("curved-highway", "r250", simulator="sumo", duration_s=20.0, n_traffic=0)
    highway = make_scenario("curved-highway", "r250", duration_s=20.0, n_traffic=0)
    for env in (sumo, highway):
        env.reset(seed=0)
    for k in range(150):
        action = np.array([10.0 + 2.0 * np.sin(k / 20), 0.004 * np.sin(k / 15)], dtype=np.float32)
        sumo.step(action)
        highway.step(action)
    s, h = sumo.unwrapped.scene.ego, highway.unwrapped.scene.ego
    assert s[0] > 150.0  # into the first bend
    np.testing.assert_allclose(s, h, atol=1e-9)
    sumo.close()


def test_sumo__the_planner_keeps_its_lane_on_a_250_m_bend_in_sumo_traffic():
    from tendency.agents import MpcAgent
    from tendency.evaluation.rollout import run_episode

    env = make_scenario("curved-highway", "r250", simulator="sumo", duration_s=40.0)
    log = run_episode(env, MpcAgent(n_lanes=env.config.n_lanes), 0)
    summary = log.summary()
    env.close()
    assert not log.collided and not log.off_road
    assert summary["lane_keeping"] == 1.0 and summary["lateral_error_m"] < 0.15
    assert summary["distance_m"] > 300.0  # through the first left bend


@pytest.mark.parametrize("scenario, variant", [("on-ramp", "main-road"), ("lane-drop", "default")])
def test_sumo__lanes_that_begin_and_end_start_as_on_highway_env_and_traffic_leaves_a_lane_before_its_end(
        scenario, variant):
    from tendency.scenarios.registry import DROP_END_M, RAMP_END_M

    end = RAMP_END_M if scenario == "on-ramp" else DROP_END_M
    sumo = make_scenario(scenario, variant, simulator="sumo", duration_s=40.0)
    highway = make_scenario(scenario, variant, duration_s=40.0)
    sumo.reset(seed=2)
    highway.reset(seed=2)
    s, h = sumo.unwrapped.scene, highway.unwrapped.scene
    np.testing.assert_allclose(s.traffic, h.traffic, atol=1e-5)  # the barrier across the lane's end included
    np.testing.assert_array_equal(s.traffic_ids, h.traffic_ids)
    np.testing.assert_array_equal(sumo.unwrapped.traffic_static, highway.unwrapped.traffic_static)
    np.testing.assert_allclose(sumo.unwrapped.simulator.traffic_sizes(), highway.unwrapped.simulator.traffic_sizes())
    np.testing.assert_allclose(s.ego, h.ego)
    lanes = sumo.unwrapped.lane_map.lane_of
    moving = ~sumo.unwrapped.traffic_static
    started_in_it = set(s.traffic_ids[moving & (lanes(s.traffic[:, 1]) == 0)].tolist())
    assert started_in_it
    for _ in range(300):  # the ego holds its lane at 8 m/s (no planner: it may be run into, which ends the episode)
        _, _, terminated, truncated, _ = sumo.step(np.array([8.0, 0.0], dtype=np.float32))
        scene = sumo.unwrapped.scene
        in_it = moving & (lanes(scene.traffic[:, 1]) == 0)
        assert not np.any(in_it & (scene.traffic[:, 0] > end))  # nobody drives on past the lane's end
        if terminated or truncated:
            break
    scene = sumo.unwrapped.scene
    assert scene.time >= 20.0
    still = set(scene.traffic_ids[moving & (lanes(scene.traffic[:, 1]) == 0)].tolist())
    assert not started_in_it & still and sumo.unwrapped.simulator.traffic_crashes == 0  # all of them changed lanes
    sumo.close()
