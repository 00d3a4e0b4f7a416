"""Lateral motion prediction of the selected traffic (prediction/motion.py) and its use in the planner's step."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import make_scene
from tendency.perception.scene import LaneMap
from tendency.prediction.motion import constant_velocity_lateral, lane_change_lateral, predict_lateral

LANES = LaneMap(n_lanes=3, lane_width=3.5, right_edge=-1.75)
T = 0.1 * np.arange(1, 31)


def _car(d, lateral_speed, speed=10.0):
    return np.array([20.0, d, np.arcsin(lateral_speed / speed), speed])


def test_constant_velocity__the_planners_former_formula():
    car = _car(1.0, 1.2)
    d, heading = constant_velocity_lateral(car, T)
    assert np.array_equal(d, car[1] + car[3] * np.sin(car[2]) * T) and np.all(heading == car[2])


def test_lane_change__a_car_cutting_in_settles_on_the_target_lane_centre():
    car = _car(5.6, -1.5)  # left lane (centre 7.0), moving right toward the middle lane
    d, heading = lane_change_lateral(car, T, LANES, time_constant_s=0.5)
    assert d[-1] == pytest.approx(3.5, abs=0.05)  # constant velocity would say 5.6 - 4.5 = 1.1 (the right lane)
    assert np.all(d >= 3.5 - 0.05) and np.all(np.diff(d) <= 1e-9)  # no overshoot, monotone
    # it starts where the car is, at its lateral speed
    assert (d[0] - 5.6) / 0.1 == pytest.approx(-1.5, abs=0.2)
    assert heading[0] == pytest.approx(car[2], abs=0.03) and abs(heading[-1]) < 0.01


def test_lane_change__a_car_past_the_line_settles_on_its_new_lane():
    car = _car(4.5, -1.0)  # already in the middle lane's area, moving toward its centre
    d, _ = lane_change_lateral(car, T, LANES)
    assert d[-1] == pytest.approx(3.5, abs=0.05)


def test_lane_change__a_car_keeping_its_lane_is_predicted_as_before():
    car = _car(3.6, 0.05)
    for model in ("lane-change", "constant-velocity"):
        d, heading = predict_lateral(car, T, LANES, model)
        assert np.array_equal(d, constant_velocity_lateral(car, T)[0])
    with pytest.raises(ValueError, match="allowed: constant-velocity, lane-change"):
        predict_lateral(car, T, LANES, "bogus")


def test_lane_change__stays_on_the_road():
    d, _ = lane_change_lateral(_car(7.5, 1.5), T, LANES)  # moving left in the leftmost lane: back to its centre
    assert d[-1] == pytest.approx(7.0, abs=0.05)


def test_planner_step__obstacle_slots_follow_the_configured_prediction():
    import dataclasses

    from tendency.planning.config import PlannerConfig
    from tendency.planning.layout import Layout
    from tendency.planning.results import Objective
    from tendency.planning.step import StepData
    from tendency.perception.selection import select_potential_impact

    scene = make_scene([0.0, 3.5, 0.0, 10.0], [[15.0, 5.6, np.arcsin(-0.15), 10.0]])
    impact = select_potential_impact(scene)
    objective = Objective(np.zeros((3, 3)), np.array([0.0, 1.0, 0.0]))
    ends = {}
    for model in ("constant-velocity", "lane-change"):
        cfg = dataclasses.replace(PlannerConfig(), lateral_prediction=model)
        step = StepData.build(cfg, Layout(cfg, 3), scene, objective, impact)
        slot = int(np.argmin(np.abs(step.obstacles[:, 0, 0] - 15.0)))
        ends[model] = step.obstacles[slot, -1, 1]
    assert ends["lane-change"] == pytest.approx(3.5, abs=0.1)
    assert ends["constant-velocity"] == pytest.approx(5.6 - 1.5 * 3.0 * np.cos(0), abs=0.1)  # drives on across


def test_planner_config__refuses_an_unknown_prediction():
    from tendency.errors import ConfigError
    from tendency.planning.config import PlannerConfig

    with pytest.raises(ConfigError, match="planner.lateral_prediction: 'x'; allowed: constant-velocity, lane-change"):
        PlannerConfig(lateral_prediction="x")
