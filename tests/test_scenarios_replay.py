"""CommonRoad replay: the reader (Frenet frame, lanes, sizes), the replay simulator, the at-fault rule on
recorded traffic, the CLI, and the 3-lane window of the learned tendency on wider roads.

Most tests use small scenario files written here (tests/commonroad_files.py); the NGSIM US-101 windows are
used when ``../shared/data/ngsim-us101`` exists beside the repository (skipped otherwise).
"""
from __future__ import annotations

import json
import pathlib
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from commonroad_files import Road, Vehicle, constant_speed, write_scenario
from tendency.agents.lane_window import LaneWindowTendency, window_scene, window_start
from tendency.cli import main
from tendency.errors import ConfigError
from tendency.perception.scene import LaneMap
from tendency.planning.weights import lane_coordinate
from tendency.scenarios import make_scenario
from tendency.scenarios.commonroad import load_recording

pytest.importorskip("commonroad", reason="the CommonRoad reader needs commonroad-io (tendency[commonroad])")

NGSIM = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ngsim-us101"
needs_ngsim = pytest.mark.skipif(not NGSIM.is_dir(), reason=f"NGSIM US-101 windows not found at {NGSIM}")
ROAD = Road()
STEPS = 31  # recorded steps (3 s at 0.1 s)
TOL = 2e-5  # [m] the files hold 6 decimals


def _vehicles() -> list[Vehicle]:
    return [
        constant_speed(10, 20.0, 3.4, 12.0, STEPS, length=4.5, width=1.8),  # lane 1: tracked
        constant_speed(11, 45.0, 0.0, 10.0, STEPS, length=12.0, width=2.5),  # lane 0, a truck: tracked
        constant_speed(12, 60.0, 7.2, 14.0, STEPS - 5, first_step=5),  # enters late: not tracked
        constant_speed(13, 5.0, 7.2, 14.0, STEPS, length=4.0, width=1.7),  # lane 2: tracked
    ]


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> pathlib.Path:
    return write_scenario(tmp_path_factory.mktemp("cr") / "DEU_Test-1_1_T-1.xml.gz", ROAD, _vehicles())


def _env(path, **overrides):
    return make_scenario("commonroad", scenario_file=str(path), **overrides)


# --- reader ---------------------------------------------------------------------------------------
def test_load__lanes_with_their_widths_in_the_road_frame(scenario_file):
    rec = load_recording(scenario_file)
    lanes = rec.lane_map
    assert lanes.n_lanes == 3  # the on-ramp at an angle is no lane; successor lanelets join their lane
    np.testing.assert_allclose(lanes.widths, ROAD.widths, atol=TOL)
    np.testing.assert_allclose(lanes.boundaries, ROAD.boundaries(), atol=TOL)
    np.testing.assert_allclose(lanes.centres, [0.0, 3.4, 7.2], atol=TOL)
    assert lanes.route_length == pytest.approx(ROAD.length, abs=1e-3)
    assert lanes.lane_of(3.4) == 1 and lanes.lane_of(5.39) == 2 and lanes.lane_of(-9.0) == 0


# lanes 1 and 2 narrow along the road (3.6 -> 3.0 m, 4.0 -> 2.6 m): the left edge comes 2 m in over 300 m
TAPER = Road(end_widths=(3.2, 3.0, 2.6))


