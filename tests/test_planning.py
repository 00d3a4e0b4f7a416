"""NMPC: geometry of the constraints, feasibility and clearance on hand-built scenes, the failure ladder."""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest
from conftest import make_scene

from tendency.geometry import VehicleGeometry
from tendency.planning import checks
from tendency.planning.model import bicycle_rollout
from tendency.planning.nmpc import Objective, Rung, two_circle_clearance
from tendency.planning.weights import lane_coordinate, tendency_lane_weights

GEO = VehicleGeometry()
GOLDEN = pathlib.Path(__file__).parent / "data" / "golden_plan.npz"


def plan_for(planner, scene, tendency):
    impact = planner.select(scene)
    lt = planner.lane_targets(scene, impact)
    w = tendency_lane_weights(tendency, 3, planner.config.weights.tendency_sigma)
    return planner.plan(scene, Objective(lt.target, w), impact, lt), impact


def predicted(state, steps, dt=0.1):
    t = dt * np.arange(steps + 1)
    return np.stack([state[0] + state[3] * np.cos(state[2]) * t, state[1] + state[3] * np.sin(state[2]) * t,
                     np.full_like(t, state[2])], axis=1)


# ------------------------------------------------------------------ geometry and model
def test_two_circle__catches_lengthwise_overlap_that_centre_formula_misses():
    ego, other = np.array([0.0, 0.0, 0.0]), np.array([4.5, 0.0, 0.0])  # 5 m cars, 4.5 m apart: overlapping
    centre_only = np.hypot(4.5, 0.0) - 2 * GEO.circle_radius
    assert centre_only > 0  # paper Eq. 23 on centres says "no conflict"
    assert two_circle_clearance(ego, other, GEO.circle_offset, GEO.circle_radius) < 0


def test_two_circle__covers_the_box_and_clears_adjacent_lane():
    assert GEO.circle_radius == pytest.approx(np.hypot(1.25, 1.0))
    side_by_side = two_circle_clearance([0, 0, 0], [0, 3.5, 0], GEO.circle_offset, GEO.circle_radius)
    assert side_by_side > 0  # cars in adjacent 3.5 m lanes do not conflict
    nose_to_tail = two_circle_clearance([0, 0, 0], [5.0 + 2.5, 0, 0], GEO.circle_offset, GEO.circle_radius)
    assert nose_to_tail > 0  # 2.5 m bumper gap


def test_bicycle__turn_radius_is_wheelbase_over_tan_delta():
    delta, v = 0.1, 5.0
    radius = GEO.wheelbase / np.tan(delta)
    steps = 200
    states = bicycle_rollout(np.zeros(3), np.tile([v, delta], (steps, 1)), 0.01, GEO.wheelbase)
    assert states[-1, 2] == pytest.approx(v * steps * 0.01 / radius, rel=1e-9)
    assert np.hypot(states[-1, 0], states[-1, 1] - radius) == pytest.approx(radius, rel=1e-2)


@pytest.mark.parametrize("tendency,lane", [(-1.0, 0), (0.0, 1), (1.0, 2)])
def test_tendency_weights__peak_at_the_tendency_lane(tendency, lane):
    w = tendency_lane_weights(tendency, 3)
    assert w.sum() == pytest.approx(1.0) and int(np.argmax(w)) == lane and w[lane] > 0.95


def test_tendency_weights__slide_smoothly():
    eps = np.linspace(-1, 1, 201)
    w = np.array([tendency_lane_weights(e, 3) for e in eps])
    assert np.max(np.abs(np.diff(w, axis=0))) < 0.1
    assert lane_coordinate(0.5, 3) == pytest.approx(1.5)


# ------------------------------------------------------------------ planner
def test_plan__keeps_two_circle_clearance_and_limits(planner):
    traffic = [[18, 3.5, 0, 6.0], [10, 7.0, 0, 10.0], [-12, 7.0, 0, 12.0], [25, 0.0, 0, 9.0]]
    scene = make_scene([0, 3.5, 0, 10], traffic)
    planner.reset()
    result, impact = plan_for(planner, scene, 1.0)
    assert result.rung == Rung.NOMINAL, result.failures
    cfg = planner.config
    for idx in impact.unique_indices:
        other = predicted(np.array(traffic[idx], float), cfg.horizon)
        clearance = two_circle_clearance(result.states[1:], other[1:], GEO.circle_offset, GEO.circle_radius)
        assert clearance.min() >= cfg.collision_margin - 1e-3
    dv = np.diff(np.concatenate([[10.0], result.controls[:, 0]]))
    ds = np.diff(np.concatenate([[0.0], result.controls[:, 1]]))
    assert np.all(np.abs(dv) <= cfg.accel_rate * cfg.dt + 1e-6)
    assert np.all(np.abs(ds) <= cfg.steer_rate * cfg.dt + 1e-6)
    # the front vehicle of the ego's lane (6 m/s, 13 m bumper gap) is never approached closer than d_s
    lead = predicted(np.array(traffic[0], float), cfg.horizon)
    in_lane = np.abs(result.states[:, 1] - 3.5) < 1.75
    assert np.all(lead[in_lane, 0] - result.states[in_lane, 0] >= cfg.safety_distance + GEO.length - 1e-3)
    lanes = scene.lane_map
    half = GEO.width / 2
    assert np.all((result.states[:, 1] - half >= lanes.right_edge) & (result.states[:, 1] + half <= lanes.left_edge))


@pytest.mark.parametrize("tendency,lane_d", [(1.0, 7.0), (-1.0, 0.0), (0.0, 3.5)])
def test_plan__terminal_lateral_position_follows_tendency(planner, tendency, lane_d):
    scene = make_scene([0, 3.5, 0, 10], [[80, 3.5, 0, 10.0]])
    planner.reset()
    result, _ = plan_for(planner, scene, tendency)
    assert result.rung == Rung.NOMINAL
    assert abs(result.states[-1, 1] - lane_d) < abs(3.5 - lane_d) * 0.5 + 0.3  # at least halfway there in 3 s


