"""The SAC end-to-end baseline: quintic trajectories, PID tracking on the real plant, the env and the agent."""
from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tendency.e2e import (PID, E2EAgent, E2EConfig, E2EController, EndToEndEnv, PIDGains, QuinticPolynomial,
                          SpeedProfile)
from tendency.errors import ConfigError
from tendency.evaluation.rollout import run_episode
from tendency.planning.nmpc import Rung
from tendency.scenarios import make_scenario
from tendency.scenarios.control import bicycle_steering_for_plant


def _actions(n: int) -> list[np.ndarray]:
    return [np.array([0.6 * math.sin(i / 12.0), 0.5 * math.cos(i / 9.0)], dtype=np.float32) for i in range(n)]


# --- trajectory ------------------------------------------------------------------------------------
def test_quintic__meets_boundary_conditions():
    rng = np.random.default_rng(0)
    for _ in range(20):
        x0, v0, a0, x1, v1, a1 = rng.uniform(-5, 5, size=6)
        T = rng.uniform(0.5, 5.0)
        q = QuinticPolynomial(x0, v0, a0, x1, v1, a1, T)
        for t, (x, v, a) in ((0.0, (x0, v0, a0)), (T, (x1, v1, a1))):
            assert q.position(t) == pytest.approx(x, abs=1e-9)
            assert q.velocity(t) == pytest.approx(v, abs=1e-9)
            assert q.acceleration(t) == pytest.approx(a, abs=1e-9)
        t = np.linspace(0.0, T, 201)
        assert q.position(t).shape == (201,)
        # derivatives are consistent (central differences, inside [0, T])
        h, t = 1e-5, t[1:-1]
        assert np.allclose((q.position(t + h) - q.position(t - h)) / (2 * h), q.velocity(t), atol=1e-4)
        assert np.allclose((q.acceleration(t + h) - q.acceleration(t - h)) / (2 * h), q.jerk(t), atol=1e-3)


def test_quintic__extrapolates_end_state_beyond_preview():
    q = QuinticPolynomial(0.0, 1.0, 0.0, 3.5, 0.0, 0.0, 3.0)
    assert np.allclose(q.position([3.0, 4.0, 10.0]), 3.5)
    assert np.allclose(q.velocity([4.0, 10.0]), 0.0) and np.allclose(q.jerk([4.0]), 0.0)


def test_speed_profile__clips_to_range_and_integrates():
    up = SpeedProfile(v0=10.0, accel=2.0, v_max=20.0)
    assert up.speed(3.0) == pytest.approx(16.0) and up.speed(10.0) == pytest.approx(20.0)
    assert up.distance(10.0) == pytest.approx(10 * 5 + 0.5 * 2 * 25 + 20 * 5)
    down = SpeedProfile(v0=4.0, accel=-2.0, v_max=20.0)
    assert down.speed(5.0) == 0.0 and down.distance(5.0) == pytest.approx(4.0) and down.acceleration(3.0) == 0.0


def test_pid__clamps_integral_and_does_not_wind_up_when_saturated():
    pid = PID(kp=1.0, ki=1.0, dt=0.1, integral_limit=0.5)
    for _ in range(100):
        pid.update(1.0)
    assert pid.integral == pytest.approx(0.5)
    pid.reset()
    for _ in range(100):
        assert pid.update(2.0, low=-1.0, high=1.0) == 1.0
    assert pid.integral == 0.0


# --- plant path ------------------------------------------------------------------------------------
def test_step_plant__matches_the_equivalent_command_and_never_reverses():
    a, b = make_scenario("dense-highway", n_traffic=0), make_scenario("dense-highway", n_traffic=0)
    a.reset(seed=1), b.reset(seed=1)
    c = a.config
    for _ in range(20):
        accel, steering = 1.0, 0.05
        v = a.scene.ego[3]
        a.step_plant(accel, steering)
        b.step(np.array([v + accel * c.dt, bicycle_steering_for_plant(steering, c.vehicle.wheelbase,
                                                                       c.vehicle.length)]))
    np.testing.assert_allclose(a.scene.ego, b.scene.ego, atol=1e-5)
    for _ in range(30):
        a.step_plant(-6.0, 0.0)
        assert a.scene.ego[3] >= -1e-9
    assert a.scene.ego[3] == pytest.approx(0.0, abs=1e-9)