def test_load__lanes_that_change_width_along_the_road(tmp_path):
    path = write_scenario(tmp_path / "DEU_Taper-1_1_T-1.xml", TAPER, [constant_speed(1, 10.0, 0.0, 10.0, 20)])
    lanes = load_recording(path).lane_map
    assert lanes.varying_width
    # (the reader's reference line is lane 1's centre, the straightest chain, 0.3 m slanted to lane 0's: compare
    # the widths and the edges' distance, which do not depend on it)
    for s in (0.0, 60.0, 120.0, 150.0, 240.0, 300.0):
        np.testing.assert_allclose(np.diff(lanes.boundaries_at(s)), np.diff(TAPER.boundaries_at(s)[0]), atol=0.02)
    here = lanes.local(150.0)  # the road at one place: its boundaries there, no profile
    assert not here.varying_width
    np.testing.assert_allclose(here.boundaries, lanes.boundaries_at(150.0), atol=1e-12)
    np.testing.assert_allclose(here.widths, [3.2, 3.3, 3.3], atol=0.02)
    # a scene's map: the boundaries where the ego is, the edges the narrowest over the stretch ahead (the left
    # edge 95 m on; the right edge runs 0.3 m to the left over the road in the reader's frame: at its start)
    ahead = lanes.local(150.0, behind=5.0, ahead=95.0)
    assert ahead.left_edge == pytest.approx(lanes.edges_at(245.0)[1], abs=1e-9)
    assert ahead.left_edge < here.left_edge - 0.5  # 0.63 m closer 95 m on, less the frame's slant
    assert ahead.right_edge == pytest.approx(lanes.edges_at(245.0)[0], abs=1e-9)
    np.testing.assert_allclose(ahead.boundaries[1:-1], here.boundaries[1:-1], atol=1e-12)
    # lanes of constant width (to the file's 6 decimals) have none
    plain = write_scenario(tmp_path / "DEU_Plain-1_1_T-1.xml", ROAD, [constant_speed(1, 10.0, 0.0, 10.0, 20)])
    assert not load_recording(plain).lane_map.varying_width


def test_replay__off_the_road_where_the_road_is_narrower(tmp_path):
    # the ego (replacing a car in lane 2's centre at the start) drives straight on at d = 7.2 while the left edge
    # comes in from 9.2 m: its 2 m box crosses it where the edge is at 8.2 m, at s = 150 (its front corner)
    path = write_scenario(tmp_path / "DEU_Taper-1_1_T-1.xml", TAPER, [constant_speed(1, 10.0, 7.2, 10.0, 200)])
    env = _env(path)
    env.reset(seed=0, options={"ego_vehicle": 0})
    s_off = None
    for _ in range(190):
        _, _, terminated, _, info = env.step(np.array([10.0, 0.0], dtype=np.float32))
        if info["off_road"]:
            s_off = float(env.unwrapped.scene.ego[0])
            break
    assert s_off is not None and terminated
    assert s_off + 2.5 == pytest.approx(150.0, abs=1.5)  # the front corner: within a step (1 m) and the smoothing
    # the scene's map is the road around the ego, not the typical one: the lane lines where it is, the left edge
    # where the road is narrowest along the ego's box (a car length either side)
    road, scene = env.unwrapped.lane_map, env.unwrapped.scene
    np.testing.assert_allclose(scene.lane_map.boundaries[1:-1], road.boundaries_at(s_off)[1:-1], atol=1e-12)
    assert scene.lane_map.left_edge == pytest.approx(road.edges_at(s_off + 5.0)[1], abs=1e-9)


def test_replay__mpc_keeps_to_a_lane_that_narrows(tmp_path):
    # The MPC drives lane 2 from 4.0 m down to 2.6 m wide. Judged on the road as drawn (the file's own lines, in
    # the world), its 2 m box stays inside the road's edges all the way; on the road's typical (median) lanes, the
    # map before lanes had a profile, it drove 0.28 m over the left edge at the narrow end.
    from tendency.collision import box_corners
    from tendency.evaluation.agents import AgentFlags, evaluation_agent
    from tendency.evaluation.rollout import run_episode
    from tendency.scenarios.commonroad import road_geometry

    path = write_scenario(tmp_path / "DEU_Taper-1_1_T-1.xml", TAPER, [constant_speed(1, 10.0, 7.2, 11.0, 260)])
    setup = evaluation_agent(AgentFlags(agent="mpc"), scenario="commonroad",
                             scenario_settings={"scenario_file": str(path)})
    env = make_scenario("commonroad", config=setup.scenario_config)
    log = run_episode(env, setup.agent, 0, options={"ego_vehicle": 0})
    assert not log.collided and not log.off_road
    ego = np.array(log.ego)
    assert ego[-1, 0] > 250.0  # it got to the narrow end
    xy, yaw = road_geometry(path).to_world(ego[:, 0], ego[:, 1], ego[:, 2])
    direction = np.array([np.cos(TAPER.angle), np.sin(TAPER.angle)])
    normal = np.array([-direction[1], direction[0]])
    worst = np.inf
    for p, a in zip(xy, yaw):
        corners = box_corners(p, a, 5.0, 2.0)  # the ego's box in the world
        s, d = (corners - TAPER.origin) @ direction, (corners - TAPER.origin) @ normal
        edges = TAPER.boundaries_at(s)
        worst = min(worst, float(np.min(d - edges[:, 0])), float(np.min(edges[:, -1] - d)))
    assert worst > 0.0, f"the ego's box was {-worst:.2f} m over an edge"
    assert log.lane_discipline()["lane_keeping"] > 0.99  # centred on the lane where it is, not the typical one