def test_plan__falls_back__when_infeasible(planner):
    # a stopped car 3 m ahead at 12 m/s, cars alongside in both other lanes: no plan can keep d_s
    scene = make_scene([0, 3.5, 0, 12], [[8.0, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])
    planner.reset()
    result, _ = plan_for(planner, scene, 0.0)
    assert result.rung > Rung.NOMINAL and len(result.failures) >= 1
    assert np.all(np.isfinite(result.control))
    assert result.control[0] < 12.0  # braking


def test_plan__ends_where_it_can_still_stop_behind_the_new_lanes_leader(planner):
    # Training collision of an earlier release: closing at 15 m/s on a slower leader, the nominal plan swerved
    # into the right lane and arrived too fast behind a car doing 7 m/s there; the stopping condition only
    # knew the leader of the lane the ego was in. Now the lane the plan aims at, and every lane it ends in,
    # must let it stop in time: pointed at the right lane, the planner defers the lane change and brakes in lane.
    cfg = planner.config
    scene = make_scene([0, 3.5, 0, 15], [[40.0, 3.5, 0, 8.0], [22.0, 0.0, 0, 7.0], [2.0, 7.0, 0, 15.0]])
    for tendency in (-1.0, 0.0):
        planner.reset()
        result, _ = plan_for(planner, scene, tendency)
        assert result.rung <= Rung.RETRY
        if tendency == -1.0:
            assert "lane change to 0 deferred" in result.status
            assert abs(result.states[-1, 1] - 3.5) < 0.5
        s_n, d_n = result.states[-1, 0], result.states[-1, 1]
        v_n = result.controls[-1, 0]
        gap = cfg.safety_distance + cfg.geometry.length
        t_n = cfg.horizon * cfg.dt
        for lead_s, lead_d, lead_v in ((40.0, 3.5, 8.0), (22.0, 0.0, 7.0)):
            overlaps = abs(d_n - lead_d) < 0.5 * 3.5 + 0.5 * cfg.geometry.width
            if overlaps and s_n < lead_s + lead_v * t_n + cfg.geometry.length:
                limit = lead_s + lead_v * t_n + lead_v**2 / (2 * cfg.lead_brake_decel) - gap
                assert s_n + v_n**2 / (2 * cfg.accel_rate) <= limit + 1e-3, (tendency, d_n)


def test_plan__nan_in_scene_never_reaches_the_vehicle(planner):
    scene = make_scene([0, 3.5, 0, 10], [[np.nan, 3.5, 0, 8.0]])
    planner.reset()
    impact = planner.select(scene)
    w = tendency_lane_weights(0.0, 3)
    targets = np.array([[30, 0, 0], [np.nan, 3.5, 0], [30, 7, 0]], float)
    result = planner.plan(scene, Objective(targets, w), impact, None)
    assert np.all(np.isfinite(result.control))
    assert result.rung in (Rung.RELAXED, Rung.EMERGENCY) or result.rung == Rung.NOMINAL
    assert result.control[0] <= 10.0 + 1e-9


def test_emergency_plan__brakes_at_the_emergency_rate(planner):
    planner.reset()  # no speed command of an earlier test in flight
    scene = make_scene([0, 3.9, 0.02, 10], [])
    result = planner._emergency(scene, Objective(np.zeros((3, 3)), np.ones(3) / 3), 0.0, 0, ["test"])
    assert result.rung == Rung.EMERGENCY
    np.testing.assert_allclose(np.diff(np.concatenate([[10.0], result.controls[:16, 0]])), -0.6, atol=1e-9)
    assert abs(result.states[-1, 1] - 3.5) < abs(3.9 - 3.5)  # heads back toward the lane centre


def test_emergency_plan__ramps_from_a_lower_speed_command_still_in_flight(planner):
    # With actuator delay the measured speed lags the commands: braking must go on from the last command
    # (a ramp from the measured speed would command speeds already passed, and brake at half the rate).
    from tendency.planning.emergency import emergency_plan

    scene = make_scene([0, 3.5, 0.0, 10], [])
    lagging, _, _ = emergency_plan(planner.config, scene, None, speed_command=9.4)
    np.testing.assert_allclose(lagging[:3, 0], [8.8, 8.2, 7.6], atol=1e-9)
    on_time, _, _ = emergency_plan(planner.config, scene, None, speed_command=10.0 - 1e-6)
    np.testing.assert_allclose(on_time[:3, 0], [9.4, 8.8, 8.2], atol=1e-9)  # the plant kept up: as before
    planner.reset()
    first = planner._emergency(scene, Objective(np.zeros((3, 3)), np.ones(3) / 3), 0.0, 0, ["test"])
    assert planner._speed_command == pytest.approx(first.control[0])  # remembered for the next step


def golden_scene():
    return make_scene([100.0, 3.5, 0.0, 9.0], [[118, 3.5, 0, 7.0], [110, 7.0, 0, 11.0], [88, 0.0, 0, 10.0],
                                                [135, 0.0, 0, 8.0]])


@pytest.mark.parametrize("solver, controls_atol", [("sqp", 3e-3), ("ipopt", 5e-3)])
def test_plan__matches_golden_solution(planner, solver, controls_atol):
    """Every solver against the golden plan (the SQP's): IPOPT's at its default tolerance (1e-4) stops 4.4e-3
    from it in the inputs, where the plan rides the braking-rate limit for seven steps (at 1e-8 it lands within
    6e-5); test_planning_sqp: the SQP lands within 1e-4 of the optimum."""
    from tendency.planning.nmpc import TendencyPlanner

    if solver != planner.config.solver:
        planner = TendencyPlanner(dataclasses.replace(planner.config, solver=solver))
    planner.reset()
    result, _ = plan_for(planner, golden_scene(), 0.7)
    golden = np.load(GOLDEN)
    assert result.rung == Rung.NOMINAL
    np.testing.assert_allclose(result.states, golden["states"], atol=2e-2)
    np.testing.assert_allclose(result.controls, golden["controls"], atol=controls_atol)


def test_emergency_plan__straightens_up_before_leaving_the_road(planner):
    """Taken over mid-swerve (heading 0.25 rad, wheels 0.18 rad left, near the left lane), it stays on the road."""
    scene = make_scene([0, 5.6, 0.25, 9.5], [], control=[9.5, 0.18])
    planner.reset()
    result = planner._emergency(scene, Objective(np.zeros((3, 3)), np.ones(3) / 3), 0.0, 0, ["test"])
    half_extent = 0.5 * GEO.length * np.abs(np.sin(result.states[:, 2])) + 0.5 * GEO.width * np.cos(result.states[:, 2])
    assert np.all(result.states[:, 1] + half_extent <= scene.lane_map.left_edge)
    assert abs(result.states[-1, 2]) < 0.05


def test_greedy_tendency__points_at_the_interaction_models_most_open_neighbour(planner):
    """Right lane: a close but fast leader; left: a far but crawling one; own lane: slow. Greedy goes right."""
    from tendency.agents import GreedyTendency, TendencyAgent

    scene = make_scene([0, 3.5, 0, 8], [[30, 0.0, 0, 12], [60, 7.0, 0, 3], [20, 3.5, 0, 6]])
    agent = TendencyAgent(GreedyTendency(), planner=planner)
    impact = planner.select(scene)
    assert agent.tendency_for(scene, impact, planner.lane_targets(scene, impact)) == -1.0
    decision = agent.act(scene)
    assert decision.tendency == -1.0 and np.all(np.isfinite(decision.control))


def _emergency_for(planner, scene):
    impact = planner.select(scene)
    lt = planner.lane_targets(scene, impact)
    objective = Objective(lt.target, tendency_lane_weights(0.0, 3))
    step = planner.step_data(scene, objective, impact)
    planner.reset()  # no speed command of an earlier test in flight
    return planner._emergency(scene, objective, 0.0, 0, ["test"], step)


def test_emergency_plan__does_not_brake_into_a_car_closing_in_from_behind(planner):
    """A car behind-right steering sharply into the ego's lane (as highway-env traffic does): braking would
    put the ego's tail in its path; holding the speed keeps clear."""
    scene = make_scene([0, 7.0, 0, 8], [[-5.0, 4.0, 0.6, 7.0]])
    result = _emergency_for(planner, scene)
    assert result.status in ("emergency (hold)", "emergency (accelerate)")
    assert result.controls[0, 0] >= 8.0


def test_emergency_plan__keeps_its_offset_from_a_car_merging_in_from_the_lane_centres_side(planner):
    """The ego sits 0.7 m right of its lane centre; a car alongside-ahead in the left lane is changing into the
    ego's lane (the NGSIM US-101 case): braking back to the lane centre steers into its rear side, braking
    where the ego is lets it pass in front."""
    scene = make_scene([0, 2.8, 0, 16.5], [[1.5, 6.7, -0.065, 14.7]])
    result = _emergency_for(planner, scene)
    assert result.status == "emergency (brake, keep offset)"
    assert np.all(result.states[:, 1] < 2.85)  # never toward the merging car
    assert result.controls[0, 0] < 16.5


def test_emergency_plan__backs_out_of_a_lane_change_into_a_lane_a_car_enters_from_the_far_side(planner):
    """The ego is crossing from lane 0 into lane 1 (0.2 m past the line); a car of lane 2 alongside-ahead is
    cutting into lane 1 too (SUMO's lane changer, on the on-ramp): braking to lane 1's centre or where the ego is
    meets it; braking back into lane 0 clears it."""
    scene = make_scene([0, 1.95, 0.05, 13.4], [[2.3, 5.5, -0.2, 9.0]])
    result = _emergency_for(planner, scene)
    assert result.status == "emergency (brake, to the next lane)"
    assert np.all(result.states[:, 1] < 2.05) and result.states[-1, 1] < 1.75  # back over the line, never toward it
    assert result.controls[0, 0] < 13.4


def test_emergency_plan__does_not_evade_into_the_lane_a_car_cutting_across_is_entering():
    """highway-fast-v0 (seed 1883971893, 0.8 s in): the ego, 27 m/s, is crossing from lane 0 toward lane 1 while a
    car of lane 2, 16.6 m ahead at 17 m/s, cuts into lane 1. At constant velocity that car drives on across lane 1
    into lane 0, so lane 1 looked free and the emergency plan steered on into it; the car stopped at lane 1's
    centre and the ego's braking closed the gap to 1.4 cm. Judged against both predictions, the plan stays in lane
    0 and keeps clear of the car's settling path."""
    from tendency.collision import paired_box_distance
    from tendency.perception.scene import LaneMap
    from tendency.prediction.motion import lane_change_lateral

    from tendency.planning.config import PlannerConfig
    from tendency.planning.nmpc import TendencyPlanner

    car_size = VehicleGeometry(length=5.0, width=2.0, wheelbase=2.7)  # highway-env's vehicle, the ego's too
    planner = TendencyPlanner(PlannerConfig(geometry=car_size, emergency_decel=5.0, max_speed=30.0,
                                            desired_speed=30.0))
    lanes = LaneMap(n_lanes=3, lane_width=4.0, right_edge=-2.0)
    car = np.array([16.62, 7.0, -0.2685, 16.91])
    scene = make_scene([0, 1.025, 0.0913, 27.4], [car, [40.6, 7.51, -0.012, 18.3]], control=[27.4, 0.0351],
                       lane_map=lanes, sizes=[[5.0, 2.0]] * 2)
    result = _emergency_for(planner, scene)
    assert result.status != "emergency (brake, to the next lane)"
    assert result.controls[0, 0] < 27.4
    assert np.max(result.states[:, 1]) < 1.75 and result.states[-1, 1] < 1.25  # turns back short of the line at 2 m
    t = planner.config.dt * np.arange(1, planner.config.horizon + 1)
    d, heading = lane_change_lateral(car, t, lanes)
    settling = np.stack([car[0] + car[3] * np.cos(car[2]) * t, d, heading], axis=1)
    gaps = paired_box_distance(result.states[1:], settling, [5.0, 2.0], [5.0, 2.0])
    assert np.min(gaps) > 0.5


def test_emergency_plan__does_not_hold_an_offset_inside_the_road_margin_for_clearance_alone(planner):
    """The ego sits 0.7 m right of its lane centre, its box inside the road margin of the right edge, a car alongside
    in the next lane, no contact predicted either way. Keeping the offset keeps more clearance to that car, but held
    for several steps where the road narrows ahead (the scene knows its edges for a car length; NGSIM 11_1, vehicle
    9) it left the road: braking toward the lane centre steers away from the edge."""
    scene = make_scene([0, -0.7, 0.0, 15.0], [[0.5, 3.0, 0.0, 15.0]])
    result = _emergency_for(planner, scene)
    assert result.status == "emergency (brake)"
    assert result.states[-1, 1] > -0.2 and result.controls[0, 0] < 15.0


def test_emergency_plan__keeps_its_offset_from_a_car_alongside_that_drifts_toward_its_lane(planner):
    """Reactive NGSIM replay (window 18_1, vehicle 7): a slower car ahead-left in the next lane drifts toward the
    ego's lane at 0.23 m/s. Settling on the ego's lane (the other lateral prediction) it meets every candidate, so
    that prediction does not tell them apart; at constant velocity none meets it and keeping the offset keeps more
    clearance. Judged at the nearer of the two, braking to the lane centre steered toward the car (4.6 cm)."""
    scene = make_scene([0, 3.1, -0.035, 10.66], [[4.75, 6.2, -0.05, 4.56]])
    result = _emergency_for(planner, scene)
    assert result.status == "emergency (brake, keep offset)"
    assert np.all(result.states[:, 1] < 3.15)  # never toward the car


def test_emergency_plan__brakes_for_a_threat_ahead(planner):
    scene = make_scene([0, 3.5, 0, 10], [[9.0, 3.5, 0.0, 0.0]])  # stopped car 4 m ahead (bumper gap)
    result = _emergency_for(planner, scene)
    assert result.status == "emergency (brake)" and result.controls[0, 0] < 10.0
    # without a usable prediction (e.g. the exception path) it brakes too
    assert planner._emergency(scene, Objective(np.zeros((3, 3)), np.ones(3) / 3), 0.0, 0, [], None).status \
        == "emergency (brake)"


def test_planner_config__along_road_margin_must_not_undercut_the_sideways_one():
    from tendency.errors import ConfigError
    from tendency.planning.config import PlannerConfig

    with pytest.raises(ConfigError, match="planner.collision_margin_along"):
        PlannerConfig(collision_margin=0.5, collision_margin_along=0.2)


def test_step_data__is_what_the_parameter_vector_packs(planner):
    scene = golden_scene()
    impact = planner.select(scene)
    lt = planner.lane_targets(scene, impact)
    step = planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.7, 3)), impact)
    L = planner.layout
    assert step.p.shape == (L.np,)
    for name, value in (("x0", step.x0), ("u_prev", step.u_prev), ("obst", step.obstacles.ravel()),
                        ("lead_s", step.lead_s), ("lead_stop", step.lead_stop), ("targets", step.targets.ravel()),
                        ("weights", step.objective.weights), ("edges", step.edges), ("lane_d", [step.lane_d])):
        np.testing.assert_array_equal(step.p[L.p_slices[name]], value, err_msg=name)
    assert step.x0[0] == 0.0 and step.s0 == 100.0 and step.targets[1, 0] == lt.target[1, 0] - 100.0
    # each lane's leader at the end of the 3 s horizon, relative to the ego: right (135 m, 8 m/s), own (118 m,
    # 7 m/s), left (110 m, 11 m/s)
    np.testing.assert_allclose(step.leader_s_end, [35.0 + 8.0 * 3.0, 18.0 + 7.0 * 3.0, 10.0 + 11.0 * 3.0])
    assert step.lead_s[-1] == pytest.approx(18.0 + 7.0 * 3.0)
    np.testing.assert_allclose(step.lead_stop, step.lead_s + 7.0**2 / (2 * planner.config.lead_brake_decel))
    keep = step.with_objective(Objective(lt.target, np.array([0.0, 1.0, 0.0])), planner.config)
    np.testing.assert_array_equal(keep.obstacles, step.obstacles)
    np.testing.assert_array_equal(keep.p[L.p_slices["weights"]], [0.0, 1.0, 0.0])


