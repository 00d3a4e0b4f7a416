"""The learned tendency on roads of any lane count: the lane window's mapping (wider roads: lanes of the road;
narrower ones: "no lane" entries), the shipped 3-lane model driving 2- and 4-lane highway-env roads, the CLI,
and the stress suite's ``lanes`` family driving the learned model."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import make_scene
from tendency.learning.features import layout
from tendency.agents.lane_window import (LaneWindowTendency, padded_features, padded_window_start, road_tendency,
                                         window_start)
from tendency.cli import main
from tendency.evaluation.agents import AgentFlags, evaluation_agent
from tendency.evaluation.rollout import run_episode
from tendency.learning.config import FeatureConfig
from tendency.learning.features import feature_names, tendency_features
from tendency.perception.scene import LaneMap
from tendency.planning.weights import lane_coordinate
from tendency.scenarios import make_scenario


# --- the mapping ----------------------------------------------------------------------------------
@pytest.mark.parametrize("ego_lane,first,lanes", [
    (0, 0, (2, 1, 0)),  # rightmost lane of 5: window lanes 0-2 (the ego in the window's right lane)
    (4, 2, (4, 3, 2)),  # leftmost lane of 5: window lanes 2-4
    (2, 1, (3, 2, 1)),  # the middle: window lanes 1-3, centred on the ego
])
def test_window__five_lane_road_edges(ego_lane, first, lanes):
    assert window_start(ego_lane, 5, 3) == first
    for window_eps, lane in zip((1.0, 0.0, -1.0), lanes):  # left / middle / right of the window
        assert lane_coordinate(road_tendency(window_eps, first, 3, 5), 5) == pytest.approx(lane)


@pytest.mark.parametrize("ego_lane,first", [(0, -1), (1, 0)])
def test_window__two_lane_road_points_only_at_its_lanes(ego_lane, first):
    assert padded_window_start(ego_lane, 2, 3) == first  # the ego in the window's middle lane
    other = 1 - ego_lane
    toward_pad = -1.0 if first < 0 else 1.0  # the window lane beyond the road's edge
    assert lane_coordinate(road_tendency(toward_pad, first, 3, 2), 2) == pytest.approx(ego_lane)
    assert lane_coordinate(road_tendency(0.0, first, 3, 2), 2) == pytest.approx(ego_lane)
    assert lane_coordinate(road_tendency(-toward_pad, first, 3, 2), 2) == pytest.approx(other)
    for eps in np.linspace(-1.0, 1.0, 21):  # every window tendency lands on the road's lane coordinates
        assert 0.0 <= lane_coordinate(road_tendency(eps, first, 3, 2), 2) <= 1.0
    assert padded_window_start(0, 1, 3) == -1 and road_tendency(0.7, -1, 3, 1) == 0.0


def _padded_two_lanes(planner, cfg, ego_lane, *, follower=False, horizon_progress=None):
    """A 2-lane scene's state (a car ahead in the other lane, optionally a follower in the ego's) padded into a
    3-lane window: (the road's state, the window's first lane, the window's entries by name, the road's)."""
    lanes = LaneMap(n_lanes=2)
    ego_d = float(lanes.centres[ego_lane])
    traffic = [[40.0, float(lanes.centres[1 - ego_lane]), 0.0, 8.0]] + ([[-30.0, ego_d, 0.0, 12.0]] if follower else [])
    scene = make_scene([0.0, ego_d, 0.0, 10.0], traffic, lane_map=lanes)
    obs = tendency_features(scene, planner.select(scene), cfg, vehicle_length=5.0, v_max=20.0,
                            progress=np.array([30.0, 40.0]), horizon_progress=horizon_progress)
    first = padded_window_start(ego_lane, 2, 3)
    padded = padded_features(obs, 2, first, 3, layout(cfg))
    names = feature_names(3, cfg)
    assert padded.shape == (len(names),)
    return obs, first, dict(zip(names, padded.tolist())), dict(zip(feature_names(2, cfg), obs.tolist()))


@pytest.mark.parametrize("ego_lane", [0, 1])
def test_padded_features__no_lane_reads_closed_and_beyond_the_road(planner, ego_lane):
    cfg = FeatureConfig()
    obs, first, got, real = _padded_two_lanes(planner, cfg, ego_lane)
    pad = 0 if first < 0 else 2  # the window lane with no road lane
    assert got[f"D_{pad}"] == 0.0 and got[f"V_{pad}"] == -1.0 and got[f"P_{pad}"] == -1.0
    assert got[f"L_{pad}"] == (0.0 if pad == 0 else 1.0)  # right of the road reads 0, left of it 1
    for j in range(2):  # the road's lanes keep their entries
        for kind in "DLVP":
            assert got[f"{kind}_{j - first}"] == pytest.approx(real[f"{kind}_{j}"])
    assert got["ego_speed"] == pytest.approx(real["ego_speed"])
    paper = FeatureConfig(ego_speed=False, relative_speeds=False, interaction_progress=False)
    core = padded_features(obs[:4], 2, first, 3, layout(paper))
    assert core.shape == (6,) and core[2 * pad] == 0.0
    with pytest.raises(ValueError):
        padded_features(obs, 2, first, 3, layout(paper))


@pytest.mark.parametrize("ego_lane", [0, 1])
def test_padded_features__the_outcome_blocks_read_closed_too(planner, ego_lane):
    """The longer roll-outs, the gaps behind and the lane flow of a "no lane" entry read blocked: no progress,
    no gap behind, a follower closing at full speed, the slowest flow."""
    cfg = FeatureConfig(progress_horizons_s=(16.0,), rear=True, lane_flow=True, residual=True)
    _, first, got, real = _padded_two_lanes(planner, cfg, ego_lane, follower=True,
                                            horizon_progress=[np.array([60.0, 90.0])])
    pad = 0 if first < 0 else 2
    assert (got[f"P16s_{pad}"], got[f"R_{pad}"], got[f"W_{pad}"], got[f"F_{pad}"]) == (-1.0, 0.0, 1.0, -1.0)
    for j in range(2):
        for kind in ("P16s", "R", "W", "F"):
            assert got[f"{kind}_{j - first}"] == pytest.approx(real[f"{kind}_{j}"])
    # the rule's tendency (toward lane 1, the one with more progress) points at the same lane in the window
    assert real["rule_tendency"] == pytest.approx(1.0)
    assert lane_coordinate(got["rule_tendency"], 3) == pytest.approx(1 - first)


# --- the shipped 3-lane model on 2 and 4 lanes ----------------------------------------------------
@pytest.mark.parametrize("n_lanes", [2, 4])
def test_learned_model__drives_another_lane_count_on_highway_env(n_lanes):
    setup = evaluation_agent(AgentFlags(agent="tendency"), scenario="dense-highway", variant="paper", duration_s=3.0,
                             sections={"scenario": {"n_lanes": n_lanes}})
    assert setup.tendency == "learned" and setup.scenario_config.n_lanes == n_lanes
    source = setup.learned.source
    assert isinstance(source, LaneWindowTendency) and source.window == 3
    seen = []
    decide = source.inner.decide
    source.inner.decide = lambda obs: seen.append(np.array(obs)) or decide(obs)  # spy on the padded state (2 lanes)
    log = run_episode(make_scenario("dense-highway", config=setup.scenario_config), setup.agent, seed=0)
    assert log.steps == 30 and not log.collided and not log.off_road
    eps = np.array(log.tendency)
    assert np.all(np.isfinite(eps)) and np.all(np.abs(eps) <= 1.0)
    weights = np.array(log.lane_weights)
    assert weights.shape == (30, n_lanes) and np.all(np.isfinite(weights))
    assert np.all(np.array(log.lane) >= 0) and np.all(np.array(log.lane) < n_lanes)
    if n_lanes == 2:  # the network saw 3 lanes, one of them a closed "no lane" entry
        assert seen and all(o.shape == (13,) and min(o[0], o[4]) == 0.0 for o in seen)


def test_learned_model__online_on_a_narrower_road_is_refused(capsys, tmp_path):
    (tmp_path / "c.yaml").write_text("scenario:\n  n_lanes: 2\n")
    out = tmp_path / "eval"
    assert main(["evaluate", "--agent", "tendency", "--online", "--scenario", "dense-highway", "--config",
                 str(tmp_path / "c.yaml"), "--episodes", "1", "--seed", "0", "--duration", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--online" in err[0] and "no lane" in err[0]
    assert not out.exists()


def test_learned_model__online_on_a_wider_road_learns_through_the_window(tmp_path):
    from tendency.learning.policy import OnlineTendencyLearner

    setup = evaluation_agent(AgentFlags(agent="tendency", online=True), scenario="dense-highway", variant="paper",
                             duration_s=2.0, scenario_settings={"n_lanes": 4})
    source = setup.agent.tendency_source
    assert isinstance(source, LaneWindowTendency) and isinstance(source.inner, OnlineTendencyLearner)
    assert setup.learned.learner is source.inner and setup.learned.windowed
    env = make_scenario("dense-highway", config=setup.scenario_config)
    run_episode(env, setup.agent, seed=0)
    env.close()
    learner = source.inner
    assert learner.transitions == 19  # 20 steps, the last one without a successor
    buffer = learner.model.replay_buffer
    assert buffer.size() == 19 and buffer.observations.shape[-1] == 13  # the 3-lane window's state


def test_cli_evaluate__learned_tendency_on_four_lanes(tmp_path):
    (tmp_path / "c.yaml").write_text("scenario:\n  n_lanes: 4\n")
    out = tmp_path / "eval"
    assert main(["evaluate", "--agent", "tendency", "--scenario", "dense-highway", "--config", str(tmp_path / "c.yaml"),
                 "--episodes", "1", "--seed", "0", "--duration", "2", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["tendency"] == "learned"
    log = np.load(out / "episodes" / "episode_000.npz")
    assert int(log["n_lanes"]) == 4 and np.all(np.isfinite(log["tendency"]))


# --- the stress suite's lanes family --------------------------------------------------------------
def test_stress_lanes_family__drives_the_learned_model_and_says_so():
    from tendency.stress.runner import AgentChoice, build_agent, driver_label

    choice = AgentChoice(agent="tendency")
    assert choice.flags(4).tendency is None  # not the greedy rule
    built = build_agent(choice, 2, duration_s=2.0)
    assert built.tendency == "learned" and isinstance(built.agent.tendency_source, LaneWindowTendency)
    assert driver_label(choice, 2, built.agent) == "tendency: learned tendency through a 3-lane window on 2 lanes"
    assert driver_label(choice, 3) == "tendency"
