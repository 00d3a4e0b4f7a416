"""Tendency features s^eps, reward terms, convergence and the learning config, on hand-made data."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import make_scene

from tendency.errors import ConfigError
from tendency.learning.config import FeatureConfig, RewardConfig, learning_config_from, read_training_file
from tendency.learning.harness.curves import moving_average, plateau_and_convergence
from tendency.learning.features import feature_bounds, feature_names, front_gaps, tendency_features
from tendency.learning.reward import (preferred_lane, proximity_penalty, reward_terms, speed_reward,
                                      tendency_reward)
from tendency.perception.selection import select_potential_impact

L_VEH, V_MAX = 5.0, 20.0


PAPER_STATE = FeatureConfig(ego_speed=False, relative_speeds=False, interaction_progress=False)  # s^eps = [D_1, L_1, ..., D_m, L_m]


def features_of(scene, config=PAPER_STATE):
    impact = select_potential_impact(scene)
    return tendency_features(scene, impact, config, vehicle_length=L_VEH, v_max=V_MAX), impact


# --- features ---------------------------------------------------------------------------------------
def test_features__gap_and_lateral_offset_per_lane():
    # ego in the middle lane; right lane: a car 30 m ahead (gap 25 m); middle: free; left: 60 m ahead, d = 7.2
    scene = make_scene([0, 3.5, 0, 10], [[30, 0, 0, 8], [60, 7.2, 0, 9], [-20, 3.5, 0, 9]])
    obs, _ = features_of(scene)
    np.testing.assert_allclose(obs, [0.25, 0.0, 1.0, 0.5, 0.55, 1.0], atol=1e-6)
    assert obs.dtype == np.float32


def test_features__free_lane_reads_one_and_its_centre_offset():
    scene = make_scene([0, 0.5, 0, 10])  # ego slightly left of the right lane's centre, empty road
    obs, _ = features_of(scene)
    d_rel = np.array([0.0, 3.5, 7.0]) - 0.5
    np.testing.assert_allclose(obs[0::2], 1.0)
    np.testing.assert_allclose(obs[1::2], (np.clip(d_rel, -3, 3) + 3) / 6, atol=1e-6)


def test_features__car_alongside_reads_zero_gap_and_far_cars_saturate():
    scene = make_scene([0, 3.5, 0, 10], [[2.0, 7.0, 0, 10], [400.0, 0.0, 0, 10]])  # alongside left; right out of range
    obs, impact = features_of(scene)
    assert obs[4] == 0.0  # D_2: the car alongside has a negative bumper gap
    assert obs[0] == 1.0  # D_0: beyond sensing range = free lane
    assert np.isinf(front_gaps(scene, impact, L_VEH)[1])


def test_features__extras_are_named_bounded_and_ordered():
    cfg = FeatureConfig(ego_speed=True, relative_speeds=True, interaction_progress=False)
    assert feature_names(3, cfg) == ("D_0", "L_0", "D_1", "L_1", "D_2", "L_2", "V_0", "V_1", "V_2", "ego_speed")
    scene = make_scene([0, 3.5, 0, 10], [[30, 0, 0, 6], [40, 3.5, 0, 40]])
    obs, _ = features_of(scene, cfg)
    np.testing.assert_allclose(obs[6:], [-0.2, 1.0, 1.0, 0.5], atol=1e-6)  # (6-10)/20, clipped 30/20, free lane, 10/20
    low, high = feature_bounds(3, cfg)
    assert obs.shape == low.shape and np.all(obs >= low) and np.all(obs <= high)


def test_features__interaction_progress_is_relative_to_the_own_lane_and_clipped():
    cfg = FeatureConfig()  # the default state: every extra, progress last
    assert feature_names(3, cfg)[-3:] == ("P_0", "P_1", "P_2")
    scene = make_scene([0, 3.5, 0, 10], [[30, 0, 0, 6], [40, 3.5, 0, 12]])
    impact = select_potential_impact(scene)
    progress = np.array([50.0, 70.0, 200.0])  # right lane 20 m behind the own lane, left lane far ahead
    obs = tendency_features(scene, impact, cfg, vehicle_length=L_VEH, v_max=V_MAX, progress=progress)
    np.testing.assert_allclose(obs[-3:], [-20.0 / cfg.progress_scale_m, 0.0, 1.0], atol=1e-6)
    low, high = feature_bounds(3, cfg)
    assert obs.shape == low.shape and np.all(obs >= low) and np.all(obs <= high)
    with pytest.raises(ValueError, match="progress"):
        tendency_features(scene, impact, cfg, vehicle_length=L_VEH, v_max=V_MAX)


def test_features__outcome_blocks_are_named_and_read_what_the_rule_does_not_see():
    """The longer roll-outs (one block per horizon), the gap behind and the follower's closing speed per lane, and
    the lane's flow (mean speed of its traffic ahead) -- appended after the default state, in that order."""
    cfg = FeatureConfig(progress_horizons_s=(16.0, 24.0), rear=True, lane_flow=True)
    names = feature_names(3, cfg)
    assert names[:13] == feature_names(3, FeatureConfig())  # the default state first, unchanged
    assert names[13:] == ("P16s_0", "P16s_1", "P16s_2", "P24s_0", "P24s_1", "P24s_2", "R_0", "R_1", "R_2",
                          "W_0", "W_1", "W_2", "F_0", "F_1", "F_2")
    # ego in the middle lane at 10 m/s; right lane: a slow car 30 m ahead and a fast one 80 m ahead; middle lane:
    # a follower 25 m behind (gap 20 m) at 14 m/s; left lane free ahead, nobody behind
    scene = make_scene([0, 3.5, 0, 10], [[30, 0, 0, 6], [80, 0, 0, 14], [-25, 3.5, 0, 14], [150, 7.0, 0, 30]])
    impact = select_potential_impact(scene)
    progress = np.array([50.0, 70.0, 80.0])
    obs = tendency_features(scene, impact, cfg, vehicle_length=L_VEH, v_max=V_MAX, progress=progress,
                            horizon_progress=[progress * 2, progress * 3])
    got = dict(zip(names, obs.tolist()))
    assert got["P16s_0"] == pytest.approx(-40.0 / cfg.progress_scale_m) and got["P24s_0"] == -1.0  # -60 m, clipped
    assert got["R_1"] == pytest.approx(20.0 / cfg.max_distance_m) and got["W_1"] == pytest.approx(4.0 / V_MAX)
    assert got["R_2"] == 1.0 and got["W_2"] == -1.0  # nobody behind: all the room, nothing closing
    assert got["F_0"] == pytest.approx(0.0)  # (6 + 14) / 2 = 10 m/s, the ego's own speed
    assert got["F_1"] == 1.0  # no traffic ahead in the own lane within reach
    assert got["F_2"] == 1.0  # the left lane's car is beyond max_distance_m
    low, high = feature_bounds(3, cfg)
    assert obs.shape == low.shape and np.all(obs >= low) and np.all(obs <= high)
    with pytest.raises(ValueError, match="horizon"):
        tendency_features(scene, impact, cfg, vehicle_length=L_VEH, v_max=V_MAX, progress=progress)