def test_step_data__target_lane_rows_and_the_checks_of_lane_changes(planner):
    from tendency.planning.step import NO_LEADER

    cfg, L = planner.config, planner.layout
    gap = cfg.safety_distance + cfg.geometry.length
    scene = make_scene([0, 3.5, 0, 15], [[22.0, 0.0, 0, 7.0]])  # a slow car 22 m ahead in the right lane
    impact = planner.select(scene)
    targets = planner.lane_targets(scene, impact).target
    step = planner.step_data(scene, Objective(targets, np.array([1.0, 0.0, 0.0])), impact)
    limit = 22.0 + 7.0 * 3.0 + 7.0**2 / (2 * cfg.lead_brake_decel) - gap
    assert step.target_lane == 0
    assert step.p[L.p_slices["target_stop"]][0] == pytest.approx(limit)
    np.testing.assert_allclose(step.p[L.p_slices["target_lead_s"]], 22.0 + 7.0 * 0.1 * np.arange(1, 31))
    assert not checks.target_enterable(step, cfg)  # 15 m/s onto a car doing 7 m/s 22 m ahead: not with moderate braking
    own = step.with_objective(Objective(targets, np.array([0.0, 1.0, 0.0])), cfg)
    assert checks.target_enterable(own, cfg) and own.p[L.p_slices["target_stop"]][0] == NO_LEADER
    # the check of a solution: ending in the right lane at 12 m/s is too fast; staying, or passing the car, is not
    end = np.zeros((31, 3))
    for d_end, s_end, conflict in ((0.0, 35.0, 0), (3.5, 35.0, None), (0.0, 50.0, None)):
        end[-1] = (s_end, d_end, 0.0)
        assert checks.terminal_conflict(step, end, 12.0, cfg) == conflict
    open_scene = make_scene([0, 3.5, 0, 12], [[60.0, 0.0, 0, 12.0]])  # the right lane's leader far and as fast
    far = planner.step_data(open_scene, Objective(targets, np.array([1.0, 0.0, 0.0])), planner.select(open_scene))
    assert checks.target_enterable(far, cfg)


