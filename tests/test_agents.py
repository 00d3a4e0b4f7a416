"""Agents: the committed lane (hysteresis and hold) and the lane goals of the tendency agent."""
from __future__ import annotations

import dataclasses

import numpy as np
from conftest import make_scene

from tendency.agents import TendencyAgent
from tendency.agents.planner_agents import free_road_progress, lane_goals
from tendency.planning.config import CostWeights, PlannerConfig
from tendency.planning.weights import committed_lane


def test_committed_lane__moves_only_past_the_half_way_point_plus_hysteresis():
    # three lanes: c(eps) = eps + 1; committed to the middle lane (1)
    assert committed_lane(0.75, 3, current=1, hysteresis=0.3) == 1  # c = 1.75: not past 1.8
    assert committed_lane(0.85, 3, current=1, hysteresis=0.3) == 2
    assert committed_lane(-0.85, 3, current=1, hysteresis=0.3) == 0
    assert committed_lane(0.25, 3, current=2, hysteresis=0.3) == 2  # back toward the middle needs c < 1.2
    assert committed_lane(0.15, 3, current=2, hysteresis=0.3) == 1
    assert committed_lane(-1.0, 3, current=2, hysteresis=0.3) == 0  # a full swing goes straight to the lane


def test_tendency_agent__holds_a_new_commitment_for_the_hold_time():
    cfg = PlannerConfig(weights=CostWeights(lane_commitment=0.3, lane_commitment_hold_s=2.0))
    agent = TendencyAgent(0.0, cfg)
    lanes = []
    for k, eps in enumerate([1.0, -1.0, -1.0, -1.0]):  # left at t = 0, then right at 1, 2, 3 s
        w = agent.lane_weights(eps, make_scene([10.0 * k, 3.5, 0, 10], time=float(k)))
        lanes.append(int(np.argmax(w)))
    assert lanes == [2, 2, 0, 0]  # the switch to the right waits until 2 s after the move left


def test_tendency_agent__without_commitment_uses_the_continuous_weights():
    cfg = PlannerConfig(weights=CostWeights(lane_commitment=0.0))
    w = TendencyAgent(0.0, cfg).lane_weights(0.0, make_scene([0, 0.0, 0, 10]))  # middle lane, ego in lane 0
    assert int(np.argmax(w)) == 1 and abs(w.sum() - 1.0) < 1e-12


def test_lane_goals__reach_follows_up_to_the_following_constraint():
    cfg = PlannerConfig()
    agent = TendencyAgent(0.0, cfg)
    # a leader 20 m ahead at 8 m/s in the ego's lane (the free road would reach ~41 m), the other lanes free
    scene = make_scene([0, 3.5, 0, 10], [[20.0, 3.5, 0, 8.0]])
    impact = agent.planner.select(scene)
    rollout = agent.planner.lane_targets(scene, impact)
    reach = lane_goals(scene, rollout, cfg)
    idm = lane_goals(scene, rollout, dataclasses.replace(cfg, lane_goal="interaction"))
    lead_end = 20.0 + 8.0 * cfg.horizon * cfg.dt
    assert reach[1, 0] == lead_end - (cfg.safety_distance + cfg.geometry.length)
    assert reach[1, 0] > idm[1, 0] + 10.0  # the IDM's s0 + vT keeps its target over 10 m further back
    free = free_road_progress(10.0, cfg)
    np.testing.assert_allclose(reach[[0, 2], 0], free)  # free lanes: as far as the free road allows
    np.testing.assert_allclose(reach[:, 1], idm[:, 1])  # lateral targets unchanged (lane centres)


def test_tendency_agent__an_explicit_tendency_overrides_the_source_for_that_step():
    calls = []

    def source(scene, impact, lane_targets):
        calls.append(scene)
        return -1.0

    agent = TendencyAgent(source, PlannerConfig(weights=CostWeights(lane_commitment=0.0)))
    scene = make_scene([0, 3.5, 0, 10], [[40.0, 3.5, 0, 9.0]])
    impact = agent.planner.select(scene)
    decision = agent.act(scene, 1.0, impact=impact)
    assert decision.tendency == 1.0 and not calls and int(np.argmax(decision.plan.lane_weights)) == 2
    assert agent.act(scene, 3.0).tendency == 1.0 and agent.act(scene, float("nan")).tendency == 0.0
    assert not calls and agent.tendency_source is source
    assert agent.act(scene).tendency == -1.0 and len(calls) == 1  # next step: the source again


def test_route__the_lane_band_narrows_to_the_goal_lane_as_the_deadline_nears():
    from tendency.agents.route import Route

    route = Route(goal_lane=1, deadline_s=12.0, lane_change_s=5.0)
    assert route.lane_band(0.0, 6) == (0, 3)  # 12 s left: two lane changes to spare either way
    assert route.lane_band(2.5, 6) == (0, 2)  # 9.5 s: one
    assert route.lane_band(7.5, 6) == (1, 1)  # under 5 s: the goal lane only
    assert route.lane_band(30.0, 6) == (1, 1)  # past the deadline: still the goal lane
    assert Route(goal_lane=None).lane_band(0.0, 4) == (0, 3)  # a goal without a lane: every lane
    assert Route(goal_lane=5, deadline_s=0.0).lane_band(0.0, 3) == (2, 2)  # a goal lane past the road's last