def test_load__vehicle_sizes_states_and_tracked_order(scenario_file):
    rec = load_recording(scenario_file)
    assert rec.ids.tolist() == [10, 11, 12, 13] and rec.n_steps == STEPS and rec.dt == pytest.approx(0.1)
    np.testing.assert_allclose(rec.sizes, [[4.5, 1.8], [12.0, 2.5], [4.5, 1.8], [4.0, 1.7]])
    assert rec.tracked.tolist() == [0, 1, 3]  # vehicle 12 is recorded from step 5 only
    for i, v in enumerate(_vehicles()):
        steps = v.first_step + np.arange(len(v.s))
        np.testing.assert_allclose(rec.states[i, steps, 0], v.s, atol=TOL)
        np.testing.assert_allclose(rec.states[i, steps, 1], v.d, atol=TOL)
        np.testing.assert_allclose(rec.states[i, steps, 2], 0.0, atol=1e-6)
        np.testing.assert_allclose(rec.states[i, steps, 3], v.speed)
    assert np.isnan(rec.states[2, :5]).all()
    speeds = np.concatenate([v.speed for v in _vehicles()])
    assert rec.desired_speed == pytest.approx(round(float(np.percentile(speeds, 85)), 1))


def test_load__plain_xml_reads_the_same(tmp_path, scenario_file):
    plain = write_scenario(tmp_path / "DEU_Test-1_1_T-1.xml", ROAD, _vehicles())
    a, b = load_recording(scenario_file), load_recording(plain)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.lane_map == b.lane_map


@pytest.mark.parametrize("name,content,needle", [
    ("w.txt", b"", "allowed: .xml, .xml.gz"),
    ("w.xml", b"<notcommonroad/>", "cannot read"),
    ("w.xml", b"not xml at all", "cannot read"),
])
def test_load__bad_files_are_one_line_config_errors(tmp_path, name, content, needle):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=needle) as err:
        load_recording(path)
    assert "\n" not in str(err.value)


# --- the replay env -------------------------------------------------------------------------------
def test_config__road_and_episode_come_from_the_file(scenario_file):
    c = _env(scenario_file).unwrapped.config
    assert (c.simulator, c.n_lanes, c.n_traffic) == ("replay", 3, 0)
    np.testing.assert_allclose(c.lane_widths, ROAD.widths, atol=TOL)
    assert c.duration_s == pytest.approx((STEPS - 1) * 0.1) and c.ego_desired_speed == 14.0
    assert _env(scenario_file, duration_s=1.0).unwrapped.config.duration_s == 1.0  # a shorter limit stays


