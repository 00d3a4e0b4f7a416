"""The relaxed rung behind a slower car that cut in (docs/design.md, "Why the SQP is not the default yet").

Episode 0 of ``tendency evaluate --agent mpc --scenario cut-in --seed 0``: a slower car cuts in 1.6 m ahead of the
bumper, the following distance is unreachable even braking at the NLP's 3 m/s^2, and the relaxed rung answers.
The SQP solves the relaxed problem at every such step, and with the default terminal stopping rows its plans
brake at 3 m/s^2 and swerve against the constant-velocity prediction of the cut-in car until it is too late
(IPOPT's relaxed rung runs out of iterations there and the emergency plan brakes at 6 m/s^2). Stopping rows at
every step hand those steps to the emergency plan: no collision.
"""
from __future__ import annotations

import dataclasses

import pytest

from tendency.agents.planner_agents import MpcAgent
from tendency.evaluation.rollout import episode_seeds, run_episode
from tendency.realtime import thaw
from tendency.resolve import planner_limits_from
from tendency.scenarios import make_scenario


def drive_cut_in_episode_0(**planner):
    env = make_scenario("cut-in")
    config = dataclasses.replace(planner_limits_from(env.unwrapped.config), **planner)
    try:
        return run_episode(env, MpcAgent(config), episode_seeds(0, 10)[0])
    finally:
        thaw()


def test_cut_in__the_sqp_with_every_step_stopping_rows_stays_clear():
    log = drive_cut_in_episode_0(solver="sqp", stopping_rows="every-step", lead_brake_decel=9.0)
    assert not log.collided and min(log.min_gap_m) > 1.0


@pytest.mark.xfail(strict=True, reason="known: the SQP's relaxed rung with terminal stopping rows (see module doc)")
def test_cut_in__the_sqp_with_terminal_stopping_rows_stays_clear():
    log = drive_cut_in_episode_0(solver="sqp")
    assert not log.collided


def test_cut_in__ipopt_with_terminal_stopping_rows_stays_clear():
    log = drive_cut_in_episode_0(solver="ipopt")
    assert not log.collided and min(log.min_gap_m) > 1.0