def test_step_data__a_change_across_two_lanes_stays_behind_the_leader_of_the_lane_between(planner):
    """Found by the falsifier: from the right lane toward the left one, the ego cut in 10 m behind the middle
    lane's car, which then braked at 8.6 m/s^2. The lane-change rows hold for every lane entered on the way."""
    cfg, L = planner.config, planner.layout
    gap = cfg.safety_distance + cfg.geometry.length
    # ego in the right lane at 12 m/s; the middle lane's car 10 m ahead at 8.6 m/s; the left lane's 40 m ahead
    scene = make_scene([0, 0.0, 0, 12.0], [[10.0, 3.5, 0, 8.6], [40.0, 7.0, 0, 12.0]])
    impact = planner.select(scene)
    targets = planner.lane_targets(scene, impact).target
    step = planner.step_data(scene, Objective(targets, np.array([0.0, 0.0, 1.0])), impact)
    assert step.ego_lane == 0 and step.target_lane == 2 and step.entered_leaders() == [1, 2]
    t = 0.1 * np.arange(1, 31)
    np.testing.assert_allclose(step.p[L.p_slices["target_lead_s"]], 10.0 + 8.6 * t)  # the nearer: the middle's
    np.testing.assert_allclose(step.p[L.p_slices["target_lead_stop"]],
                               10.0 + 8.6 * t + 8.6**2 / (2 * cfg.lead_brake_decel))
    assert step.p[L.p_slices["target_stop"]][0] == pytest.approx(
        10.0 + 8.6 * 3.0 + 8.6**2 / (2 * cfg.lead_brake_decel) - gap)
    assert gap > 0 and not checks.target_enterable(step, cfg)  # it cannot stop behind a hard brake of the middle car
    # the left lane alone would have let it in; so does the middle lane once its car is far ahead
    assert step.with_objective(Objective(targets, np.array([0.0, 1.0, 0.0])), cfg).entered_leaders() == [1]
    open_scene = make_scene([0, 0.0, 0, 12.0], [[60.0, 3.5, 0, 12.0], [40.0, 7.0, 0, 12.0]])
    far = planner.step_data(open_scene, Objective(targets, np.array([0.0, 0.0, 1.0])), planner.select(open_scene))
    assert far.entered_leaders() == [1, 2] and checks.target_enterable(far, cfg)
    # the NLP's every-step rows keep a change that goes ahead able to stop behind the middle car at every step
    # (20 m ahead: enterable; without those rows the plan's stopping points ran up to 18 m past that car's)
    scene = make_scene([0, 0.0, 0, 12.0], [[20.0, 3.5, 0, 8.6], [60.0, 7.0, 0, 14.0]])
    impact = planner.select(scene)
    objective = Objective(planner.lane_targets(scene, impact).target, np.array([0.0, 0.0, 1.0]))
    assert checks.target_enterable(planner.step_data(scene, objective, impact), cfg)
    planner.reset()
    plan = planner.plan(scene, objective, impact)
    planner.reset()
    assert plan.rung == Rung.NOMINAL and plan.lane_weights.tolist() == [0.0, 0.0, 1.0] and plan.states[-1, 1] > 5.0
    stop = plan.states[1:, 0] + plan.controls[:, 0] ** 2 / (2 * cfg.emergency_decel)
    assert np.all(stop <= 20.0 + 8.6 * t + 8.6**2 / (2 * cfg.lead_brake_decel) - gap + 1e-3)