def test_replay__ego_starts_as_the_replaced_vehicle_and_the_others_follow_their_recording(scenario_file):
    env = _env(scenario_file)
    rec = load_recording(scenario_file)
    env.reset(seed=0, options={"ego_vehicle": 1})  # the truck, id 11
    base = env.unwrapped
    np.testing.assert_allclose(base.scene.ego, rec.states[1, 0])
    steps = 0
    while True:
        k = steps
        scene = base.scene
        present = [i for i in range(4) if i != 1 and rec.present[i, k]]
        assert scene.traffic_ids.tolist() == rec.ids[present].tolist()
        np.testing.assert_array_equal(scene.traffic, rec.states[present, k])
        np.testing.assert_array_equal(scene.traffic_size, rec.sizes[present])
        _, _, terminated, truncated, info = env.step(np.array([10.0, 0.0], dtype=np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and steps == STEPS - 1 and info["completed"]
    assert 12 in scene.traffic_ids  # the late vehicle appeared


def test_replay__same_seed_same_episode_and_check_env(scenario_file):
    env = _env(scenario_file)
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=5)
        out = [obs]
        for _ in range(10):
            out.append(env.step(np.array([12.0, 0.01], dtype=np.float32))[0])
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the action box is in physical units on purpose
        check_env(gymnasium.make("tendency/CommonRoadReplay-v0", scenario_file=str(scenario_file)).unwrapped)


def test_replay__ego_box_starts_inside_the_road_where_the_human_hugged_an_edge(tmp_path):
    # a 1.5 m wide car with its centre 0.9 m from the right edge: the ego's 2 m box would stick out by 0.1 m
    right_edge = -ROAD.widths[0] / 2.0
    path = write_scenario(tmp_path / "DEU_Edge-1_1_T-1.xml", ROAD,
                          [constant_speed(1, 30.0, right_edge + 0.9, 10.0, 20, width=1.5),
                           constant_speed(2, 30.0, 3.4, 10.0, 20)])
    env = _env(path)
    env.reset(seed=0, options={"ego_vehicle": 0})
    from tendency.collision import box_corners

    ego = env.unwrapped.scene.ego
    d = box_corners(ego[:2], ego[2], 5.0, 2.0)[:, 1]
    assert d.min() == pytest.approx(right_edge + 0.1, abs=1e-6)  # moved inward by 0.2 m, no more
    _, _, terminated, _, info = env.step(np.array([10.0, 0.0], dtype=np.float32))
    assert not info["off_road"] and not terminated
    env.reset(seed=0, options={"ego_vehicle": 1})  # a car in the middle of its lane starts where it was
    np.testing.assert_allclose(env.unwrapped.scene.ego, load_recording(path).states[1, 0])


def test_replay__bad_ego_vehicle_option(scenario_file):
    with pytest.raises(ConfigError, match="ego_vehicle"):
        _env(scenario_file).reset(seed=0, options={"ego_vehicle": 3})


# --- at-fault rule on recorded traffic ------------------------------------------------------------
def _drive(tmp_path, vehicles, *, ego_vehicle=0, action=(10.0, 0.0), steps=None):
    path = write_scenario(tmp_path / "DEU_Fault-1_1_T-1.xml", ROAD, vehicles)
    env = _env(path)
    env.reset(seed=0, options={"ego_vehicle": ego_vehicle})
    infos = []
    for _ in range(steps or 10_000):
        _, _, terminated, truncated, info = env.step(np.array(action, dtype=np.float32))
        infos.append(info)
        if terminated or truncated:
            break
    return infos


def test_at_fault__rear_ended_by_a_non_reactive_follower_after_holding_the_lane(tmp_path):
    # ego (vehicle 1) holds lane 1 at 10 m/s; the recorded follower drives through it at 15 m/s: contact at
    # ~3 s, after the ego has held its lane for the 2 s the rule asks.
    infos = _drive(tmp_path, [constant_speed(1, 40.0, 3.4, 10.0, 60), constant_speed(2, 20.0, 3.4, 15.0, 60)])
    hit = next(i for i in infos if i["collided"])
    assert hit["time"] > 2.0 and not hit["at_fault_collision"]
    assert not any(i["at_fault_nuplan_collision"] for i in infos)  # nuPlan: an active rear collision


def test_at_fault__rear_ended_in_the_start_lane_at_once_is_not_its_fault(tmp_path):
    # the ego starts where the recorded driver was, with a faster recorded follower close behind: it did not cut
    # in, so its start lane counts as held (a jam start: the ego brakes, the non-reactive follower does not)
    infos = _drive(tmp_path, [constant_speed(1, 30.0, 3.4, 10.0, 60), constant_speed(2, 20.0, 3.4, 15.0, 60)])
    hit = next(i for i in infos if i["collided"])
    assert hit["time"] < 2.0 and not hit["at_fault_collision"]


def test_at_fault__cutting_in_in_front_of_a_recorded_follower(tmp_path):
    # the ego changes from lane 1 into lane 2, just ahead of a faster recorded car there: its fault
    path = write_scenario(tmp_path / "DEU_Cut-1_1_T-1.xml", ROAD, [constant_speed(1, 30.0, 3.4, 10.0, 60),
                                                                    constant_speed(2, 14.0, 7.2, 15.0, 60)])
    env = _env(path)
    env.reset(seed=0, options={"ego_vehicle": 0})
    infos = []
    for k in range(40):
        steer = 0.08 if k < 10 else (-0.08 if k < 20 else 0.0)  # an S-curve of about one lane to the left
        _, _, terminated, _, info = env.step(np.array([10.0, steer], dtype=np.float32))
        infos.append(info)
        if terminated:
            break
    hit = next(i for i in infos if i["collided"])
    entered = next(i["time"] for i in infos if i["ego_lane"] == 2)
    assert hit["ego_lane"] == 2 and hit["time"] - entered < 2.0 and hit["at_fault_collision"]
    # nuPlan's rule judges the contact itself, not the cut-in before it: the other's front hit the ego's rear
    assert hit["at_fault_nuplan_collision"] is False


def test_at_fault__driving_into_the_recorded_leader(tmp_path):
    infos = _drive(tmp_path, [constant_speed(1, 20.0, 3.4, 15.0, 60), constant_speed(2, 40.0, 3.4, 5.0, 60)],
                   action=(15.0, 0.0))
    hit = next(i for i in infos if i["collided"])
    assert hit["at_fault_collision"] and hit["at_fault_nuplan_collision"]  # nuPlan: an active front collision


# --- reactive replay: recorded vehicles hand over to IDM ----------------------------------------
def _drive_reactive(path, *, steps, action=(10.0, 0.0), ego_vehicle=0):
    env = _env(path, reactive=True)
    env.reset(seed=0, options={"ego_vehicle": ego_vehicle})
    infos, traffic = [], []
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.array(action, dtype=np.float32))
        infos.append(info)
        traffic.append((env.unwrapped.scene.traffic_ids.copy(), env.unwrapped.scene.traffic.copy()))
        if terminated or truncated:
            break
    return env.unwrapped, infos, traffic


