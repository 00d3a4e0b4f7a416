"""highway-env's own environments (``--scenario highway-env:ENV_ID``): the adapter, its accounting and the CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from gymnasium.utils.env_checker import check_env

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.evaluation.agents import make_agent
from tendency.evaluation.metrics import aggregate
from tendency.evaluation.rollout import run_episode
from tendency.resolve import resolve_configs
from tendency.scenarios import make_scenario
from tendency.scenarios.stock_highway import STOCK_ENV_IDS, changed_config, make_stock, stock_defaults
from tendency.scenarios.stock_highway_env import StockHighwayEnv

FAST = "highway-env:highway-fast-v0"


def _hold_speed(env) -> np.ndarray:
    return np.array([env.scene.ego[3], 0.0], dtype=np.float32)


@pytest.mark.parametrize("env_id, lanes, duration, sim_hz", [("highway-v0", 4, 40.0, 20),
                                                              ("highway-fast-v0", 3, 30.0, 10)])
def test_the_config_is_read_from_the_env_and_only_action_and_frequencies_change(env_id, lanes, duration, sim_hz):
    env = make_scenario(f"highway-env:{env_id}")
    c = env.config
    assert isinstance(env, StockHighwayEnv) and env_id in STOCK_ENV_IDS
    assert (c.n_lanes, c.lane_width, c.duration_s, c.sim_frequency, c.dt) == (lanes, 4.0, duration, sim_hz, 0.1)
    assert (c.ego_desired_speed, c.v_max) == (30.0, 30.0)  # reward_speed_range's top; the road's limit
    assert c.max_decel <= 5.0 and c.max_accel <= 5.0  # within ContinuousAction's acceleration range
    used, stock = env.simulator.base.config, stock_defaults(env_id)
    assert set(changed_config(env_id, 0.1)) == {"action", "policy_frequency", "simulation_frequency"}
    differs = {k for k in stock if used[k] != stock[k]}
    assert differs == {"action", "policy_frequency", "simulation_frequency"}
    assert used["action"] == {"type": "ContinuousAction"} and used["policy_frequency"] == 10
    env.close()


# (scenario, the stock env's id, traffic rows beyond its vehicles: merge-v0's obstacle closing the merge lane)
STOCK_SCENES = [(FAST, "highway-fast-v0", 0), ("highway-env:merge-v0", "merge-v0", 1)]


@pytest.mark.parametrize("scenario", [s for s, _, _ in STOCK_SCENES])
def test_check_env_passes(scenario):
    env = make_scenario(scenario, duration_s=2.0)
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("scenario, env_id, static_rows", STOCK_SCENES)
def test_same_seed_same_episode_and_the_envs_own_seeding(scenario, env_id, static_rows):
    env = make_scenario(scenario, duration_s=3.0)

    def drive(seed):
        env.reset(seed=seed)
        states, rewards = [env.scene.traffic.copy()], []
        while True:
            _, r, terminated, truncated, info = env.step(_hold_speed(env))
            states.append(np.vstack([env.scene.ego, env.scene.traffic]))
            rewards.append(r)
            if terminated or truncated:
                return np.concatenate([s.ravel() for s in states]), np.array(rewards), info

    a, ra, info = drive(5)
    b, rb, _ = drive(5)
    c, _, _ = drive(6)
    assert np.array_equal(a, b) and np.array_equal(ra, rb)
    assert a.shape != c.shape or not np.array_equal(a, c)
    assert len(ra) == 30 and info["completed"] in (True, False)
    # seed 5 is highway-env's own reset(seed=5): the same traffic as the stock env's, in our frame
    stock = make_stock(env_id)
    stock.reset(seed=5)
    base = stock.unwrapped
    x0 = base.vehicle.position[0]
    others = [v for v in base.road.vehicles if v is not base.vehicle]
    expected = np.array([[v.position[0] - x0, 8.0 - v.position[1], v.speed] for v in others])
    env.reset(seed=5)
    assert env.scene.traffic.shape[0] == len(others) + static_rows
    assert np.allclose(env.scene.traffic[:len(others), [0, 1, 3]], expected)
    stock.close()
    env.close()


def test_lanes_reward_and_termination_are_highway_envs():
    env = make_scenario(FAST)
    env.reset(seed=0)
    sim = env.simulator
    # our lane 0 (rightmost) is highway-env's lane n - 1 (its right-lane reward favours the largest index)
    assert sim.base.vehicle.lane_index[2] == env.config.n_lanes - 1 - env.scene.ego_lane
    rewards, info, terminated = [], {}, False
    for _ in range(env.config.max_steps):  # holding 25 m/s in one lane: the stock traffic runs into the ego
        _, r, terminated, truncated, info = env.step(_hold_speed(env))
        rewards.append(r)
        assert r == info["highway_env_reward"] and 0.0 <= r <= 1.0
        if terminated or truncated:
            break
    assert terminated and info["highway_env_crashed"] and not info["completed"]
    assert info["highway_env_return_weight"] == pytest.approx(0.1)
    env.close()


def test_greedy_tendency_drives_it_and_the_log_keeps_the_envs_accounting(tmp_path):
    configs = resolve_configs(FAST, duration_s=2.0)
    env = make_scenario(FAST, config=configs.scenario_config)
    agent = make_agent("tendency", configs.planner_config, env.config.n_lanes, "greedy")
    log = run_episode(env, agent, seed=1)
    s = log.summary()
    assert not s["collided"] and s["steps"] == 20 and np.isfinite(np.asarray(log.control)).all()
    h = s["highway_env"]
    assert h["env_steps"] == 20 and h["episode_s"] == pytest.approx(2.0) and not h["crashed"]
    assert h["return"] == pytest.approx(0.1 * h["reward_sum"]) and 0.0 < h["return"] <= 2.0
    log.save(tmp_path, 0)  # a continued evaluation reads the same accounting back
    assert type(log).load(tmp_path / "episode_000.npz").summary()["highway_env"] == h
    m = aggregate([log])["highway_env"]
    assert m["episodes"] == 1 and m["mean_return"] == pytest.approx(h["return"]) and m["crashes"] == 0
    env.close()


def test_cli_lists_and_evaluates_it(tmp_path, capsys):
    assert main(["scenarios"]) == 0
    assert f"{FAST} " in capsys.readouterr().out
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", FAST, "--episodes", "1", "--duration", "2",
                 "--seed", "0", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["highway_env"]["episodes"] == 1 and "highway_env" in m["per_episode"][0]
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["highway_env"]["env_id"] == "highway-fast-v0"
    assert cfg["highway_env"]["changed"]["simulation_frequency"] == {**cfg["highway_env"]["changed"][
        "simulation_frequency"], "stock": 5, "used": 10}
    assert cfg["scenario_config"]["simulator"] == "highway-env"


def test_unknown_env_id_is_refused_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", "highway-env:roundabout-v0", "--episodes", "1",
                 "--seed", "0",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--scenario" in err and FAST in err
    assert not out.exists()
    with pytest.raises(ConfigError, match="simulator"):
        resolve_configs(FAST, scenario_settings={"simulator": "highway"})


def test_the_shipped_model_drives_highway_v0_through_a_lane_window(tmp_path, capsys):
    out = tmp_path / "learned"
    assert main(["evaluate", "--agent", "tendency", "--scenario", "highway-env:highway-v0", "--episodes", "1",
                 "--duration", "0.5", "--seed", "0", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["collisions"] == 0 and m["tendency"] == "learned" and len(m["time_in_lane"]) == 4
    assert "trained on dense-highway/paper" in capsys.readouterr().err
    assert main(["evaluate", "--agent", "tendency", "--online", "--scenario", "highway-env:highway-v0",
                 "--episodes", "1", "--seed", "0", "--out", str(tmp_path / "online")]) == 2
    assert "--online: not on highway-env:highway-v0" in capsys.readouterr().err
    assert not (tmp_path / "online").exists()