def test_step_data__a_car_cutting_in_joins_the_ego_lanes_stopping_rows(planner):
    """Found by the falsifier: a car of the next lane, sliding into the ego's lane while it braked hard, was hit
    by an ego that had only its own lane's leader in its stopping rows. A neighbour moving toward the ego's lane
    (faster than cut_in_lateral_speed sideways) is a leader from the step its predicted box enters that lane."""
    import math

    from tendency.planning.step import NO_LEADER

    cfg, L = planner.config, planner.layout
    t = 0.1 * np.arange(1, 31)
    heading = math.asin(1.5 / 9.0)  # 1.5 m/s sideways at 9 m/s

    def step_for(neighbour_d, neighbour_heading):
        scene = make_scene([0, 7.0, 0, 12.0], [[10.0, neighbour_d, neighbour_heading, 9.0]])  # ego: left lane
        impact = planner.select(scene)
        return planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                                  np.array([0.0, 0.0, 1.0])), impact)

    quiet = step_for(3.5, 0.0)  # the middle lane's car keeps its lane: the ego's lane has no leader
    assert np.all(quiet.lead_stop >= NO_LEADER) and np.all(quiet.p[L.p_slices["lead_stop"]] >= NO_LEADER)
    merging = step_for(3.5, heading)  # it moves toward the ego's lane
    enters = np.abs(merging.obstacles[:, :, 1] - 7.0).min(axis=0) < 1.75 + 1.0  # roughly where its box enters
    first = int(np.argmax(merging.lead_stop < NO_LEADER))
    assert 0 < first < 30 and np.all(merging.lead_stop[first:] < NO_LEADER) and enters[first:].all()
    along = 9.0 * math.cos(heading)
    np.testing.assert_allclose(merging.lead_stop[first:], 10.0 + along * t[first:] + 9.0**2 / (2 * cfg.lead_brake_decel))
    np.testing.assert_array_equal(merging.p[L.p_slices["lead_stop"]], merging.lead_stop)
    assert checks.braking_stop_gap(merging, cfg) < checks.braking_stop_gap(quiet, cfg) == float("inf")
    away = step_for(3.5, -heading)  # moving away, or too slowly sideways: not a leader
    slow = step_for(3.5, math.asin(0.3 / 9.0))
    assert np.all(away.lead_stop >= NO_LEADER) and np.all(slow.lead_stop >= NO_LEADER)
    off = dataclasses.replace(cfg, cut_in_lateral_speed=None)
    scene = make_scene([0, 7.0, 0, 12.0], [[10.0, 3.5, heading, 9.0]])
    impact = planner.select(scene)
    from tendency.planning.step import StepData

    unguarded = StepData.build(off, L, scene, Objective(planner.lane_targets(scene, impact).target,
                                                          np.array([0.0, 0.0, 1.0])), impact)
    assert np.all(unguarded.lead_stop >= NO_LEADER)


def test_step_data__a_plan_may_not_move_slow_in_front_of_another_lanes_faster_follower(planner):
    cfg = planner.config

    def plan(speed, d_end, d_start=3.5, s_start=0.0):  # straight ahead at ``speed``, sideways at a constant rate
        t = 0.1 * np.arange(31)
        states = np.stack([s_start + speed * t, d_start + (d_end - d_start) * t / 3.0, np.zeros(31)], axis=1)
        return states, np.full(30, speed)

    # a car 15 m behind in the right lane doing 14 m/s; the ego at 8 m/s in the middle lane
    scene = make_scene([0, 3.5, 0, 8], [[-15.0, 0.0, 0, 14.0]])
    impact = planner.select(scene)
    targets = planner.lane_targets(scene, impact).target
    step = planner.step_data(scene, Objective(targets, np.array([1.0, 0.0, 0.0])), impact)
    assert step.follower_v[0].tolist() == [14.0] and step.follower_v[1].size == step.follower_v[2].size == 0
    np.testing.assert_allclose(step.follower_front[0][0, -1], -15.0 + 0.5 * cfg.geometry.length + 14.0 * 3.0)
    assert checks.follower_conflict(step, *plan(8.0, 0.0), cfg) == 0  # into the right lane at 8 m/s: no
    assert checks.follower_conflict(step, *plan(8.0, 3.5), cfg) is None  # staying: yes
    assert checks.follower_conflict(step, *plan(14.0, 0.0), cfg) is None  # as fast as the follower, 12 m ahead of it: yes
    assert checks.follower_conflict(step, *plan(8.0, 0.0, s_start=30.0), cfg) is None  # far ahead of it: yes
    # a plan that starts on the lane line already overlaps the right lane: left to the circles
    on_line = make_scene([0, 2.2, 0, 8], [[-15.0, 0.0, 0, 14.0]])
    line_step = planner.step_data(on_line, Objective(targets, np.array([1.0, 0.0, 0.0])), planner.select(on_line))
    assert checks.follower_conflict(line_step, *plan(8.0, 0.0, d_start=2.2), cfg) is None
    # a slow car straddling the lane line in front of the fast one hides it from the selection, not from the check
    hidden = make_scene([0, 3.5, 0, 8], [[-4.0, 1.8, 0, 2.0], [-15.0, 0.0, 0, 14.0]])
    hidden_impact = planner.select(hidden)
    assert hidden_impact.rear_index[0] == 0
    hidden_step = planner.step_data(hidden, Objective(targets, np.array([1.0, 0.0, 0.0])), hidden_impact)
    assert checks.follower_conflict(hidden_step, *plan(8.0, 0.0, s_start=6.0), cfg) == 0
    # the ego's box ending 1.5 cm short of the right lane's line: steering back toward its lane's centre swings the
    # rear corner over the line by less than LANE_ENTRY_SLIVER_M (not an entry); a plan into the lane is one
    half_width = 0.5 * cfg.geometry.width
    d_near = 1.75 + half_width + 0.015
    near = make_scene([0, d_near, 0, 8], [[-15.0, 0.0, 0, 14.0]])
    near_step = planner.step_data(near, Objective(targets, np.array([0.0, 1.0, 0.0])), planner.select(near))
    back, speeds = plan(8.0, 3.5, d_start=d_near)
    back[1:, 2] = 0.06  # yawed toward the lane's centre: the rear corner 0.15 m to the right of the box's side
    assert checks.follower_conflict(near_step, back, speeds, cfg) is None
    assert checks.follower_conflict(near_step, *plan(8.0, 0.0, d_start=d_near), cfg) == 0
    # the same car as the ego's own follower is left to the circles and the follower's braking
    own = make_scene([0, 3.5, 0, 8], [[-15.0, 3.5, 0, 14.0]])
    own_step = planner.step_data(own, Objective(targets, np.array([0.0, 1.0, 0.0])), planner.select(own))
    assert checks.follower_conflict(own_step, *plan(8.0, 3.5), cfg) is None