def test_scene_features__rolls_the_interaction_model_out_at_every_horizon(planner):
    from tendency.learning.features import scene_features
    from tendency.planning.nmpc import interaction_progress

    cfg = FeatureConfig(progress_horizons_s=(16.0,), rear=True, lane_flow=True)
    scene = make_scene([0, 3.5, 0, 10], [[30, 0, 0, 6], [40, 3.5, 0, 12], [-25, 7.0, 0, 14]])
    impact = planner.select(scene)
    obs, progress = scene_features(planner.config, scene, impact, cfg, vehicle_length=L_VEH, v_max=V_MAX)
    np.testing.assert_array_equal(progress, interaction_progress(planner.config, scene, impact, 8.0))
    long = interaction_progress(planner.config, scene, impact, 16.0)
    expected = tendency_features(scene, impact, cfg, vehicle_length=L_VEH, v_max=V_MAX, progress=progress,
                                 horizon_progress=[long])
    np.testing.assert_array_equal(obs, expected)
    assert long[0] > progress[0]  # the longer roll-out goes further


# --- reward terms -----------------------------------------------------------------------------------
def test_speed_reward__is_rho_s_v_over_vmax():
    assert speed_reward(10.0, 20.0) == pytest.approx(0.65)
    assert speed_reward(0.0, 20.0) == 0.0


