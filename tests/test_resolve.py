"""One resolution of a run's settings for evaluate and train: merge order, vehicle limits, one-line errors."""
from __future__ import annotations

import pytest
import yaml

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.learning.harness.run import RunSpec, resolve_run
from tendency.resolve import planner_limits_from, resolve_configs

VEHICLE_LIMITS = {"max_accel": 2.0, "max_decel": 4.0, "v_max": 18.0, "max_steer": 0.4}


def _expect_vehicle_limits(planner: dict) -> None:
    assert planner["accel_rate"] == 2.0 and planner["emergency_decel"] == 4.0
    assert planner["max_speed"] == 18.0 and planner["max_steer"] == 0.4


def test_planner_limits_follow_every_vehicle_limit():
    from tendency.scenarios import SCENARIOS

    scenario = SCENARIOS["cut-in"].config(dt=0.2, ego_desired_speed=12.0, **VEHICLE_LIMITS)
    planner = planner_limits_from(scenario)
    assert (planner.dt, planner.desired_speed, planner.geometry) == (0.2, 12.0, scenario.vehicle)
    _expect_vehicle_limits(vars(planner))


def test_evaluate__scenario_vehicle_limits_reach_the_planner(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"scenario": VEHICLE_LIMITS}))
    out = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--duration", "0.2",
                 "--seed", "0", "--config", str(cfg), "--out", str(out)]) == 0
    _expect_vehicle_limits(yaml.safe_load((out / "config.yaml").read_text())["planner_config"])


def test_train__scenario_vehicle_limits_reach_the_planner(tmp_path):
    spec = resolve_run(scenario="dense-highway", steps=10, overrides={"scenario": VEHICLE_LIMITS})
    _expect_vehicle_limits(spec.to_yaml_dict()["planner_config"])
    assert spec.agent == "tendency"


def test_merge_order__checkpoint_planner_then_planner_section():
    sections = {"scenario": {"max_decel": 4.0, "duration_s": 9.0}, "planner": {"horizon": 20}}
    seen = []

    def trained_planner(scenario_config):
        seen.append(scenario_config)
        return {"emergency_decel": 5.0, "horizon": 25, "control_horizon": 10}

    configs = resolve_configs("cut-in", duration_s=3.0, sections=sections, trained_planner=trained_planner)
    assert seen == [configs.scenario_config]  # the checkpoint is checked against the resolved scenario
    assert configs.scenario_config.duration_s == 9.0  # the scenario: section overrides --duration
    p = configs.planner_config
    assert (p.emergency_decel, p.horizon, p.control_horizon) == (5.0, 20, 10)


@pytest.mark.parametrize("kwargs,needle", [
    (dict(scenario="nowhere"), "--scenario: unknown scenario 'nowhere'; allowed: commonroad, commonroad-interactive, curved-highway, cut-in, dense-highway"),
    (dict(scenario="static-obstacles", variant="x"), "--variant: unknown variant 'x' of static-obstacles"),
    (dict(scenario="cut-in", duration_s=0.0), "--duration: must be > 0"),
    (dict(scenario="cut-in", sections={"rewards": {}}), "config: unknown section 'rewards'; allowed: planner, scenario"),
    (dict(scenario="cut-in", sections={"planner": [1]}), "section 'planner' must be a mapping"),
    (dict(scenario="cut-in", sections={"scenario": {"max_decel": -1}}), "'scenario.max_decel'"),
    (dict(scenario="cut-in", sections={"planner": {"horizon_steps": 3}}), "'planner.horizon_steps'"),
])
def test_resolve_configs__bad_input_is_one_line(kwargs, needle):
    with pytest.raises(ConfigError) as err:
        resolve_configs(**kwargs)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_run_spec__config_yaml_without_agent_is_the_tendency_learner():
    spec = resolve_run(scenario="cut-in", steps=10, seeds=(1, 2))
    data = spec.to_yaml_dict()
    assert data["agent"] == "tendency"
    del data["agent"]
    assert RunSpec.from_yaml_dict(data, "config.yaml") == spec


def test_cli_train__unknown_agent_lists_the_learners(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--agent", "ppo", "--scenario", "dense-highway", "--out", "x"])
    assert exc.value.code == 2 and "choose from 'tendency', 'sac-e2e'" in capsys.readouterr().err