def test_step_data__a_plan_that_leaves_its_lane_is_checked_against_the_follower_there(planner):
    cfg = planner.config
    # the ego at 6 m/s in the middle lane, its own follower 12 m behind at 14 m/s: left out of the NLP
    scene = make_scene([0, 3.5, 0, 6], [[-12.0, 3.5, 0, 14.0]])
    impact = planner.select(scene)
    step = planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                              np.array([1.0, 0.0, 0.0])), impact)
    assert np.all(step.obstacles[:, :, 0] == -300.0)  # no circle slot for it
    np.testing.assert_allclose(step.own_follower[-1], [-12.0 + 14.0 * 3.0, 3.5, 0.0])
    t = 0.1 * np.arange(31)
    half_lane = 0.5 * step.lane_widths[1]
    stay = np.stack([6.0 * t, np.full(31, 3.5), np.zeros(31)], axis=1)
    leave = np.stack([6.0 * t, 3.5 - 3.5 * t / 3.0, np.zeros(31)], axis=1)
    assert checks.lane_excursion(step, stay, cfg) == pytest.approx(0.5 * cfg.geometry.width - half_lane)
    assert checks.lane_excursion(step, leave, cfg) > 1.0
    # leaving at 6 m/s, the follower's prediction reaches the ego's box before it is out of the lane
    assert checks.own_follower_clearance(step, leave, cfg) == 0.0
    fast = np.stack([14.0 * t, 3.5 - 3.5 * t / 3.0, np.zeros(31)], axis=1)  # as fast as it: it stays behind
    assert checks.own_follower_clearance(step, fast, cfg) > 5.0
    no_follower = make_scene([0, 3.5, 0, 6], [])
    lone = planner.step_data(no_follower, step.objective, planner.select(no_follower))
    assert lone.own_follower is None and checks.own_follower_clearance(lone, leave, cfg) == np.inf


def test_relaxed_rung__a_plan_that_gives_up_the_following_distance_must_keep_a_stopping_gap(planner):
    from tendency.planning.nlp import SolveAttempt

    # the default (every-step stopping rows) answers the scene below with the emergency plan before any rung: the
    # ego cannot stop behind the leader braking hard even braking at the rate limit
    scene = make_scene([0, 3.5, 0, 10], [[9.0, 3.5, 0, 6.0]])
    impact = planner.select(scene)
    planner.reset()
    first = planner.plan(scene, Objective(planner.lane_targets(scene, impact).target, np.array([0.0, 1.0, 0.0])),
                         impact)
    assert first.rung == Rung.EMERGENCY and first.iterations == 0
    assert first.failures == ("nominal:stopping distance behind the leader unreachable (pre-check)",)
    # the relaxed rung's own checks, with stopping rows at the end of the plan only (configs/stopping_rows_terminal.yaml)
    planner = type(planner)(dataclasses.replace(planner.config, stopping_rows="terminal", lead_brake_decel=6.0))
    cfg, L = planner.config, planner.layout
    # 10 m/s, a slower car 9 m ahead (4.5 m bumper to bumper): following unreachable; braking at the NLP's
    # 3 m/s^2 stays clear of its predicted path, but the ego could not stop behind it should it brake hard
    scene = make_scene([0, 3.5, 0, 10], [[9.0, 3.5, 0, 6.0]])
    impact = planner.select(scene)
    step = planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                              np.array([0.0, 1.0, 0.0])), impact)
    assert not checks.following_reachable(step, cfg)
    # no plan of the NLP can keep the gap (braking at the rate limit keeps the largest): the pre-check sees it
    # and the emergency plan answers without a relaxed solve
    assert checks.braking_stop_gap(step, cfg) < cfg.relaxed_min_stop_gap
    planner.reset()
    result = planner.plan(scene, step.objective, impact)
    assert result.rung == Rung.EMERGENCY and result.iterations == 0, result.failures
    assert any(f.startswith("relaxed:stopping gap") and "unreachable (pre-check" in f for f in result.failures)
    # the relaxed rung's own check turns down the same plan after the solve (the pre-check only saves the solve)
    from tendency.planning.hot_start import hot_starts
    attempt = planner._attempt(planner._relaxed, hot_starts(cfg, L, step, None, None)[0], step, False)
    assert not attempt.ok and "stopping gap" in attempt.status and "below the minimum" in attempt.status
    # the check is what turned it down: without it the relaxed plan is accepted (given the work it takes: its
    # first QP starts cold and takes more daqp iterations than the default step budget allows, where the
    # emergency plan answers instead)
    loose = type(planner)(dataclasses.replace(cfg, relaxed_min_stop_gap=None, step_iterations=None))
    accepted = loose.plan(scene, step.objective, impact)
    assert accepted.rung == Rung.RELAXED
    held = accepted.states.copy()
    held[:, 0] -= step.s0
    assert checks.stop_gap(step, held, accepted.controls[:, 0], cfg) < cfg.relaxed_min_stop_gap
    # the gap is the every-step stopping rows' without d_s: bumper to bumper behind the leader's hard stop
    still = np.zeros((L.N + 1, 3))
    lead_stop = 9.0 + 6.0 * 0.1 * np.arange(1, L.N + 1) + 6.0**2 / (2 * cfg.lead_brake_decel) - cfg.geometry.length
    assert checks.stop_gap(step, still, np.zeros(L.N), cfg) == pytest.approx(lead_stop.min())
    assert SolveAttempt(ok=True, z=np.zeros(L.nx), status="", iterations=0, cost=0.0, lam_g=np.zeros(0),
                        lam_x=np.zeros(0)).follow_slack == 0.0


# ------------------------------------------------------------------ each vehicle's own size
def test_obstacle_circles__are_the_shared_constants_for_a_car_and_stretch_for_a_truck(planner):
    from tendency.planning.step import obstacle_circles

    cfg = planner.config
    r_min = 2 * GEO.circle_radius + cfg.collision_margin
    car, truck = obstacle_circles(np.array([[GEO.length, GEO.width], [16.0, 2.5]]), cfg)
    assert car.tolist() == [GEO.circle_offset, r_min / (2 * GEO.circle_radius + cfg.collision_margin_along), 1.0]
    offset, along, scale = truck
    assert offset == 4.0
    # sideways the truck needs only a little more room than a car (adjacent 3.5 m lanes stay passable) ...
    lateral = r_min / np.sqrt(scale)
    assert r_min < lateral < 3.5
    # ... lengthwise far more: its circle pairs reach ~ a + R_e + margin_along from each circle centre
    assert lateral / along > 2 * (2 * GEO.circle_radius + cfg.collision_margin_along)
    # the stretched ellipse contains every corner of the truck's half box grown by the ego circle's radius
    # (so a circle pair that meets the row cannot touch the box): check the box's corners, radius included
    a, b = lateral / along - GEO.circle_radius - cfg.collision_margin_along, lateral - GEO.circle_radius - cfg.collision_margin
    assert (4.0 / a) ** 2 + (1.25 / b) ** 2 == pytest.approx(1.0)


