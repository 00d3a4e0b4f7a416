"""The clairvoyant look-ahead over the greedy rule (tendency.evaluation.lookahead): its copies drive exactly what
the episode then drives, it keeps the rule unless an option gains more than the margin, and it stays safe."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tendency.episodes import episode_seeds
from tendency.evaluation.agents import AgentFlags
from tendency.evaluation.lookahead import GREEDY, LookaheadAgent
from tendency.evaluation.rollout import run_episode
from tendency.evaluation.runner import AgentRecipe
from tendency.perception.scene import S


@pytest.fixture(scope="module")
def built():
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario="dense-highway",
                         variant="paper", duration_s=8.0)
    greedy, env = recipe.build()
    return greedy, recipe.build()[0], env


def test_an_options_copy_drives_bit_for_bit_what_the_episode_then_drives(built):
    greedy, inner, env = built
    agent = LookaheadAgent(inner, every_s=2.0, horizon_s=3.0, hold_s=1.0).bind(env)
    seed = episode_seeds(0, 1)[0]
    env.reset(seed=seed)
    agent.reset()
    for _ in range(5):  # a few steps in: the planner's warm start and track memory are part of the copy
        env.step(np.asarray(inner.act(env.unwrapped.scene).control, dtype=np.float32))
    start = float(env.unwrapped.scene.ego[S])
    progress = agent._rollout(GREEDY)
    assert float(env.unwrapped.scene.ego[S]) == start  # the copies drove, not the env
    for _ in range(30):  # 3 s of the greedy rule, as the option's copy drove them
        env.step(np.asarray(inner.act(env.unwrapped.scene).control, dtype=np.float32))
    assert float(env.unwrapped.scene.ego[S]) - start == progress


def test_the_rule_is_kept_unless_an_option_gains_more_than_the_margin(built):
    _, inner, env = built
    seed = episode_seeds(0, 1)[0]
    never = LookaheadAgent(inner, every_s=2.0, horizon_s=3.0, hold_s=1.0, margin_m=math.inf).bind(env)
    greedy_log = run_episode(env, built[0], seed).summary()
    never_log = run_episode(env, never, seed).summary()
    assert never.stats.decisions == 4 and never.stats.overrides == 0
    assert never_log["mean_speed_mps"] == greedy_log["mean_speed_mps"]  # with no override it is the rule


def test_the_look_ahead_drives_without_a_collision_and_counts_its_decisions(built):
    _, inner, env = built
    agent = LookaheadAgent(inner, every_s=2.0, horizon_s=3.0, hold_s=1.0, margin_m=0.0).bind(env)
    log = run_episode(env, agent, episode_seeds(0, 2)[1]).summary()
    assert not log["collided"] and not log["off_road"]
    assert agent.stats.decisions == 4 and len(agent.stats.gains_m) == agent.stats.overrides
    arrays = agent.stats.arrays()  # the decisions' scenes and every option's progress, for a learner to read
    m = env.unwrapped.scene.lane_map.n_lanes
    assert arrays["progress_m"].shape == (4, 1 + m) and arrays["ego"].shape == (4, 4)
    assert arrays["traffic"].shape[0] == 4 and np.isfinite(arrays["traffic"][0, 0]).all()


def test_bad_settings_are_refused(built):
    with pytest.raises(ValueError, match="hold_s"):
        LookaheadAgent(built[1], horizon_s=2.0, hold_s=3.0)
