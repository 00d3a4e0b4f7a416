"""The tendency env: gymnasium/SB3 conformance, info content, seeding, and state save/restore."""
from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from tendency.agents import TendencyAgent
from tendency.resolve import planner_limits_from
from tendency.learning.env import TendencyEnv
from tendency.planning.weights import lane_tendency
from tendency.scenarios import make_scenario


@pytest.fixture(scope="module")
def env():
    driving = make_scenario("dense-highway", duration_s=2.0)
    agent = TendencyAgent(0.0, planner_limits_from(driving.unwrapped.config))
    return TendencyEnv(driving, agent, record=True)


def test_tendency_env__passes_check_env(env):
    check_env(env, warn=True)


def test_tendency_env__spaces_and_info(env):
    assert env.action_space.shape == (1,) and env.action_space.low[0] == -1 and env.action_space.high[0] == 1
    assert env.observation_space.shape == (13,)  # D, L per lane + relative speeds per lane + ego speed + progress per lane
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and "episode_seed" in info
    obs, reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
    for key in ("planner_rung", "planner_status", "planner_solve_ms", "reward_speed", "reward_proximity",
                "reward_tendency", "collided", "completed", "ego_speed", "lane", "tendency", "target_lane"):
        assert key in info, key
    assert reward == pytest.approx(info["reward_speed"] + info["reward_proximity"] + info["reward_tendency"])
    assert info["tendency"] == pytest.approx(0.5) and not info["collided"]


def test_tendency_env__episode_end_reports_summary_and_log(env):
    env.reset(seed=4)
    n_logs = len(env.episode_logs)
    done, steps = False, 0
    while not done:
        _, _, terminated, truncated, info = env.step(np.array([np.sin(steps / 5)], dtype=np.float32))
        done, steps = terminated or truncated, steps + 1
    assert steps == 20 and info["episode"]["l"] == 20
    s = info["episode_summary"]
    assert s["completed"] and not s["collided"] and s["steps"] == 20
    assert s["return"] == pytest.approx(s["reward_speed"] + s["reward_proximity"] + s["reward_tendency"])
    assert len(env.episode_logs) == n_logs + 1 and env.episode_logs[-1].steps == 20


def test_tendency_env__seeded_reset_repeats_and_next_episode_differs(env):
    a, _ = env.reset(seed=11)
    _, info_next = env.reset()
    b, info_b = env.reset(seed=11)
    np.testing.assert_array_equal(a, b)
    assert info_next["episode_seed"] != info_b["episode_seed"]


def test_tendency_env__state_restore_continues_identically(env):
    env.reset(seed=5)
    for k in range(5):
        env.step(np.array([0.8], dtype=np.float32))
    state = env.get_state()
    first = [env.step(np.array([-0.3], dtype=np.float32))[:2] for _ in range(5)]
    env.set_state(state)
    again = [env.step(np.array([-0.3], dtype=np.float32))[:2] for _ in range(5)]
    for (o1, r1), (o2, r2) in zip(first, again):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_tendency_env__commands_the_tendency_and_selects_once_per_step(env, monkeypatch):
    """The env hands the agent its command (the agent's own source stays), and the impact set the observation
    was built from is the one the planner plans with: one selection per step."""
    source = env.agent.tendency_source
    planner = env.agent.planner
    calls = []
    select = planner.select
    monkeypatch.setattr(planner, "select", lambda scene: calls.append(scene) or select(scene))
    env.reset(seed=6)
    for k in range(4):
        _, _, _, _, info = env.step(np.array([np.nan if k == 2 else 2.0], dtype=np.float32))
        assert info["tendency"] == (0.0 if k == 2 else 1.0)  # clipped to [-1, 1]; NaN -> keep the middle
    assert len(calls) == 1 + 4  # reset's observation, then one per step
    assert env.agent.tendency_source is source


def test_lane_tendency__inverts_the_lane_coordinate():
    assert [lane_tendency(j, 3) for j in range(3)] == [-1.0, 0.0, 1.0]


def test_open_lane__progress_rule_weighs_speed_gap_rule_only_distance():
    """Right: gap 25 m, leader at 12 m/s; left: gap 55 m, leader at 3 m/s. Over 8 s the right lane gets the ego
    further, so the default rule points there; the front-gap rule would send it left, behind the crawling car."""
    from conftest import make_scene

    from tendency.learning.config import RewardConfig
    from tendency.learning.env import open_lane
    from tendency.perception.selection import select_potential_impact
    from tendency.planning.config import PlannerConfig

    scene = make_scene([0, 3.5, 0, 8], [[30, 0.0, 0, 12], [60, 7.0, 0, 3], [20, 3.5, 0, 6]])
    impact = select_potential_impact(scene)
    kw = dict(planner_config=PlannerConfig(), max_distance=100.0)
    assert open_lane(scene, impact, RewardConfig(), **kw) == 0
    assert open_lane(scene, impact, RewardConfig(open_lane_rule="gap"), **kw) == 2


def test_tendency_env__residual_network_drives_the_rule_plus_its_output():
    """features.residual: the state ends with the greedy rule's tendency, and the action is added to it -- a zero
    action drives exactly the rule (GreedyTendency), a large one saturates at the road's edge lane."""
    from tendency.agents.planner_agents import GreedyTendency
    from tendency.learning.config import FeatureConfig

    driving = make_scenario("dense-highway", duration_s=3.0)
    agent = TendencyAgent(0.0, planner_limits_from(driving.unwrapped.config))
    env = TendencyEnv(driving, agent, features=FeatureConfig(residual=True))
    assert env.feature_names[-1] == "rule_tendency" and env.observation_space.shape == (14,)
    rule = GreedyTendency(planner=agent.planner)
    obs, _ = env.reset(seed=5)
    for k in range(25):
        scene = driving.unwrapped.scene
        expected = rule(scene, agent.planner.select(scene), None)
        assert obs[-1] == pytest.approx(expected)
        action = 0.0 if k < 20 else 2.0  # the env's action space is [-1, 1]; the sum is clipped
        obs, _, terminated, truncated, info = env.step(np.array([min(action, 1.0)], dtype=np.float32))
        assert info["tendency"] == pytest.approx(expected if k < 20 else min(expected + 1.0, 1.0))
        if terminated or truncated:
            break