def test_plan__keeps_a_truck_s_own_box_clear_and_passes_it_in_the_next_lane(planner):
    from tendency.planning.step import obstacle_circles

    cfg = planner.config
    # a slow 16 m x 2.5 m truck ahead in the left lane, the ego's lane free: the ego passes it alongside
    traffic = [[20.0, 7.0, 0.0, 6.0]]
    scene = make_scene([0, 3.5, 0, 12], traffic, sizes=[[16.0, 2.5]])
    impact = planner.select(scene)
    step = planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                              tendency_lane_weights(0.0, 3)), impact)
    slot = int(np.flatnonzero(step.obstacle_size[:, 0] == 16.0)[0])
    np.testing.assert_array_equal(step.obstacle_size[slot], [16.0, 2.5])
    packed = step.p[planner.layout.p_slices["obst_circles"]].reshape(-1, 3)
    np.testing.assert_array_equal(packed[slot], obstacle_circles(step.obstacle_size[slot:slot + 1], cfg)[0])
    planner.reset()
    result, _ = plan_for(planner, scene, 0.0)
    assert result.rung == Rung.NOMINAL, result.failures
    assert result.states[-1, 0] > 20.0 + 6.0 * 3.0  # passes alongside the truck's centre
    rel = result.states.copy()
    rel[:, 0] -= scene.ego[0]
    assert checks.box_clearance(step, rel, cfg) > 0.3  # the truck's own box, not a car's, stays clear


def test_following_rows__keep_d_s_to_a_long_leader_s_rear_bumper(planner):
    cfg = planner.config
    # a 16 m truck ahead in the ego's lane, its centre 30 m ahead: its rear bumper is 22 m ahead, 19.5 m from the
    # ego's front; the rows must see a car whose rear bumper is there (centre 5.5 m closer than the truck's)
    scene = make_scene([0, 3.5, 0, 8], [[30.0, 3.5, 0.0, 8.0]], sizes=[[16.0, 2.5]])
    impact = planner.select(scene)
    step = planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                              tendency_lane_weights(0.0, 3)), impact)
    assert step.lead_s[0] == pytest.approx(30.0 - 5.5 + 0.8)
    planner.reset()
    result, _ = plan_for(planner, scene, 0.0)
    lead_rear = 30.0 - 8.0 + 8.0 * cfg.dt * np.arange(cfg.horizon + 1)
    ego_front = result.states[:, 0] + GEO.length / 2
    assert np.all(lead_rear - ego_front >= cfg.safety_distance - 1e-3)


# ------------------------------------------------------------------ bounded worst case
def _all_rungs_infeasible_scene():
    # closing at 12 m/s on a stopped car 1.5 m from the bumper, cars alongside on both sides: no hard plan keeps
    # the following distance or the circles, and the relaxed plan cannot keep the exact boxes apart either
    return make_scene([0, 3.5, 0, 12], [[6.5, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])


def test_worst_case_path__ends_in_the_emergency_plan_within_the_iteration_caps(planner):
    cfg = planner.config
    planner.reset()
    result, _ = plan_for(planner, _all_rungs_infeasible_scene(), 0.0)
    assert result.rung == Rung.EMERGENCY and np.all(np.isfinite(result.control))
    assert result.control[0] < 12.0  # brakes
    assert result.iterations <= cfg.max_iter + cfg.max_iter_retry + cfg.max_iter_relaxed


def test_step_budget__stops_every_rung_at_its_share_and_logs_it():
    import dataclasses

    from tendency.planning.config import PlannerConfig
    from tendency.planning.nmpc import TendencyPlanner

    for clock in ("cpu", "wall"):
        # far below one solve: out of time (without the stopping-gap check, whose pre-check would answer this
        # scene before any relaxed solve)
        cfg = PlannerConfig(step_budget_ms=1.0, step_budget_clock=clock, relaxed_min_stop_gap=None,
                            stopping_rows="terminal", lead_brake_decel=6.0)  # every-step rows: the same pre-check
        budgeted = TendencyPlanner(cfg)
        result, _ = plan_for(budgeted, _all_rungs_infeasible_scene(), 0.0)
        assert result.rung == Rung.EMERGENCY and np.all(np.isfinite(result.control)) and result.control[0] < 12.0
        assert any("time budget" in f for f in result.failures), result.failures
        # the solver looks at the clock between iterations: a handful, not the iteration caps
        assert result.iterations <= 3 * 3
    # an easy scene still gets its nominal plan once the budget fits a solve
    easy = TendencyPlanner(dataclasses.replace(cfg, step_budget_ms=5000.0))
    ok, _ = plan_for(easy, make_scene([0, 3.5, 0, 10], [[80, 3.5, 0, 10.0]]), 0.0)
    assert ok.rung == Rung.NOMINAL and not ok.failures


def test_step_budget__leaves_the_golden_plan_alone_when_it_does_not_fire():
    from tendency.planning.config import PlannerConfig
    from tendency.planning.nmpc import TendencyPlanner

    budgeted = TendencyPlanner(PlannerConfig(step_budget_ms=5000.0))
    result, _ = plan_for(budgeted, golden_scene(), 0.7)
    golden = np.load(GOLDEN)
    assert result.rung == Rung.NOMINAL and not result.failures
    np.testing.assert_allclose(result.states, golden["states"], atol=2e-2)
    np.testing.assert_allclose(result.controls, golden["controls"], atol=3e-3)  # the golden plan is IPOPT's; the SQP's tolerance


def test_step_budget__must_be_positive():
    from tendency.errors import ConfigError
    from tendency.planning.config import PlannerConfig

    with pytest.raises(ConfigError, match="planner.step_budget_ms"):
        PlannerConfig(step_budget_ms=0.0)
    with pytest.raises(ConfigError, match="planner.step_budget_clock.*allowed: cpu, wall"):
        PlannerConfig(step_budget_ms=25.0, step_budget_clock="gps")


def test_step_data__a_car_riding_on_the_lane_line_behind_is_constrained_not_left_to_brake(planner):
    # Replay of recorded traffic: a 7.5 m x 2.4 m truck centred in the left lane but 0.4 m over the line passes
    # the ego at 14 m/s. It is the nearest vehicle behind in both lanes; as the ego lane's "follower" it was left
    # out of the constraints, and the plans steered into its side. Only a follower centred in the ego's lane is.
    cfg = planner.config
    truck = [-6.0, 7.0 - 1.0, 0.0, 14.0]  # 1 m right of the left lane's centre: 0.45 m over the line
    car = [-3.0, 7.0 + 0.8, 0.0, 14.0]  # nearer behind in the left lane: the left lane's follower
    scene = make_scene([0, 3.5, 0, 7], [truck, car], sizes=[[7.5, 2.4], [5.0, 2.0]])
    impact = planner.select(scene)
    # the truck is selected only as the ego lane's follower (it overlaps the lane) ...
    assert impact.rear_index[1] == 0 and impact.rear_index[2] == 1
    step = planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                              tendency_lane_weights(1.0, 3)), impact)
    assert np.any(step.obstacle_size[:, 0] == 7.5)  # ... and constrained all the same
    planner.reset()
    result, _ = plan_for(planner, scene, 1.0)  # even pointed at the left lane, it does not steer into the truck
    rel = result.states.copy()
    rel[:, 0] -= scene.ego[0]
    assert checks.box_clearance(step, rel, cfg) > 0.25  # 0.3 m between the boxes with the ego on its lane centre
    # a genuine follower in the ego's own lane is still left to brake for the ego
    own = make_scene([0, 3.5, 0, 7], [[-8.0, 3.5, 0.0, 14.0]])
    own_step = planner.step_data(own, Objective(planner.lane_targets(own, planner.select(own)).target,
                                                tendency_lane_weights(0.0, 3)), planner.select(own))
    assert np.all(own_step.obstacles[:, :, 0] == -300.0)


