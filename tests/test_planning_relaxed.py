"""The relaxed rung behind a slower car that cut in (docs/design.md, "What the relaxed rung may give up").

Episode 0 of ``tendency evaluate --agent mpc --scenario cut-in --seed 0``: a slower car cuts in 1.6 m ahead of the
bumper, the following distance is unreachable even braking at the NLP's 3 m/s^2, and the relaxed rung answers.
The SQP solves the relaxed problem at every such step: plans that brake at 3 m/s^2, give up metres of the
following distance and swerve toward the next lane against the constant-velocity prediction of the cut-in car.
Accepting them collides (IPOPT's relaxed rung ran out of iterations there, and the emergency plan braked at
6 m/s^2). Two checks of a plan turn them down, each enough here: a relaxed plan that gives up following distance
must keep the ego able to stop behind the leader (``relaxed_min_stop_gap``), and no plan may move into a lane in
front of a car there that could not stop behind it (``follower_brake_decel``). The default's stopping rows at
every step keep clear even without them; with the paper's terminal rows (``TERMINAL``) the checks are what does.
"""
from __future__ import annotations

import dataclasses

from tendency.agents.planner_agents import MpcAgent
from tendency.episodes import episode_seeds
from tendency.evaluation.rollout import run_episode
from tendency.realtime import thaw
from tendency.resolve import planner_limits_from
from tendency.scenarios import make_scenario

TERMINAL = {"stopping_rows": "terminal", "lead_brake_decel": 6.0}  # configs/stopping_rows_terminal.yaml


def drive_cut_in_episode_0(**planner):
    env = make_scenario("cut-in")
    config = dataclasses.replace(planner_limits_from(env.unwrapped.config), **planner)
    try:
        return run_episode(env, MpcAgent(config), episode_seeds(0, 10)[0])
    finally:
        thaw()


def test_cut_in__the_default_planner_stays_clear():
    log = drive_cut_in_episode_0()
    assert not log.collided and min(log.min_gap_m) > 0.8


def test_cut_in__terminal_rows_without_either_check_the_relaxed_plans_collide():
    log = drive_cut_in_episode_0(relaxed_min_stop_gap=None, follower_brake_decel=None, **TERMINAL)
    assert log.collided


def test_cut_in__terminal_rows_the_stopping_gap_of_relaxed_plans_alone_keeps_clear():
    log = drive_cut_in_episode_0(follower_brake_decel=None, **TERMINAL)
    assert not log.collided and min(log.min_gap_m) > 1.0


def test_cut_in__every_step_stopping_rows_keep_clear_even_without_either_check():
    log = drive_cut_in_episode_0(relaxed_min_stop_gap=None, follower_brake_decel=None)
    assert not log.collided and min(log.min_gap_m) > 1.0


def test_cut_in__ipopt_stays_clear():
    log = drive_cut_in_episode_0(solver="ipopt")
    assert not log.collided and min(log.min_gap_m) > 1.0