def test_proximity_penalty__inverse_square_with_floor():
    ego = np.array([0.0, 0.0, 0.0, 10.0])
    others = np.array([[3.0, 4.0, 0, 8], [-6.0, 8.0, 0, 8]])
    assert proximity_penalty(ego, others) == pytest.approx(-0.08 / 25 - 0.08 / 100)
    assert proximity_penalty(ego, np.array([[0.1, 0.0, 0, 0]])) == pytest.approx(-0.08)  # floored at 1 m
    assert proximity_penalty(ego, np.zeros((0, 4))) == 0.0


def test_preferred_lane__freest_reachable_lane_with_margin():
    kw = dict(max_distance=100.0, margin=10.0, enter_gap=5.0)
    assert preferred_lane(np.array([50.0, 10.0, np.inf]), 1, **kw) == 2  # left is wide open
    assert preferred_lane(np.array([50.0, 10.0, 15.0]), 1, **kw) == 0  # right freer by more than the margin
    assert preferred_lane(np.array([12.0, 10.0, 15.0]), 1, **kw) == 1  # nothing freer by 10 m: keep the lane
    assert preferred_lane(np.array([np.inf, 10.0, np.inf]), 1, **kw) == 2  # tie: overtake on the left
    assert preferred_lane(np.array([150.0, 200.0, np.inf]), 0, **kw) == 0  # all beyond D_max: equally open


def test_preferred_lane__cannot_enter_or_cross_a_lane_with_a_car_alongside():
    kw = dict(max_distance=100.0, margin=10.0, enter_gap=5.0)
    assert preferred_lane(np.array([10.0, -2.0, np.inf]), 0, **kw) == 0
    assert preferred_lane(np.array([10.0, 30.0, np.inf]), 0, **kw) == 2


def test_tendency_reward__peaks_where_the_tendency_points_at_the_preferred_lane():
    eps = np.linspace(-1, 1, 201)
    for target, best in ((0, -1.0), (1, 0.0), (2, 1.0)):
        r = np.array([tendency_reward(e, target, 3) for e in eps])
        assert eps[np.argmax(r)] == pytest.approx(best)
        assert r.max() == pytest.approx(20 * 0.025 / 2)
        assert np.all(np.abs(r) <= 20 * 0.025 / 2 + 1e-12)
    assert tendency_reward(0.3, 0, 1) == 0.0  # one lane: no direction


def test_tendency_reward__two_lanes_unscaled_is_paper_eq31():
    for eps in (-1.0, -0.2, 0.5, 1.0):
        c = (eps + 1) / 2  # lane coordinate in [0, 1]
        assert tendency_reward(eps, 0, 2, 20, 1.0) == pytest.approx(-20 * c + 10)  # left closed: go right
        assert tendency_reward(eps, 1, 2, 20, 1.0) == pytest.approx(20 * c - 10)  # right closed: go left


def test_reward__tendency_term_does_not_drown_the_speed_term():
    cfg = RewardConfig()
    span_dt = cfg.tendency_weight * cfg.tendency_scale  # max - min of r_dt
    # crawling at 3 m/s vs the desired 15 m/s is worth more than any tendency term
    assert speed_reward(15, V_MAX) - speed_reward(3, V_MAX) > span_dt


def test_reward_terms__sum_and_weights():
    ego = np.array([0.0, 3.5, 0.0, 10.0])
    terms = reward_terms(speed=10.0, v_max=20.0, ego=ego, neighbours=np.array([[10.0, 3.5, 0, 8]]), tendency=0.0,
                         target_lane=1, n_lanes=3, config=RewardConfig())
    assert terms.speed == pytest.approx(0.65)
    assert terms.proximity == pytest.approx(-0.0008)
    assert terms.tendency == pytest.approx(0.25)
    assert terms.total == pytest.approx(0.65 - 0.0008 + 0.25)


