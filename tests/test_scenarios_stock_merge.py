"""highway-env's own merge-v0 (``--scenario highway-env:merge-v0``): its road read into the lane map (the merge
lane's extents), its reward's meta-action, an MPC episode (gymnasium's checker and seeding: with highway-v0's, in
tests/test_scenarios_stock_highway.py)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.evaluation.agents import make_agent
from tendency.evaluation.rollout import run_episode
from tendency.resolve import resolve_configs
from tendency.scenarios import make_scenario
from tendency.scenarios.stock_highway import (IDLE, LANE_LEFT, MERGE_END_X, MERGE_LANE, changed_config, make_stock,
                                              read_merge_road, stock_defaults)

MERGE = "highway-env:merge-v0"


def _hold(env, delta: float = 0.0) -> np.ndarray:
    return np.array([env.scene.ego[3], delta], dtype=np.float32)


def test_the_lane_map_has_the_merge_lanes_extents_read_from_the_envs_road():
    stock = make_stock("merge-v0")
    base = stock.unwrapped
    lane = base.road.network.get_lane(MERGE_LANE)
    x0 = base.vehicle.position[0]
    begins, ends = lane.start[0] - x0, lane.end[0] - x0
    stock.close()
    env = make_scenario(MERGE)
    c, lanes = env.config, env.lane_map
    assert (c.n_lanes, c.lane_width, c.ego_start_lane, c.ego_initial_speed) == (3, 4.0, 1, 30.0)
    assert lanes.extents == ((begins, ends), (-math.inf, math.inf), (-math.inf, math.inf)) == (
        (200.0, 280.0), (-math.inf, math.inf), (-math.inf, math.inf))
    assert (c.lane_starts, c.lane_ends) == (((0, 200.0),), ((0, 280.0),))
    assert lanes.route_length == c.route_length == MERGE_END_X - x0  # the env ends the episode past x = 370 m
    assert lanes.right_edge == -2.0 and lanes.open_band(0.0, 300.0) == (1, 2)
    used, defaults = env.simulator.base.config, stock_defaults("merge-v0")
    assert {k for k in defaults if used[k] != defaults[k]} == set(changed_config("merge-v0", 0.1))
    env.reset(seed=0)
    sim, scene = env.simulator, env.scene
    # the ego in the main road's right lane (highway-env's lane 1): our lane 1, d = 8 - y
    assert scene.ego_lane == 1 and sim.base.vehicle.lane_index[2] == 1 and scene.ego[1] == 4.0
    ramp = [k for k, v in enumerate(sim._traffic) if getattr(v, "lane_index", None) == ("j", "k", 0)]
    assert len(ramp) == 1 and scene.traffic[ramp[0], 1] == pytest.approx(-6.5)  # right of the road's edge
    static = np.flatnonzero(sim.traffic_static)
    assert scene.traffic[static, :2].tolist() == [[280.0, 0.0]]  # the obstacle closing the merge lane
    env.close()


def test_a_road_that_is_not_merge_v0s_is_refused_in_one_line():
    other = make_stock("highway-fast-v0")
    with pytest.raises(ConfigError, match=r"^--scenario highway-env:merge-v0: the env's road is not") as err:
        read_merge_road(other.unwrapped)
    assert "\n" not in str(err.value)
    other.close()


def test_a_lane_change_is_the_meta_action_merge_v0s_reward_reads_for_one_stock_second():
    env = make_scenario(MERGE)
    env.reset(seed=0)
    base = env.simulator.base
    crossed, rewards = None, []
    for k in range(25):  # steer into the left lane and straighten there
        d, heading = env.scene.ego[1], env.scene.ego[2]
        before = base.vehicle.lane_index[2]
        _, r, terminated, truncated, info = env.step(_hold(env, 0.03 if crossed is None and d < 6.3 else
                                                           (-0.03 if heading > 0 else 0.0)))
        assert not (terminated or truncated or info["collided"] or info["off_road"])
        if crossed is None and base.vehicle.lane_index[2] != before:
            crossed = k
            assert base.vehicle.lane_index[2] == before - 1  # highway-env's index down: to the left
        # the env's own reward of this state for the meta-action that step stands for
        rewards.append((r, base._reward(IDLE), base._reward(LANE_LEFT)))
    assert crossed is not None
    for k, (r, idle, left) in enumerate(rewards):
        assert r == (left if crossed <= k < crossed + 10 else idle)
    assert rewards[crossed][2] < rewards[crossed][1]  # lane_change_reward < 0
    env.close()


def test_an_mpc_episode_merges_without_collision_or_leaving_the_road():
    configs = resolve_configs(MERGE, duration_s=12.0)
    env = make_scenario(MERGE, config=configs.scenario_config)
    agent = make_agent("mpc", configs.planner_config, env.config.n_lanes)
    log = run_episode(env, agent, seed=0)
    s = log.summary()
    assert not s["collided"] and not s["off_road"] and np.isfinite(np.asarray(log.control)).all()
    assert s["steps"] == 120 and s["completed"]  # 12 s, short of the ramp's end
    h = s["highway_env"]
    assert not h["crashed"] and h["env_steps"] == 120 and h["return"] == pytest.approx(0.1 * h["reward_sum"])
    # the ramp's vehicle drove past the road's right edge and joined the main road
    traffic = np.asarray(log.traffic)
    assert traffic[0, :, 1].min() < env.lane_map.right_edge and traffic[-1, :, 1].min() >= -1.0
    env.close()


def test_cli_evaluates_it_to_the_end_of_the_ramp(tmp_path):
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", MERGE, "--episodes", "1", "--seed", "0",
                 "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    episode = m["per_episode"][0]
    assert m["collisions"] == 0 and m["off_road_rate"] == 0.0 and m["completion_rate"] == 1.0
    assert episode["end_reason"] == "route_end" and not episode["highway_env"]["crashed"]
    assert m["highway_env"]["episodes"] == 1 and m["highway_env"]["mean_return"] > 0.0
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["highway_env"]["env_id"] == "merge-v0" and "reward_action" in cfg["highway_env"]
    assert cfg["scenario_config"]["lane_starts"] == [[0, 200.0]]


def test_drive_takes_a_users_own_merge_v0_and_leaves_it_on_its_stock_actions():
    from tendency import drive

    env = make_stock("merge-v0")
    result = drive(env, "mpc", episodes=1, seed=0, duration=2.0)
    assert result.collisions == 0 and result.episodes[0]["steps"] == 20
    assert "return" in result.episodes[0]["highway_env"]
    assert env.unwrapped.config["action"] == {"type": "DiscreteMetaAction"}
    env.reset(seed=0)  # its stock discrete actions, its own reward of them
    _, reward, *_ = env.step(LANE_LEFT)
    assert 0.0 <= reward <= 1.0
    env.close()
