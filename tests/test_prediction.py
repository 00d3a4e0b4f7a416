"""Interaction model: IDM formula and Algorithm 1 roll-outs."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import make_scene

from tendency.perception.selection import select_potential_impact
from tendency.prediction.idm import IdmParams, idm_acceleration, rollout_lane_targets


@pytest.mark.parametrize("speed,gap,lead_speed", [(10.0, 30.0, 8.0), (5.0, 12.0, 5.0), (14.0, 60.0, 14.0),
                                                  (8.0, 25.0, 3.0)])
def test_idm_acceleration__matches_highway_env(speed, gap, lead_speed):
    """highway-env's IDMVehicle.acceleration, given the same parameters, is an independent implementation."""
    from highway_env.road.lane import StraightLane
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle

    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, 0], [1000, 0]))
    road = Road(net, np_random=np.random.default_rng(0))

    class PaperIdm(IDMVehicle):
        COMFORT_ACC_MAX, COMFORT_ACC_MIN, TIME_WANTED = 3.0, -1.7, 1.0
        DELTA, DISTANCE_WANTED = 10.0, 20.0 + 5.0  # highway-env measures centre to centre
        DELTA_RANGE = [10.0, 10.0]

    ego = PaperIdm(road, [0, 0], speed=speed, target_speed=15.0)
    ego.DELTA = 10.0
    lead = PaperIdm(road, [gap + 5.0, 0], speed=lead_speed, target_speed=lead_speed)
    road.vehicles = [ego, lead]
    expected = ego.acceleration(ego, lead)
    # highway-env measures the gap centre to centre with s0 including a length: feed ours the same quantities.
    # It has no max(0, .) in s*; the cases above keep that term positive.
    ours = idm_acceleration(speed, 15.0, gap + 5.0, speed - lead_speed, IdmParams(min_gap=25.0))
    assert float(ours) == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_idm__free_road_accelerates_to_desired_speed():
    v = 5.0
    for _ in range(400):
        v += float(idm_acceleration(v, 12.0, np.inf, 0.0)) * 0.1
    assert v == pytest.approx(12.0, abs=0.05)


def test_idm__approach_term_clipped_at_zero():
    p = IdmParams()
    # opening gap fast: s* = s0 (not below), so the interaction term is (s0 / gap)^2
    a = idm_acceleration(10.0, 15.0, 40.0, -20.0, p)
    assert float(a) == pytest.approx(p.max_accel * (1 - (10 / 15) ** 10 - (20 / 40) ** 2))


def test_rollout__one_target_per_lane_and_slow_lane_shorter():
    scene = make_scene([0, 3.5, 0, 10], [[20, 3.5, 0, 6], [60, 7.0, 0, 12]])
    impact = select_potential_impact(scene)
    lt = rollout_lane_targets(scene, impact, horizon=30, dt=0.1, desired_speed=15.0)
    assert lt.target.shape == (3, 3)
    np.testing.assert_allclose(lt.target[:, 1], [0.0, 3.5, 7.0])
    s_free, s_slow, s_fast = lt.target[:, 0]
    assert s_slow < s_fast <= s_free + 1e-9
    assert np.all(np.diff(lt.s_rollout, axis=1) >= 0)
    assert lt.s_rollout.shape == (3, 31)


def test_rollout__matches_explicit_loop():
    """Vectorised roll-out equals Algorithm 1 written as a plain loop, lane by lane."""
    scene = make_scene([5, 0.2, 0, 9], [[30, 0, 0, 7], [28, 3.5, 0, 11], [50, 7.0, 0, 4]])
    impact = select_potential_impact(scene)
    lt = rollout_lane_targets(scene, impact, horizon=30, dt=0.1, desired_speed=15.0)
    for j in range(3):
        lead = impact.front_states[j]
        gap, v, s = lead[0] - 5 - 5.0, 9.0, 5.0
        for _ in range(30):
            a = max(float(idm_acceleration(v, 15.0, gap, v - lead[3])), -3.0)
            s, gap, v = s + v * 0.1, gap + (lead[3] - v) * 0.1, max(v + a * 0.1, 0.0)
        assert lt.target[j, 0] == pytest.approx(s)


def test_rollout__car_alongside_leads_the_other_lane():
    """A car alongside in the left lane (nose ahead of the ego's tail) is the one to slot in behind."""
    scene = make_scene([0, 3.5, 0, 10], [[-2.0, 7.0, 0, 10.0], [60, 7.0, 0, 10.0]])
    impact = select_potential_impact(scene)
    assert impact.rear_index[2] == 0 and impact.front_index[2] == 1
    lt = rollout_lane_targets(scene, impact, horizon=30, dt=0.1, desired_speed=15.0)
    # behind the alongside car: it reaches -2 + 30 = 28 m; the ego's target stays a car length and more behind
    assert lt.target[2, 0] < 28.0 - 5.0
    assert lt.target[1, 0] > lt.target[2, 0]  # the free middle lane lets it go further