# --- convergence ------------------------------------------------------------------------------------
def test_moving_average__trailing_window():
    np.testing.assert_allclose(moving_average(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_convergence__first_step_after_which_the_average_stays_near_the_plateau():
    steps = np.arange(1, 41) * 250  # 40 episodes over 10 000 steps
    returns = np.where(steps < 5000, steps / 5000 * 100, 100.0)
    plateau, converged = plateau_and_convergence(steps, returns, total_steps=10_000, window=1,
                                                 plateau_fraction=0.2, tolerance=0.05)
    assert plateau == pytest.approx(100.0)
    assert converged == 4750  # 95 is the first value within 5 % of 100
    returns[-1] = 50.0  # the last point leaves the band: not converged
    assert plateau_and_convergence(steps, returns, total_steps=10_000, window=1, plateau_fraction=0.2,
                                   tolerance=0.05)[1] is None
    assert plateau_and_convergence(np.zeros(0), np.zeros(0), total_steps=1, window=1, plateau_fraction=0.2,
                                   tolerance=0.05) == (None, None)


# --- config -----------------------------------------------------------------------------------------
def test_learning_config__defaults_are_the_papers():
    cfg = learning_config_from({})
    assert cfg.sac.gamma == 0.99 and cfg.sac.batch_size == 256 and cfg.training.total_steps == 10_000
    assert cfg.sac.actor_layers == (256, 256) and cfg.sac.critic_layers == (256,)
    assert (cfg.reward.speed_weight, cfg.reward.proximity_weight, cfg.reward.tendency_weight) == (1.3, -0.08, 20.0)


@pytest.mark.parametrize("data,needle", [
    ({"sac": {"bogus": 1}}, "'sac.bogus'"),
    ({"sac": {"gamma": 1.0}}, "'sac.gamma'"),
    ({"sac": {"batch_size": 0}}, "'sac.batch_size'"),
    ({"sac": {"ent_coef": "hot"}}, "'sac.ent_coef'"),
    ({"training": {"total_steps": -5}}, "'training.total_steps'"),
    ({"reward": {"tendency_scale": -1.0}}, "'reward.tendency_scale'"),
    ({"features": {"max_distance_m": 0}}, "'features.max_distance_m'"),
    ({"features": {"ego_speed": "yes"}}, "'features.ego_speed'"),
    ({"reward": {"open_lane_rule": "widest"}}, "'reward.open_lane_rule' = 'widest': allowed: progress, gap"),
    ({"reward": {"lookahead_s": 0}}, "'reward.lookahead_s'"),
    ({"features": {"progress_horizons_s": [16, -1]}}, "'features.progress_horizons_s'"),
    ({"features": {"progress_horizons_s": [16, 16]}}, "each horizon at most once"),
    ({"features": {"progress_horizons_s": 16}}, "'features.progress_horizons_s'"),
])
def test_learning_config__bad_values_name_the_key(data, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        learning_config_from(data)


def test_training_file__unknown_section_is_refused(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("sac: {gamma: 0.9}\nlearner: {}\n")
    with pytest.raises(ConfigError, match="unknown section 'learner'"):
        read_training_file(path)
    assert learning_config_from({"sac": {"ent_coef": 0.1}}).sac.ent_coef == 0.1


def test_network_tendency__residual_adds_to_the_rule_and_clips():
    from tendency.learning.features import network_tendency

    plain, residual = FeatureConfig(), FeatureConfig(residual=True)
    obs = np.array([0.1, 0.2, 0.5], dtype=np.float32)  # ... ending with the rule's tendency 0.5
    assert network_tendency(obs, -0.3, plain) == pytest.approx(-0.3)
    assert network_tendency(obs, -0.3, residual) == pytest.approx(0.2)
    assert network_tendency(obs, 0.9, residual) == 1.0
    assert feature_names(3, residual)[-1] == "rule_tendency"
    with pytest.raises(ConfigError, match="features.residual"):
        learning_config_from({"features": {"residual": True, "interaction_progress": False}})
