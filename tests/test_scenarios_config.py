"""Scenario registry, config validation and serialisation."""
from __future__ import annotations

import json

import gymnasium
import pytest

from tendency.errors import ConfigError
from tendency.scenarios import SCENARIOS, DrivingEnv, ScenarioConfig, make_scenario

# the scenarios that need no file (a replay's config comes from its scenario file: test_scenarios_replay.py)
GENERATED = {name: spec for name, spec in SCENARIOS.items()
             if not {"replay", "interactive"} & set(spec.simulators)}


def test_registry__names_variants_and_ids():
    assert sorted(SCENARIOS) == ["commonroad", "commonroad-interactive", "curved-highway", "cut-in", "dense-highway",
                                 "highway-env:highway-fast-v0", "highway-env:highway-v0", "highway-env:merge-v0",
                                 "lane-drop", "on-ramp", "static-obstacles"]
    assert SCENARIOS["static-obstacles"].variants == ("default", "blocked")
    assert SCENARIOS["dense-highway"].variants == ("paper", "congested")
    for name, spec in SCENARIOS.items():
        assert spec.name == name and spec.resolve_variant("default") == spec.variants[0]
        assert "\n" not in spec.description and spec.description
        assert spec.env_id in gymnasium.registry


def test_gymnasium_make__passes_variant_and_settings():
    env = gymnasium.make("tendency/StaticObstacles-v0", variant="blocked", duration_s=5.0)
    config = env.unwrapped.config
    assert isinstance(env.unwrapped, DrivingEnv)
    assert (config.name, config.variant, config.duration_s) == ("static-obstacles", "blocked", 5.0)
    assert {lanes for _, lanes in config.obstacle_rows} >= {(0, 1, 2)}


def test_make_scenario__unknown_name_or_variant_is_a_one_line_config_error():
    with pytest.raises(ConfigError, match=r"^unknown scenario 'x'; allowed: commonroad, commonroad-interactive, curved-highway, "
                                        r"cut-in, dense-highway, highway-env:highway-fast-v0, highway-env:highway-v0, "
                                        r"highway-env:merge-v0, lane-drop, on-ramp, static-obstacles$"):
        make_scenario("x")
    with pytest.raises(ConfigError, match=r"variant 'nope'.*allowed: default, blocked"):
        make_scenario("static-obstacles", "nope")
    with pytest.raises(ConfigError, match="unknown scenario setting 'n_trafic'"):
        make_scenario("dense-highway", n_trafic=3)


def test_make_scenario__overrides_duration_and_config():
    env = make_scenario("cut-in", duration_s=12.0, n_traffic=3)
    assert env.config.duration_s == 12.0 and env.config.n_traffic == 3 and env.config.cut_in_time_s == 5.6
    base = ScenarioConfig(n_traffic=5)
    env = make_scenario("dense-highway", config=base, ego_initial_speed=10.0)
    assert env.config.n_traffic == 5 and env.config.ego_initial_speed == 10.0


@pytest.mark.parametrize(("field", "value"), [
    ("sim_frequency", 15),  # 15 Hz x 0.1 s is not a whole number of substeps
    ("dt", 0.0),
    ("lane_width", -3.5),
    ("ego_start_lane", 3),
    ("traffic_speed_range", (12.0, 6.0)),
    ("n_traffic", -1),
    ("obstacle_rows", ((50.0, (5,)),)),
])
def test_config__invalid_value_names_the_field(field, value):
    with pytest.raises(ConfigError, match=f"'scenario.{field}'"):
        ScenarioConfig(**{field: value})


def test_config__sim_frequency_multiple_of_policy_rate():
    assert ScenarioConfig(sim_frequency=20).substeps == 2
    assert ScenarioConfig().substeps == 1
    assert ScenarioConfig(duration_s=80.0).max_steps == 800


def test_config__to_dict_is_json_and_round_trips():
    for spec in GENERATED.values():
        for variant in spec.variants:
            config = spec.config(variant)
            text = json.dumps(config.to_dict())
            assert ScenarioConfig.from_dict(json.loads(text)) == config