def test_rollout__braking_bounded_by_max_decel():
    scene = make_scene([0, 3.5, 0, 10], [[6.0, 3.5, 0, 0.0]])  # stopped car 1 m ahead
    impact = select_potential_impact(scene)
    lt = rollout_lane_targets(scene, impact, horizon=30, dt=0.1, desired_speed=15.0, max_decel=3.0)
    assert np.all(np.diff(lt.v_rollout[1]) >= -0.3 - 1e-9)


# --- the most open lane (shared by the greedy rule and the reward's r_dt) ------------------------------
def test_most_open_lane__neighbour_must_beat_own_lane_by_the_margin():
    from tendency.prediction.lane_choice import most_open_lane

    assert most_open_lane(np.array([30.0, 20.0, 25.0]), 1, margin=2.0) == 0  # right promises most
    assert most_open_lane(np.array([21.0, 20.0, 21.5]), 1, margin=2.0) == 1  # nothing 2 m better: stay
    assert most_open_lane(np.array([30.0, 20.0, 30.0]), 1, margin=2.0) == 2  # tie: overtake on the left
    assert most_open_lane(np.array([10.0, 11.0, 90.0]), 0, margin=2.0) == 0  # one lane change at a time
    assert most_open_lane(np.array([5.0]), 0) == 0  # one-lane road


def test_lane_progress__weighs_the_leaders_speed_not_only_its_gap():
    """A close but fast leader (right) beats a far but slow one (left) over 8 s, though its gap is smaller."""
    from tendency.prediction.lane_choice import lane_progress, most_open_lane

    scene = make_scene([0, 3.5, 0, 8], [[30, 0.0, 0, 12], [60, 7.0, 0, 3], [20, 3.5, 0, 6]])
    impact = select_potential_impact(scene)
    kw = dict(dt=0.1, desired_speed=15.0, vehicle_length=5.0, max_decel=3.0)
    long = lane_progress(scene, impact, lookahead_s=8.0, **kw)
    short = lane_progress(scene, impact, lookahead_s=1.0, **kw)
    assert long[0] > long[2] > long[1]  # fast right lane, then the far slow left lane, then the own slow lane
    assert short[2] > short[0] - 1.0  # over 1 s the far gap alone would look as good
    assert most_open_lane(long, scene.ego_lane) == 0
    np.testing.assert_allclose(lane_progress(scene, impact, lookahead_s=3.0, **kw),
                               rollout_lane_targets(scene, impact, horizon=30, **kw).target[:, 0], atol=1e-9)


def test_idm_float__is_idm_acceleration_bit_for_bit():
    from tendency.prediction.idm import _braking_scale, _idm_float

    rng = np.random.default_rng(0)
    p = IdmParams()
    for _ in range(5000):
        v, ar = rng.uniform(-1.0, 25.0), rng.uniform(-15.0, 15.0)
        gap = rng.choice([rng.uniform(-5.0, 150.0), np.inf, np.nan])
        v0 = float(rng.choice([15.0, 9.0, 0.0]))
        ours = _idm_float(v, v0, gap, ar, p, _braking_scale(p))
        ref = float(idm_acceleration(np.array([v]), v0, np.array([gap]), np.array([ar]), p)[0])
        assert ours == ref or (np.isnan(ours) and np.isnan(ref))


def test_rollout_lane_targets__per_lane_floats_equal_the_vectorised_loop_bit_for_bit():
    """The roll-out runs each lane on Python floats; the same recursion vectorised over lanes (numpy) gives the
    same numbers to the last bit: leaders close, far, alongside, and a free lane."""
    scenes = [make_scene([100.0, 3.5, 0.0, 11.0], [[130, 3.5, 0, 8.0], [104, 7.0, 0, 12.5], [96, 0.0, 0, 10.0]]),
              make_scene([100.0, 3.5, 0.0, 11.0], [[109, 3.5, 0, 4.0], [170, 7.0, 0, 9.0]])]  # right lane free
    for scene in scenes:
        impact = select_potential_impact(scene)
        front = impact.front_states.copy()
        alongside = ((impact.rear_index >= 0) & (np.arange(3) != scene.ego_lane)
                     & (impact.rear_states[:, 0] > scene.ego[0] - 5.0))
        front[alongside] = impact.rear_states[alongside]
        has_front = (impact.front_index >= 0) | alongside
        lead_speed = np.where(has_front, np.maximum(front[:, 3], 0.0), 0.0)
        start_gap = np.where(has_front, front[:, 0] - scene.ego[0] - 5.0, np.inf)
        for horizon in (30, 80):
            ours = rollout_lane_targets(scene, impact, horizon=horizon, dt=0.1, desired_speed=15.0)
            s, v, gap = np.full(3, scene.ego[0]), np.full(3, scene.ego[3]), start_gap.copy()
            for _ in range(horizon):
                accel = np.maximum(idm_acceleration(v, 15.0, gap, v - lead_speed), -3.0)
                v_next = np.maximum(v + accel * 0.1, 0.0)
                s, gap, v = s + v * 0.1, gap + (lead_speed - v) * 0.1, v_next
            np.testing.assert_array_equal(ours.s_rollout[:, -1], s)
            np.testing.assert_array_equal(ours.v_rollout[:, -1], v)
    assert alongside.sum() == 0 and np.isinf(start_gap[0])  # the second scene's right lane is free