def test_reactive__the_follower_that_rear_ended_the_ego_hands_over_and_brakes(tmp_path):
    # the scene of test_at_fault__rear_ended_in_the_start_lane_at_once...: a recorded follower at 15 m/s 15.25 m
    # behind an ego at 10 m/s, and a second follower behind it; recorded, they drive through the ego
    path = write_scenario(tmp_path / "DEU_React-1_1_T-1.xml", ROAD, [
        constant_speed(1, 40.0, 3.4, 10.0, 60), constant_speed(2, 20.0, 3.4, 15.0, 60),
        constant_speed(3, 0.0, 3.4, 15.0, 60), constant_speed(4, 30.0, 7.2, 15.0, 60)])
    base, infos, traffic = _drive_reactive(path, steps=58)
    assert not any(i["collided"] for i in infos) and infos[-1]["traffic_crashes"] == 0
    h = base.handovers()
    # within braking distance at the start: 15.25 m < 15^2 / (2 * 5) + 5 m; the second behind the first (a chain)
    assert h["vehicle_id"].tolist() == [2, 3] and h["time_s"].tolist() == [0.0, 0.0]
    assert h["behind_id"].tolist() == [-1, 2]
    ids, states = traffic[-1]
    follower, other_lane = states[ids.tolist().index(2)], states[ids.tolist().index(4)]
    assert follower[1] == pytest.approx(3.4, abs=TOL) and follower[2] == 0.0 and follower[3] < 11.0  # lane-keeping
    rec = base.simulator.recording
    row = rec.ids.tolist().index(4)
    np.testing.assert_array_equal(other_lane, rec.states[row, len(traffic)])  # the car in lane 2 is recorded


def test_reactive__a_follower_hands_over_once_within_its_braking_distance(tmp_path):
    # follower at 15 m/s, bumper gap 55.25 m to the ego at 10 m/s: it closes at 5 m/s and hands over when the gap
    # drops below 15^2 / (2 * 5) + 5 = 27.5 m, after about 5.5 s; until then it follows its recording
    path = write_scenario(tmp_path / "DEU_Far-1_1_T-1.xml", ROAD, [constant_speed(1, 60.0, 3.4, 10.0, 90),
                                                                    constant_speed(2, 0.0, 3.4, 15.0, 90)])
    base, infos, traffic = _drive_reactive(path, steps=85)
    h = base.handovers()
    assert h["vehicle_id"].tolist() == [2] and 5.4 <= h["time_s"][0] <= 5.7 and h["behind_id"].tolist() == [-1]
    rec = base.simulator.recording
    row = rec.ids.tolist().index(2)
    before = int(round(h["time_s"][0] / 0.1))
    for k, (_, states) in enumerate(traffic[:before - 1]):
        np.testing.assert_array_equal(states[0], rec.states[row, k + 1])
    assert not any(i["collided"] for i in infos)


