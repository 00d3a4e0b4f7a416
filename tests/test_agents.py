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