# --- tracking on the real plant --------------------------------------------------------------------
@pytest.mark.parametrize("target_lane, speed", [(2, 8.0), (0, 12.0), (2, 4.0)])
def test_tracker__changes_lane_on_the_plant(target_lane, speed):
    env = EndToEndEnv(make_scenario("dense-highway", n_traffic=0, ego_initial_speed=speed))
    env.reset(seed=0)
    ctl = env.controller
    target = float(ctl.lane_map.centres[target_lane])
    action = ctl.action_for(target)
    for _ in range(60):
        _, _, terminated, _, info = env.step(action)
        assert not terminated and not info["off_road"]
    ego = env.driving_env.scene.ego
    assert abs(ego[1] - target) < 0.3 and abs(ego[2]) < 0.05
    assert ego[3] == pytest.approx(speed, abs=0.05)  # u_a = 0 holds the speed


def test_tracker__follows_the_speed_profile_up_to_v_max():
    env = EndToEndEnv(make_scenario("dense-highway", n_traffic=0))
    env.reset(seed=0)
    speeds = [env.step(np.array([0.0, 1.0], dtype=np.float32))[4]["ego_speed"] for _ in range(60)]
    assert speeds[9] == pytest.approx(8.0 + 3.0, abs=0.2)  # full throttle: max_accel for 1 s
    assert max(speeds) <= 20.0 + 1e-6 and speeds[-1] == pytest.approx(20.0, abs=0.05)


def test_action_scaling__road_and_ego_references():
    scenario = make_scenario("dense-highway", n_traffic=0).config
    road = E2EController(E2EConfig(), scenario)
    scene = make_scenario("dense-highway", n_traffic=0)
    scene.reset(seed=0)
    d_s, a_x = road.targets(scene.scene, np.array([0.875, -1.0]))
    assert d_s == pytest.approx(7.0) and a_x == pytest.approx(-6.0)
    # half span (10.5 - 2) / 2 - 0.25 = 4: the car's side stays 0.25 m inside the road edge
    assert road.targets(scene.scene, np.array([1.0, 1.0])) == pytest.approx((7.5, 3.0))
    assert road.targets(scene.scene, np.array([0.0, 0.5])) == pytest.approx((3.5, 1.5))
    ego = E2EController(E2EConfig(lateral_reference="ego", lateral_range_m=6.0), scenario)
    assert ego.targets(scene.scene, np.array([1.0, 0.0]))[0] == pytest.approx(7.5)  # clipped to the road
    assert ego.targets(scene.scene, np.array([-0.5, 0.0]))[0] == pytest.approx(3.5 - 3.0)


# --- env -------------------------------------------------------------------------------------------
def test_env__passes_gymnasium_check_env():
    check_env(EndToEndEnv(make_scenario("dense-highway", duration_s=2.0, n_traffic=5)), skip_render_check=True)


def test_env__info_reward_and_episode_summary():
    env = EndToEndEnv(make_scenario("dense-highway", duration_s=2.0, n_traffic=5))
    obs, info = env.reset(seed=3)
    assert obs.shape == (5 + 8 * 3,) and len(env.feature_names) == obs.shape[0] and "episode_seed" in info
    steps = 0
    for action in _actions(100):
        _, reward, terminated, truncated, info = env.step(action)
        steps += 1
        for key in ("reward_speed", "reward_comfort", "reward_collision", "ego_speed", "collided", "min_gap_m"):
            assert key in info, key
        assert reward == pytest.approx(sum(info[f"reward_{k}"] for k in ("speed", "comfort", "lane", "collision",
                                                                          "off_road")))
        if terminated or truncated:
            break
    s = info["episode_summary"]
    assert steps == 20 and s["steps"] == 20 and s["completed"] and s["end_reason"] == "time_limit"
    for key in ("seed", "return", "mean_speed_mps", "collided", "off_road", "min_gap_m", "fallbacks"):
        assert key in s, key