def test_stopping_rows_every_step__keep_a_gap_the_emergency_brake_can_stop_in():
    from tendency.errors import ConfigError
    from tendency.planning.config import PlannerConfig
    from tendency.planning.nmpc import TendencyPlanner

    cfg = PlannerConfig(stopping_rows="every-step", lead_brake_decel=9.0)
    rss = TendencyPlanner(cfg)
    # closing at 12 m/s on a leader doing 10 m/s, 30 m ahead: the plan may close in, but never nearer than the
    # ego braking at 6 m/s^2 can stop behind the leader braking at 9 m/s^2
    scene = make_scene([0, 3.5, 0, 12], [[30.0, 3.5, 0, 10.0]])
    result, _ = plan_for(rss, scene, 0.0)
    assert result.rung == Rung.NOMINAL, result.failures
    gap = cfg.safety_distance + cfg.geometry.length
    lead_s = 30.0 + 10.0 * cfg.dt * np.arange(1, cfg.horizon + 1)
    v = result.controls[:, 0]
    stop_ego = result.states[1:, 0] + v**2 / (2 * cfg.emergency_decel)
    assert np.all(stop_ego <= lead_s + 10.0**2 / (2 * 9.0) - gap + 1e-3)
    with pytest.raises(ConfigError, match="planner.stopping_rows"):
        PlannerConfig(stopping_rows="sometimes")


def test_clearance_profile__pruned_pairs_give_every_pair_s_minimum_bit_for_bit(planner):
    """The profile tests exactly only the pairs whose circle bounds allow them to be a step's nearest: the result
    equals the exact distance of every pair, minimised, on plans through, beside and far from the traffic (a
    truck among them), for several plans at once."""
    from tendency.collision import paired_box_distance

    cfg = planner.config
    traffic = [[12.0, 3.5, 0.0, 8.0], [4.0, 7.0, 0.05, 11.0], [-6.0, 0.2, -0.02, 13.0], [30.0, 7.2, 0.0, 6.0]]
    scene = make_scene([0, 3.5, 0, 12], traffic, sizes=[[4.5, 2.0], [16.0, 2.5], [4.5, 2.0], [7.5, 2.4]])
    impact = planner.select(scene)
    step = planner.step_data(scene, Objective(planner.lane_targets(scene, impact).target,
                                              tendency_lane_weights(0.0, 3)), impact)
    rng = np.random.default_rng(3)
    n = cfg.horizon
    plans = []
    for speed, steer in [(12.0, 0.0), (8.0, 0.03), (15.0, -0.04), (0.5, 0.0), (20.0, 0.08), (11.0, -0.01)]:
        controls = np.column_stack([np.full(n, speed) + rng.normal(0, 0.5, n), np.full(n, steer)])
        plans.append(bicycle_rollout(np.array([0.0, 3.5 + rng.normal(0, 1.0), 0.0]), controls, cfg.dt, GEO.wheelbase))
    plans = np.stack(plans)
    K = step.obstacles.shape[0]
    ego = np.repeat(plans[:, 1:, None, :], K, axis=2).reshape(-1, 3)
    others = np.broadcast_to(step.obstacles.transpose(1, 0, 2), (len(plans), n, K, 3)).reshape(-1, 3)
    sizes = np.broadcast_to(step.obstacle_size, (len(plans), n, K, 2)).reshape(-1, 2)
    every_pair = paired_box_distance(ego, others, [GEO.length, GEO.width], sizes).reshape(len(plans), n, K).min(-1)
    profile = checks.clearance_profile(step, plans, cfg)
    np.testing.assert_array_equal(profile, every_pair)
    assert np.min(profile) == 0.0 and np.max(profile) > 1.0  # some plans touch traffic, some keep clear of it
    for plan, expected in zip(plans, every_pair):
        np.testing.assert_array_equal(checks.clearance_profile(step, plan, cfg), expected)
        assert checks.box_clearance(step, plan, cfg) == float(np.min(expected))
    nan_plan = plans[0].copy()
    nan_plan[5, 1] = np.nan  # a NaN state counts as touching (as every pair's exact test has it), never as clear
    assert checks.clearance_profile(step, nan_plan, cfg)[4] == 0.0


def test_emergency_plan__brakes_when_closer_behind_the_leader_than_the_stopping_rule_allows(planner):
    """The ego 2 m behind a leader that is (still) faster, a car in the next lane 20 m behind: holding the speed
    keeps more clearance to the traffic predicted at constant speed than braking does (the car behind closes in),
    and no candidate meets anything in the horizon, but that prediction leaves out the leader's braking: the
    emergency plan brakes (a SUMO leader braking at 5 m/s^2 met an ego that had held 14-18 m/s 1-5 m behind it)."""
    from tendency.planning.emergency import leader_too_close

    scene = make_scene([0, 3.5, 0, 14.0], [[6.8, 3.5, 0.0, 16.0], [-20.0, 5.6, 0.0, 16.0]])
    impact = planner.select(scene)
    lt = planner.lane_targets(scene, impact)
    step = planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.0, 3)), impact)
    assert leader_too_close(planner.config, step)
    result = _emergency_for(planner, scene)
    assert result.status.startswith("emergency (brake") and result.controls[0, 0] < 14.0
