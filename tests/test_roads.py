"""Roads beyond the straight one: the curvilinear frame, curvature in the plant and the planner, lanes that begin
and end (tendency.curvilinear, LaneMap.curvature / extents, scenarios curved-highway, on-ramp, lane-drop)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env.vehicle.kinematics import Vehicle

from tendency.agents import GreedyTendency, MpcAgent, TendencyAgent
from tendency.curvilinear import CurvilinearFrame, reference_line
from tendency.errors import ConfigError
from tendency.evaluation.rollout import run_episode
from tendency.perception.scene import LaneMap
from tendency.planning.nmpc import curvature_feed_forward
from tendency.scenarios import make_scenario
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.env import DrivingEnv
from tendency.scenarios.registry import DROP_END_M, RAMP_END_M, s_bends

R250 = s_bends(250.0)


def test_curvilinear_frame__round_trip_is_within_a_centimetre_on_a_250_m_bend():
    frame = CurvilinearFrame(LaneMap(curvature=R250), -200.0, 2600.0)
    rng = np.random.default_rng(0)
    road = np.column_stack([rng.uniform(-100.0, 2500.0, 500), rng.uniform(-1.75, 8.75, 500)])
    back = frame.to_road(frame.to_world(road[:, 0], road[:, 1]))
    assert np.abs(back - road).max() < 0.01


def test_reference_line__is_an_arc_of_the_curvature_it_is_given():
    radius = 250.0
    s, xy, theta = reference_line(LaneMap(curvature=((0.0, 1.0 / radius),)), 0.0, 400.0)
    centre = np.array([0.0, radius])  # a left turn from the origin along +x
    assert np.abs(np.linalg.norm(xy - centre, axis=1) - radius).max() < 1e-3
    assert theta[-1] == pytest.approx(400.0 / radius)
    assert xy[0] == pytest.approx([0.0, 0.0])


def test_lane_map__open_band_and_drivable_edges_leave_out_a_lane_that_ends_ahead():
    lanes = LaneMap(n_lanes=3, extents=((-math.inf, 300.0), (-math.inf, math.inf), (-math.inf, math.inf)))
    assert lanes.open_band(0.0, 100.0) == (0, 2)
    assert lanes.open_band(250.0, 350.0) == (1, 2)
    # in the lane that ends: its end (the barrier) stops the ego, not an edge
    assert lanes.drivable_edges(250.0, 350.0, -1.0, 1.0) == (lanes.right_edge, lanes.left_edge)
    # clear of it: the road's edge is the next lane's boundary
    assert lanes.drivable_edges(250.0, 350.0, 2.6, 4.4, margin=0.1) == (1.75, lanes.left_edge)
    assert lanes.lane_exists(0, 299.0) and not lanes.lane_exists(0, 301.0)


def test_lane_map__boundary_profile_interpolates_and_a_local_map_keeps_to_the_narrowest_edges():
    # lane 1 narrows from 3.5 m to 3.0 m between s = 100 and s = 200 (the left edge comes in 0.5 m)
    profile = ((100.0, -1.75, 1.75, 5.25), (200.0, -1.75, 1.75, 4.75))
    lanes = LaneMap(n_lanes=2, lane_widths=(3.5, 3.25), lane_width=3.375, boundary_profile=profile)
    assert lanes.varying_width and not LaneMap().varying_width
    np.testing.assert_allclose(lanes.boundaries_at(150.0), [-1.75, 1.75, 5.0])
    np.testing.assert_allclose(lanes.boundaries_at(np.array([0.0, 500.0])), [[-1.75, 1.75, 5.25], [-1.75, 1.75, 4.75]])
    assert lanes.edges_at(175.0) == pytest.approx((-1.75, 4.875))
    here = lanes.local(120.0)
    assert not here.varying_width and here.widths == pytest.approx([3.5, 3.4])
    ahead = lanes.local(120.0, behind=5.0, ahead=60.0)  # the narrowest over 115..180 m: at 180 m
    assert ahead.left_edge == pytest.approx(4.85) and ahead.right_edge == pytest.approx(-1.75)
    assert ahead.lane_of(4.9) == 1 and ahead.centres[0] == pytest.approx(0.0)
    plain = LaneMap()
    assert plain.local(120.0, 5.0, 60.0) is plain
    np.testing.assert_allclose(plain.boundaries_at(np.array([1.0, 2.0])), [plain.boundaries, plain.boundaries])
    with pytest.raises(ValueError, match="boundary_profile"):
        LaneMap(n_lanes=2, boundary_profile=((0.0, -1.75, 1.75),))  # 2 boundaries for 2 lanes
    with pytest.raises(ValueError, match="boundary_profile"):
        LaneMap(n_lanes=1, boundary_profile=((0.0, -1.75, 1.75), (0.0, -1.75, 1.75)))  # s does not increase
    with pytest.raises(ValueError, match="boundary_profile"):
        LaneMap(n_lanes=1, boundary_profile=((0.0, 1.75, -1.75),))  # boundaries the wrong way round


def test_curvature_feed_forward__steers_the_road_s_curvature_for_a_straight_relative_plan():
    kappa, wheelbase = 1.0 / 250.0, 2.7
    assert math.tan(curvature_feed_forward(0.0, kappa, wheelbase)) == pytest.approx(wheelbase * kappa)
    assert curvature_feed_forward(curvature_feed_forward(0.03, kappa, wheelbase), -kappa, wheelbase) == pytest.approx(0.03)


def test_plant__on_a_curve_drives_as_the_same_plant_driven_in_the_world():
    """The ego's steps in road coordinates (vehicles.follow_curvature) against highway-env's own plant driven in
    the world frame with the same inputs: both Euler, so they agree to the discretisation (first order)."""
    env = DrivingEnv(ScenarioConfig(road_curvature=((50.0, 0.0), (100.0, 1.0 / 250.0)), n_traffic=0,
                                    ego_initial_speed=12.0, duration_s=30.0, sim_frequency=50))
    env.reset(seed=0)
    frame, sim = env.unwrapped._frame, env.unwrapped.simulator
    start = frame.boxes_to_world(env.scene.ego[None, :3])[0]
    world = Vehicle(None, start[:2].copy(), heading=start[2], speed=float(env.scene.ego[3]))
    world.LENGTH = env.config.vehicle.length
    for k in range(150):
        env.step(np.array([12.0 + 2.0 * np.sin(k / 20), 0.006 * np.sin(k / 15)]))
        applied = sim.ego.action  # highway-env's frame: y = -d, so the steering is negated
        world.act({"acceleration": applied["acceleration"], "steering": -applied["steering"]})
        for _ in range(env.config.substeps):
            world.step(1.0 / env.config.sim_frequency)
    ego = frame.boxes_to_world(env.scene.ego[None, :3])[0]
    assert env.scene.ego[0] > 150.0 and abs(env.scene.ego[1]) > 5.0  # through the bend, far off the line
    assert np.linalg.norm(ego[:2] - world.position) < 0.2
    assert abs(ego[2] - world.heading) < 0.002


def _drive(scenario: str, variant: str, agent, seed: int = 0, **overrides):
    env = make_scenario(scenario, variant, **overrides)
    agent = agent(env.config.n_lanes)
    log = run_episode(env, agent, seed)
    env.close()
    return log


def test_planner__keeps_its_lane_on_a_250_m_bend():
    log = _drive("curved-highway", "r250", lambda m: MpcAgent(n_lanes=m), n_traffic=0, duration_s=40.0)
    summary = log.summary()
    assert not log.collided and not log.off_road
    assert summary["lane_changes"] == 0 and summary["lane_keeping"] == 1.0
    assert summary["lateral_error_m"] < 0.05
    assert summary["distance_m"] > 400.0  # through the first left and right bends


def test_curved_highway__straight_variant_is_dense_highway_s_paper_traffic():
    straight = make_scenario("curved-highway", "straight")
    paper = make_scenario("dense-highway", "paper")
    straight.reset(seed=3)
    paper.reset(seed=3)
    assert np.array_equal(straight.scene.traffic, paper.scene.traffic)


def test_on_ramp__traffic_is_spawned_only_where_the_acceleration_lane_is():
    env = make_scenario("on-ramp", "main-road")
    for seed in range(5):
        env.reset(seed=seed)
        scene = env.scene
        ramp = scene.traffic[(scene.lane_map.lane_of(scene.traffic[:, 1]) == 0) & ~env.traffic_static]
        assert np.all(ramp[:, 0] <= RAMP_END_M) and np.all(ramp[:, 0] >= -60.0)


def test_on_ramp__the_ego_merges_before_the_acceleration_lane_ends():
    log = _drive("on-ramp", "merge", lambda m: MpcAgent(n_lanes=m), duration_s=40.0)
    assert log.merged and not log.collided and not log.off_road
    left = next(k for k, lane in enumerate(log.lane) if lane != 0)
    assert log.ego[left][0] < RAMP_END_M


def test_lane_drop__greedy_tendency_leaves_the_lane_before_it_ends():
    log = _drive("lane-drop", "default", lambda m: TendencyAgent(GreedyTendency(), n_lanes=m), duration_s=50.0)
    assert log.merged and not log.collided and not log.off_road
    left = next(k for k, lane in enumerate(log.lane) if lane != 0)
    assert log.ego[left][0] < DROP_END_M
    assert log.summary()["merge_success"]


def _drive_to_a_lane_end(queue_leaves_at: int, steps: int) -> np.ndarray:
    """The MPC in lane 0, which ends at 300 m (its barrier in the scene), beside a queue standing in lane 1 that
    drives off at step ``queue_leaves_at``; the ego moves along its plan's first step. (steps, 5) [s, d, heading,
    speed, rung]."""
    from conftest import make_scene

    end = 300.0
    lanes = LaneMap(n_lanes=3, extents=((-math.inf, end), (-math.inf, math.inf), (-math.inf, math.inf)))
    queue = np.array([[s, 3.5, 0.0, 0.0] for s in np.arange(230.0, 340.0, 8.0)])  # 3 m gaps: no way in
    traffic = np.vstack([[end + 0.5, 0.0, 0.0, 0.0], queue])
    sizes = [[1.0, 3.3]] + [[5.0, 2.0]] * len(queue)
    agent = MpcAgent(n_lanes=3)
    agent.reset()
    ego, control = np.array([262.0, 0.0, 0.0, 5.0]), np.array([5.0, 0.0])
    rows = []
    for k in range(steps):
        if k == queue_leaves_at:
            traffic[1:, 3] = 6.0
        decision = agent.act(make_scene(ego, traffic, control=control, time=0.1 * k, lane_map=lanes, sizes=sizes))
        states, controls = decision.plan.states, decision.plan.controls
        rows.append([*ego, int(decision.plan.rung)])
        ego, control = np.array([*states[1], controls[0, 0]]), np.array(controls[0])
        traffic[1:, 0] += 0.1 * traffic[1:, 3]
    return np.array(rows)


def test_lane_end__the_ego_waits_short_of_it_with_room_to_leave_and_leaves_once_the_next_lane_clears():
    """Beside standing traffic the ego stops at the waiting line, 20 m short of the following distance behind the
    lane's end (step.LANE_END_RUN_UP_M), not at the following distance itself: from there every plan that moves
    breaks that distance, and it never left (SUMO's queues on lane-drop and on-ramp)."""
    from tendency.planning.step import LANE_END_RUN_UP_M

    rows = _drive_to_a_lane_end(queue_leaves_at=80, steps=300)
    line = 300.0 - 5.0 - LANE_END_RUN_UP_M  # where the ego's front waits
    standing = rows[rows[:, 3] < 0.1]
    assert np.all(standing[:, 0] + 2.5 <= line + 0.5) and np.all(standing[:, 1] < 0.5)
    # once the queue moves, until its last cars have passed behind the ego, it waits at the line
    assert np.sum(np.abs(standing[:, 0] + 2.5 - line) < 0.5) >= 10
    in_lane = rows[:, 1] < 1.75
    assert rows[in_lane, 0].max() + 2.5 < 300.0 - 5.0  # left before it came within the following distance
    assert rows[-1, 1] > 3.0 and rows[-1, 0] > 300.0  # in lane 1, past the end
    assert np.all(rows[:, 4] == 0)  # every step a nominal plan


def test_lane_end__a_standing_ego_beside_the_barrier_a_little_off_its_lane_centre_drives_on():
    """The barrier's circle rows reach 0.7 m past its box: stopped 0.19 m right of lane 1's centre beside it,
    every plan broke them at its first step and the ego stood there (SUMO on-ramp). Clear of the lane that ends,
    the road's edge keeps the ego from the barrier, which takes no obstacle slot (step.beyond_edges)."""
    from conftest import make_scene

    lanes = LaneMap(n_lanes=4, extents=((-60.0, 220.0),) + ((-math.inf, math.inf),) * 3)
    barrier, size = np.array([[220.5, 0.0, 0.0, 0.0]]), [[1.0, 3.3]]
    agent = MpcAgent(n_lanes=4)
    agent.reset()
    ego, control = np.array([222.33, 3.31, -0.039, 0.0]), np.array([0.0, 0.0])
    for k in range(20):
        decision = agent.act(make_scene(ego, barrier, control=control, time=0.1 * k, lane_map=lanes, sizes=size))
        assert decision.plan.rung == 0
        states, controls = decision.plan.states, decision.plan.controls
        ego, control = np.array([*states[1], controls[0, 0]]), np.array(controls[0])
    assert ego[3] > 3.0 and abs(ego[1] - 3.5) < 0.2


def test_waiting_line__is_fixed_on_the_road_and_lifted_only_for_a_change_it_can_make():
    from conftest import make_scene

    from tendency.planning.config import PlannerConfig
    from tendency.planning.step import LANE_END_RUN_UP_M, NO_LEADER, waiting_line, waiting_line_lifted

    cfg = PlannerConfig()
    lanes = LaneMap(n_lanes=3, extents=((-math.inf, 300.0), (-math.inf, math.inf), (-math.inf, math.inf)))
    rear = 300.0 - LANE_END_RUN_UP_M
    for s, v in ((150.0, 10.0), (200.0, 8.0)):  # the same line, wherever the ego is that can stop behind it
        assert s + waiting_line(make_scene([s, 0.0, 0.0, v], lane_map=lanes), cfg) == pytest.approx(rear + 2.5)
    assert waiting_line(make_scene([260.0, 0.0, 0.0, 10.0], lane_map=lanes), cfg) == NO_LEADER  # too fast to stop
    assert waiting_line(make_scene([200.0, 3.5, 0.0, 8.0], lane_map=lanes), cfg) == NO_LEADER  # lane 1 goes on
    assert waiting_line(make_scene([200.0, 0.0, 0.0, 8.0]), cfg) == NO_LEADER  # no lane ends
    assert waiting_line_lifted(make_scene([200.0, 0.0, 0.0, 8.0], lane_map=lanes), cfg) == ()
    assert waiting_line_lifted(make_scene([270.0, 0.0, 0.0, 1.0], lane_map=lanes), cfg) == (-1, 1)  # a crawl
    assert waiting_line_lifted(make_scene([200.0, 1.2, 0.1, 8.0], lane_map=lanes), cfg) == (1,)  # over the line


def test_off_road__past_a_lane_s_end_is_off_the_road():
    env = make_scenario("lane-drop", "default", n_traffic=0)
    env.reset(seed=0)
    inside = env.scene
    beyond = type(inside)(time=0.0, ego=np.array([DROP_END_M + 5.0, 0.0, 0.0, 10.0]), traffic=inside.traffic[:0],
                          lane_map=inside.lane_map)
    assert not env.unwrapped._off_road(inside)
    assert env.unwrapped._off_road(beyond)


@pytest.mark.parametrize("settings, field", [
    (dict(lane_ends=((1, 100.0),)), "scenario.lane_ends"),
    (dict(road_curvature=((0.0, 0.05),)), "scenario.road_curvature"),
    (dict(road_curvature=((10.0, 0.0), (5.0, 0.001))), "scenario.road_curvature"),
    (dict(lane_ends=((0, 100.0),), recycle=True), "scenario.recycle"),
    (dict(lane_ends=((0, -5.0),), ego_start_lane=0, recycle=False), "scenario.ego_start_lane"),
])
def test_config__rejects_a_road_it_cannot_drive(settings, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        ScenarioConfig(**settings)


def test_curved_contact__is_judged_in_the_world_frame():
    env = make_scenario("curved-highway", "r250", n_traffic=0)
    env.reset(seed=0)
    base = env.unwrapped
    scene = env.scene
    s = 300.0  # inside the first left bend
    ego = np.array([s, 3.5, 0.0, 10.0])
    beside = np.array([[s, 0.0, 0.0, 10.0]])  # the next lane, alongside: apart in the world as on the road
    scene = type(scene)(time=0.0, ego=ego, traffic=beside, lane_map=scene.lane_map)
    ego_w, boxes_w = base._boxes(scene)
    assert ego_w[2] == pytest.approx(boxes_w[0, 2])  # both along the road's tangent
    assert np.linalg.norm(ego_w[:2] - boxes_w[0, :2]) == pytest.approx(3.5, abs=1e-3)
    assert not base._contact(scene)[0]


def test_planner__slows_for_a_bend_to_the_lateral_acceleration_it_allows():
    from tendency.planning.nmpc import CURVE_LATERAL_ACCEL

    env = make_scenario("curved-highway", "r250", n_traffic=0, duration_s=40.0, road_curvature=s_bends(60.0))
    log = run_episode(env, MpcAgent(n_lanes=3), 0)
    ego = np.array(log.ego)
    lateral_accel = ego[:, 3] ** 2 * np.abs(env.unwrapped.lane_map.curvature_at(ego[:, 0]))
    assert not log.collided and not log.off_road
    assert lateral_accel.max() <= 1.1 * CURVE_LATERAL_ACCEL
    assert ego[:, 3].max() > 14.0  # full speed on the straight before the bend


def test_emergency__a_candidate_that_would_leave_the_road_never_replaces_braking_to_the_lane_centre():
    from types import SimpleNamespace

    from tendency.planning.config import PlannerConfig
    from tendency.planning.emergency import road_excursion

    cfg = PlannerConfig()
    step = SimpleNamespace(edges=(2.0, 10.0))  # a lane that has not begun on the right: its edge is at 2 m
    inside = np.array([[0.0, 4.0, 0.0], [5.0, 3.6, -0.05], [10.0, 3.5, 0.0]])
    drifting = np.array([[0.0, 3.4, -0.05], [5.0, 3.1, -0.03], [10.0, 3.05, 0.0]])  # box 5 cm from the edge
    assert road_excursion(cfg, inside, step) <= 0.0
    assert road_excursion(cfg, drifting, step) == pytest.approx(0.075, abs=0.005)  # its second pose, heading included