def test_env__collision_is_penalised_and_ends_the_episode():
    env = EndToEndEnv(make_scenario("static-obstacles", obstacle_jitter_m=0.0), E2EConfig(collision_penalty=7.0))
    env.reset(seed=0)
    for _ in range(200):  # straight on at full throttle into the row at s = 60 m
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0], dtype=np.float32))
        if terminated:
            break
    assert info["collided"] and info["reward_collision"] == -7.0 and info["episode_summary"]["collided"]


def test_env__same_seed_same_episode_and_state_restore_continues_identically():
    def run(env, actions):
        out = []
        for a in actions:
            obs, r, *_ = env.step(a)
            out.append((obs.copy(), r))
        return out

    actions = _actions(50)
    one = EndToEndEnv(make_scenario("dense-highway", n_traffic=10))
    two = EndToEndEnv(make_scenario("dense-highway", n_traffic=10))
    obs1, _ = one.reset(seed=5)
    obs2, _ = two.reset(seed=5)
    np.testing.assert_array_equal(obs1, obs2)
    a, b = run(one, actions), run(two, actions)
    for (o1, r1), (o2, r2) in zip(a, b):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    # save mid-episode, go on, restore into a fresh env and go on again
    one.reset(seed=6)
    run(one, actions[:20])
    blob = one.get_state()
    after = run(one, actions[20:])
    fresh = EndToEndEnv(make_scenario("dense-highway", n_traffic=10))
    fresh.set_state(blob)
    again = run(fresh, actions[20:])
    for (o1, r1), (o2, r2) in zip(after, again):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    # the schedule: reset() takes the next seed, reset(seed=k) restarts it
    _, i1 = one.reset(seed=7)
    _, i2 = one.reset()
    _, i3 = one.reset(seed=7)
    assert i1["episode_seed"] == i3["episode_seed"] != i2["episode_seed"]


# --- agent -----------------------------------------------------------------------------------------
def test_agent__runs_in_the_evaluation_loop_like_the_env():
    scenario = dict(duration_s=3.0, n_traffic=8)
    policy = lambda obs: np.array([0.875 * np.tanh(3 * obs[0] + 1), 0.3], dtype=np.float32)  # noqa: E731
    driving = make_scenario("dense-highway", **scenario)
    agent = E2EAgent(policy, driving.config)
    log = run_episode(driving, agent, seed=9)
    assert log.steps == 30 and log.end_reason == "time_limit"
    assert np.all(np.isfinite(np.array(log.ego))) and np.all(np.isfinite(np.array(log.control)))
    assert np.array(log.plan).shape == (30, 31, 3) and set(log.rung) == {int(Rung.NOMINAL)}
    assert log.failures == 0 and np.all(np.array(log.lane_weights) == 0)
    # the training env with the same policy and episode seed drives the very same episode
    env = EndToEndEnv(make_scenario("dense-highway", **scenario), seed_schedule=[9], record=True)
    obs, _ = env.reset()
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        done = terminated or truncated
    np.testing.assert_array_equal(np.array(env.episode_logs[0].ego), np.array(log.ego))
    np.testing.assert_allclose(np.array(env.episode_logs[0].plan), np.array(log.plan))


# --- config ----------------------------------------------------------------------------------------
def test_config__round_trip_and_one_line_errors():
    cfg = E2EConfig(accel_range=(-4.0, 2.0), lateral_pid=PIDGains(kp=1.5, ki=0.2))
    assert E2EConfig.from_dict(cfg.to_dict()) == cfg
    assert E2EConfig.from_dict({"speed_pid": {"kp": 3.0}}).speed_pid == PIDGains(kp=3.0)
    with pytest.raises(ConfigError, match="preview_time_s"):
        E2EConfig(preview_time_s=0.0)
    with pytest.raises(ConfigError, match="accel_range"):
        E2EConfig(accel_range=(1.0, 2.0))
    with pytest.raises(ConfigError, match="lateral_reference"):
        E2EConfig(lateral_reference="lane")
    with pytest.raises(ConfigError, match="e2e.bogus"):
        E2EConfig.from_dict({"bogus": 1})
    with pytest.raises(ConfigError, match="heading_pid.kp"):
        E2EConfig.from_dict({"heading_pid": {"kp": -1.0}})