def test_reactive__same_episode_twice_is_identical_and_off_by_default(tmp_path):
    path = write_scenario(tmp_path / "DEU_Det-1_1_T-1.xml", ROAD, [constant_speed(1, 40.0, 3.4, 10.0, 40),
                                                                    constant_speed(2, 20.0, 3.4, 15.0, 40)])
    runs = [_drive_reactive(path, steps=35, action=(8.0, 0.02)) for _ in range(2)]
    for (_, sa), (_, sb) in zip(runs[0][2], runs[1][2]):
        np.testing.assert_array_equal(sa, sb)
    assert _env(path).unwrapped.handovers() is None


def test_reactive__only_a_replay_reacts(tmp_path, scenario_file, capsys):
    with pytest.raises(ConfigError, match="scenario.reactive"):
        make_scenario("dense-highway", reactive=True)
    assert main(["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--reactive", "--episodes", "1",
                 "--seed", "0", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reactive" in err[0] and not (tmp_path / "run").exists()


def test_evaluate__reactive_run_records_the_handovers(tmp_path, scenario_file, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad", "--scenario-file", str(scenario_file),
                 "--reactive", "--seed", "0", "--duration", "1.0", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["collisions"] == 0 and metrics["at_fault_nuplan_collisions"] == 0
    assert "at_fault_nuplan_collision_rate" in metrics and metrics["traffic_crashes"] == 0
    ep = metrics["per_episode"]
    assert metrics["handovers"] == sum(e["handovers"] for e in ep)
    with np.load(out / "episodes" / "episode_000.npz", allow_pickle=False) as z:
        assert z["handover_vehicle_id"].size == ep[0]["handovers"] and "handover_time_s" in z.files
    from tendency.episodes import EpisodeLog

    assert EpisodeLog.load(out / "episodes" / "episode_000.npz").summary()["handovers"] == ep[0]["handovers"]


@needs_ngsim
def test_ngsim__reactive_window_hands_over_without_traffic_contacts():
    path = NGSIM / "USA_US101-29_1_T-1.xml.gz"
    rec = load_recording(path)
    env = _env(path, reactive=True)
    env.reset(seed=0, options={"ego_vehicle": 0})
    ego_row = rec.tracked[0]
    for k in range(rec.n_steps - 1):  # the ego brakes to half the human's speed: its followers must react
        _, _, terminated, truncated, info = env.step(np.array([0.5 * rec.states[ego_row, k, 3], 0.0],
                                                              dtype=np.float32))
        assert np.all(np.isfinite(env.unwrapped.scene.traffic))
        if terminated or truncated:
            break
    handovers = env.unwrapped.handovers()
    assert handovers["vehicle_id"].size >= 1 and not info["collided"] and info["traffic_crashes"] == 0


# --- the command line -----------------------------------------------------------------------------
def test_evaluate__replay_run_pairs_every_tracked_vehicle_with_its_human(tmp_path, scenario_file, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad", "--scenario-file", str(scenario_file),
                 "--seed", "0", "--duration", "1.5", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 3 and metrics["at_fault_collision_rate"] == 0.0
    assert set(metrics["human"]) == {"mean_speed_mps", "min_distance_m", "distance_m"}
    # the humans drive at constant speed: ego 10 (truck), 12, 14 m/s
    assert metrics["human"]["mean_speed_mps"] == pytest.approx(12.0)
    ep = metrics["per_episode"]
    assert [e["human"]["mean_speed_mps"] for e in ep] == pytest.approx([12.0, 10.0, 14.0])
    diff = [e["mean_speed_mps"] - e["human"]["mean_speed_mps"] for e in ep]
    assert metrics["speed_vs_human_mps"]["mean"] == pytest.approx(np.mean(diff))
    assert metrics["speed_vs_human_mps"]["se"] == pytest.approx(np.std(diff, ddof=1) / np.sqrt(3))
    import yaml

    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["replaced_vehicles"] == [10, 11, 13]
    assert config["scenario_config"]["scenario_file"] == str(scenario_file)
    assert "speed vs human" in capsys.readouterr().out


def test_evaluate__episodes_cap_the_tracked_vehicles(tmp_path, scenario_file, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad", "--scenario-file", str(scenario_file),
                 "--seed", "0", "--duration", "0.5", "--episodes", "2", "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["episodes"] == 2


def test_evaluate__duration_longer_than_the_window_is_refused(tmp_path, scenario_file, capsys):
    assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad", "--scenario-file", str(scenario_file),
                 "--seed", "0", "--duration", "10", "--out", str(tmp_path / "run")]) == 2
    assert "longer than the recorded window" in capsys.readouterr().err


def test_train__refuses_a_replay(tmp_path, capsys):
    assert main(["train", "--scenario", "commonroad", "--out", str(tmp_path / "t")]) == 2
    assert "recorded traffic does not react" in capsys.readouterr().err


# --- the learned tendency on wider roads ----------------------------------------------------------
def test_window_start__centred_and_kept_inside_the_road():
    assert [window_start(j, 6, 3) for j in range(6)] == [0, 0, 1, 2, 3, 3]
    assert window_start(1, 3, 3) == 0


class _Constant:
    """Inner tendency source that records the scene it was shown."""

    planner = None

    def __init__(self, value):
        self.value, self.seen = value, None

    def __call__(self, scene, impact, lane_targets):
        self.seen = scene
        return self.value


def test_lane_window__translates_the_window_tendency_to_the_road(planner):
    from conftest import make_scene

    lanes = LaneMap.from_widths([3.8, 3.6, 3.3, 3.3, 3.4, 3.5], right_edge=-1.9, route_length=500.0)
    ego_d = float(lanes.centres[0])
    scene = make_scene([0.0, ego_d, 0.0, 10.0], [[30.0, float(lanes.centres[1]), 0.0, 8.0]], lane_map=lanes)
    inner = _Constant(1.0)  # "go left" within the window
    source = LaneWindowTendency(inner, window=3)
    source.planner = planner
    assert inner.planner is planner
    eps = source(scene, planner.select(scene), None)
    assert lane_coordinate(eps, 6) == pytest.approx(2.0)  # window lanes 0-2: its leftmost is lane 2
    assert inner.seen.lane_map.n_lanes == 3
    np.testing.assert_allclose(inner.seen.lane_map.centres, lanes.centres[:3])
    inner.value = 0.0  # "keep the middle of the window" = keep the own lane in the road's middle
    scene = make_scene([0.0, float(lanes.centres[3]), 0.0, 10.0], lane_map=lanes)
    assert lane_coordinate(source(scene, planner.select(scene), None), 6) == pytest.approx(3.0)


def test_window_scene__uniform_road_keeps_its_floats():
    from conftest import make_scene

    sub = window_scene(make_scene([0.0, 3.5, 0.0, 5.0], lane_map=LaneMap(n_lanes=5)), 1, 3).lane_map
    assert sub.lane_widths is None and sub.right_edge == 1.75 and sub.lane_width == 3.5


def test_learned_tendency_on_a_replay__drives_through_the_window(scenario_file):
    from tendency.evaluation.agents import AgentFlags, evaluation_agent

    setup = evaluation_agent(AgentFlags(agent="tendency"), scenario="commonroad",
                             scenario_settings={"scenario_file": str(scenario_file)})
    assert isinstance(setup.learned.source, LaneWindowTendency)
    # the planner as trained, within the recording's limits: the same desired speed as the MPC baseline's
    assert setup.planner_config.desired_speed == setup.scenario_config.ego_desired_speed == 14.0
    env = make_scenario("commonroad", config=setup.scenario_config)
    env.reset(seed=0, options={"ego_vehicle": 0})
    setup.agent.reset()
    decision = setup.agent.act(env.unwrapped.scene)
    assert np.all(np.isfinite(decision.control)) and -1.0 <= decision.tendency <= 1.0


# --- the NGSIM US-101 windows ---------------------------------------------------------------------
@needs_ngsim
def test_ngsim__every_window_reads_with_5_or_6_lanes_of_real_widths():
    files = sorted(NGSIM.glob("*.xml.gz"))
    assert len(files) == 19
    tracked = 0
    for path in files:
        rec = load_recording(path)
        assert rec.lane_map.n_lanes in (5, 6), path.name
        assert np.all((rec.lane_map.widths > 3.1) & (rec.lane_map.widths < 4.0)), path.name
        assert np.all((rec.sizes[:, 0] > 2.5) & (rec.sizes[:, 1] > 1.0)), path.name
        assert 3.0 <= rec.duration_s <= 17.0 and rec.tracked.size >= 2
        # every tracked vehicle stays on the road map (within its edges, allowing half a car width)
        d = rec.states[rec.tracked, :, 1]
        assert np.all(d > rec.lane_map.right_edge - 1.5) and np.all(d < rec.lane_map.left_edge + 1.5), path.name
        tracked += rec.tracked.size
    assert tracked == 260


@needs_ngsim
def test_ngsim__replayed_traffic_equals_the_recording():
    path = NGSIM / "USA_US101-29_1_T-1.xml.gz"
    rec = load_recording(path)
    env = _env(path)
    env.reset(seed=0, options={"ego_vehicle": 0})
    ego_row = rec.tracked[0]
    base = env.unwrapped
    for k in range(rec.n_steps - 1):
        rows = [i for i in range(len(rec.ids)) if i != ego_row and rec.present[i, k]]
        np.testing.assert_array_equal(base.scene.traffic, rec.states[rows, k])
        np.testing.assert_array_equal(base.scene.traffic_size, rec.sizes[rows])
        _, _, terminated, truncated, _ = env.step(np.array([rec.states[ego_row, k, 3], 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert k == rec.n_steps - 2


# --- lane maps with each lane's own width ---------------------------------------------------------
def test_lane_map__own_widths_place_boundaries_centres_and_lanes():
    lanes = LaneMap.from_widths([3.8, 3.6, 3.3], right_edge=-1.9, route_length=100.0)
    np.testing.assert_allclose(lanes.boundaries, [-1.9, 1.9, 5.5, 8.8])
    np.testing.assert_allclose(lanes.centres, [0.0, 3.7, 7.15])
    assert lanes.left_edge == pytest.approx(8.8) and lanes.lane_width == pytest.approx(3.5667, abs=1e-4)
    assert [lanes.lane_of(d) for d in (-5.0, 1.89, 1.9, 5.49, 5.5, 99.0)] == [0, 0, 1, 1, 2, 2]
    assert not lanes.uniform_width
    with pytest.raises(ValueError):
        LaneMap(n_lanes=2, lane_widths=(3.5,))


def test_lane_map__uniform_road_is_unchanged():
    lanes = LaneMap(n_lanes=3, lane_width=3.5, right_edge=-1.75)
    assert lanes.uniform_width and lanes.lane_widths is None
    np.testing.assert_array_equal(lanes.centres, -1.75 + (np.arange(3) + 0.5) * 3.5)
    np.testing.assert_array_equal(lanes.boundaries, -1.75 + np.arange(4) * 3.5)
    assert lanes.left_edge == -1.75 + 3 * 3.5
    d = np.linspace(-3.0, 12.0, 301)
    np.testing.assert_array_equal(lanes.lane_of(d), np.clip(np.floor((d + 1.75) / 3.5).astype(int), 0, 2))


def test_selection__uses_each_lanes_own_width():
    from conftest import make_scene
    from tendency.perception.selection import select_potential_impact

    lanes = LaneMap.from_widths([3.0, 5.0, 3.0], right_edge=-1.5, route_length=500.0)
    # a car at d = 5.2 (4.2 .. 6.2 wide) lies inside the wide middle lane (1.5 .. 6.5) only; on uniform
    # 3.67 m lanes (boundary at 5.83) it would overlap lane 2 as well
    scene = make_scene([0.0, 4.0, 0.0, 10.0], [[30.0, 5.2, 0.0, 8.0]], lane_map=lanes)
    assert select_potential_impact(scene, vehicle_width=2.0).front_index.tolist() == [-1, 0, -1]
    uniform = make_scene([0.0, 4.0, 0.0, 10.0], [[30.0, 5.2, 0.0, 8.0]],
                         lane_map=LaneMap(n_lanes=3, lane_width=11.0 / 3.0, right_edge=-1.5))
    assert select_potential_impact(uniform, vehicle_width=2.0).front_index.tolist() == [-1, 0, 0]