def test_tendency_agent__a_route_overrides_a_tendency_that_would_lose_the_goal_lane():
    from tendency.agents.route import Route

    cfg = PlannerConfig(weights=CostWeights(lane_commitment=0.3, lane_commitment_hold_s=2.0))
    free = TendencyAgent(1.0, cfg)
    routed = TendencyAgent(1.0, cfg, route=Route(goal_lane=0, deadline_s=7.0, lane_change_s=5.0))
    lanes_free, lanes_routed = [], []
    for k in range(4):  # tendency +1 (the left lane, 2) at t = 0, 1, 2, 3 s; ego in the middle lane
        scene = make_scene([10.0 * k, 3.5, 0, 10], time=float(k))
        lanes_free.append(int(np.argmax(free.lane_weights(1.0, scene))))
        lanes_routed.append(int(np.argmax(routed.lane_weights(1.0, scene))))
    assert lanes_free == [2, 2, 2, 2]
    # 7 s to the deadline: one lane change to spare (lanes 0-1) until 2 s, then the goal lane only, at once
    # (the commitment's hold does not delay the route)
    assert lanes_routed == [1, 1, 1, 0]
    continuous = TendencyAgent(1.0, PlannerConfig(weights=CostWeights(lane_commitment=0.0)),
                               route=Route(goal_lane=0, deadline_s=0.0))
    w = continuous.lane_weights(1.0, make_scene([0, 3.5, 0, 10]))
    assert w[0] == 1.0 and w.sum() == 1.0  # continuous weights all outside the band: the band's nearest lane


def test_route__sets_the_lane_targets_on_its_schedule_and_moves_the_goal_lane_sideways():
    from tendency.agents.route import Route

    class Schedule:
        d = 0.4

        def __call__(self, scene, horizon_s):
            return float(scene.ego[0]) + 5.0 * horizon_s

    cfg = PlannerConfig()
    scene = make_scene([0, 3.5, 0, 10], [[20.0, 3.5, 0, 8.0]])
    plain = TendencyAgent(0.0, cfg)
    rollout = plain.planner.lane_targets(scene, plain.planner.select(scene))
    targets = lane_goals(scene, rollout, cfg)
    capped = Route(goal_lane=0, deadline_s=10.0, terminal_s=Schedule()).apply_targets(scene, targets, 3.0, gap_m=5.0,
                                                                                       ego_length=5.0)
    np.testing.assert_allclose(capped[:, 0], 15.0)  # the schedule's s in every lane, as the MPC baseline's
    assert capped[0, 1] == 0.4 and np.array_equal(capped[1:, 1], targets[1:, 1])
    assert np.array_equal(Route(goal_lane=1, deadline_s=10.0).apply_targets(scene, targets, 3.0, gap_m=5.0,
                                                                           ego_length=5.0), targets)  # no schedule


def test_behind_lane_traffic__slots_in_behind_the_car_beside_or_just_ahead_in_the_goal_lane():
    from tendency.agents.route import Route, behind_lane_traffic

    # ego in lane 1 at s = 0, 10 m/s; in lane 0 a car 3 m ahead (alongside) at 12 m/s and one 8 m behind at 15 m/s
    scene = make_scene([0, 3.5, 0, 10], [[3.0, 0.0, 0, 12.0], [-8.0, 0.0, 0, 15.0], [30.0, 3.5, 0, 10.0]])
    cap = behind_lane_traffic(scene, 0, 3.0, gap_m=5.0, ego_length=4.5)
    assert cap == 3.0 + 12.0 * 3.0 - 5.0 - 4.5  # behind the car alongside, not the one already behind the ego
    assert behind_lane_traffic(scene, 1, 3.0, gap_m=5.0, ego_length=4.5) is None  # the ego's own lane: its rows hold
    assert behind_lane_traffic(scene, 2, 3.0, gap_m=5.0, ego_length=4.5) is None  # nobody there
    # a route caps its targets there only while the goal lane is mandatory
    targets = np.array([[60.0, 0.0, 0.0], [60.0, 3.5, 0.0], [60.0, 7.0, 0.0]])
    later = Route(goal_lane=0, deadline_s=10.0).apply_targets(scene, targets, 3.0, gap_m=5.0, ego_length=4.5)
    now = Route(goal_lane=0, deadline_s=4.0).apply_targets(scene, targets, 3.0, gap_m=5.0, ego_length=4.5)
    assert np.array_equal(later, targets) and np.allclose(now[:, 0], cap)
