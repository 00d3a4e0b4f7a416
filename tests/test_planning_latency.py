"""Actuator latency (planning/latency.py): detected from the applied control, compensated before planning; no
change at all without a delay; the two stress episodes where a one-step delay took the ego off the road."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import make_scene
from tendency.perception.scene import D, HEADING, S, SPEED
from tendency.planning.latency import LatencyCompensator
from tendency.planning.model import bicycle_rollout
from tendency.stress.runner import AgentChoice, EpisodeTask, run_stress_episode

DT, WHEELBASE = 0.1, 2.7


def test_detect__no_delay_is_lag_0_and_leaves_the_scene_itself():
    comp = LatencyCompensator(DT, WHEELBASE)
    for steer in (0.01, 0.02, 0.03):
        comp.sent(np.array([10.0, steer]))
    scene = make_scene([0, 3.5, 0.0, 10.0], [[30.0, 3.5, 0.0, 8.0]], control=[10.0, np.float32(0.03)])
    assert comp.detect(scene) == 0
    assert comp.compensate(scene) is scene


def test_detect__the_applied_steering_names_the_delay():
    comp = LatencyCompensator(DT, WHEELBASE)
    for steer in (0.01, 0.02, 0.03, 0.04):
        comp.sent(np.array([10.0, steer]))
    for lag, applied in ((1, 0.03), (2, 0.02), (3, 0.01)):
        assert comp.detect(make_scene([0, 3.5, 0, 10.0], control=[10.0, np.float32(applied)])) == lag
    # nothing matches (a clipped command, the first steps of an episode): no compensation
    assert comp.detect(make_scene([0, 3.5, 0, 10.0], control=[10.0, 0.2])) == 0
    assert LatencyCompensator(DT, WHEELBASE).detect(make_scene([0, 3.5, 0, 10.0], control=[10.0, 0.0])) == 0


def test_compensate__rolls_the_ego_through_the_commands_in_flight_and_the_traffic_on():
    comp = LatencyCompensator(DT, WHEELBASE)
    sent = [np.array([10.0, 0.00]), np.array([10.5, 0.02]), np.array([11.0, 0.05])]
    for u in sent:
        comp.sent(u)
    ego = [100.0, 3.4, 0.01, 10.2]
    scene = make_scene(ego, [[130.0, 3.5, 0.0, 8.0], [90.0, 0.0, 0.05, 12.0]], control=[10.0, 0.0], time=4.0)
    out = comp.compensate(scene)  # the vehicle applied the first: two commands are in flight
    assert comp.lag == 2
    expected = bicycle_rollout(np.array(ego[:3]), np.array(sent[1:]), DT, WHEELBASE)[-1]
    np.testing.assert_allclose(out.ego[[S, D, HEADING]], expected, atol=1e-12)
    assert out.ego[SPEED] == 11.0 and out.time == pytest.approx(4.2)
    np.testing.assert_allclose(out.ego_control, [11.0, 0.05])
    np.testing.assert_allclose(out.traffic[0, [S, D]], [130.0 + 8.0 * 0.2, 3.5])
    np.testing.assert_allclose(out.traffic[1, [S, D]], [90.0 + 12.0 * np.cos(0.05) * 0.2, 12.0 * np.sin(0.05) * 0.2])


def test_planner__without_a_delay_a_step_is_the_same_with_and_without_compensation():
    from tendency.agents.planner_agents import MpcAgent
    from tendency.planning.config import PlannerConfig

    scene = make_scene([0, 3.5, 0.0, 10.0], [[25.0, 3.5, 0.0, 8.0], [10.0, 7.0, 0.0, 11.0]])
    on, off = MpcAgent(PlannerConfig()), MpcAgent(PlannerConfig(latency_compensation=False))
    for _ in range(3):  # the applied control is what was sent, as on a vehicle without delay
        a, b = on.act(scene), off.act(scene)
        np.testing.assert_array_equal(a.control, b.control)
        scene = make_scene(scene.ego, scene.traffic, control=np.asarray(a.control, dtype=np.float32))
    assert on.planner.latency.lag == 0


@pytest.mark.parametrize("agent, index", [("mpc", 20), ("tendency", 27)])
def test_noisy_family__one_step_of_actuator_delay_no_longer_takes_the_ego_off_the_road(agent, index):
    """The stress suite's ``noisy`` episodes (seed 0) where, without the compensation, the ego left the road: a
    relaxed plan pulling hard to the lane centre and, with the vehicle a step behind its commands, overshooting
    toward the edge (MPC #20 in the rightmost lane, the learned tendency #27 in the leftmost)."""
    record = run_stress_episode(EpisodeTask(agent=AgentChoice(agent), family="noisy", index=index, seed=0))
    assert not record["off_road"] and not record["collided"] and record["end_reason"] == "time_limit"
