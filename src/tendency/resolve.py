"""One way to resolve the settings of a run, shared by ``tendency evaluate`` and ``tendency train``.

Merge order (a later step overrides an earlier one):

1. the scenario variant's settings;
2. the episode length (``--duration`` of evaluate, ``training.episode_duration_s`` of train) and the
   command line's scenario settings (``--simulator``, ``--scenario-file``);
3. the config file's ``scenario:`` section (a replay then reads its road and episode from its scenario file);
4. the planner limits derived from that vehicle (:func:`planner_limits_from`);
5. the planner a checkpoint's policy was trained through, if a checkpoint is evaluated;
6. the config file's ``planner:`` section.

Nothing here writes files; every bad input is a one-line :class:`~tendency.errors.ConfigError` naming the
flag or the dotted config key and what is allowed.
"""
from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from tendency.config import from_dict, read_yaml
from tendency.errors import ConfigError
from tendency.planning.config import PlannerConfig
from tendency.validation import fail
from tendency.scenarios import SCENARIOS, ScenarioConfig
from tendency.scenarios.commonroad import check_scenario_file, load_recording
from tendency.scenarios.interactive import check_scenario_dir, load_interactive
from tendency.scenarios.registry import with_recorded_road

# The config-file sections every command understands; train adds its learning sections.
SCENARIO_PLANNER_SECTIONS = ("planner", "scenario")


@dataclass(frozen=True)
class ResolvedConfigs:
    """The settings a run drives with: the world and ego vehicle, and the planner."""

    scenario_config: Any  # ScenarioConfig (kept loose: importing the scenarios pulls in the simulator)
    planner_config: PlannerConfig


def check_sections(data: Mapping[str, Any], allowed: tuple[str, ...]) -> dict[str, Any]:
    """``data`` (a config file's top level) if every section is known and a mapping."""
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ConfigError(f"config: unknown section '{unknown[0]}'; allowed: {', '.join(allowed)}")
    for name, value in data.items():
        if value is not None and not isinstance(value, dict):
            raise ConfigError(f"config: section '{name}' must be a mapping of keys")
    return dict(data)


def read_config_sections(path: str | pathlib.Path, allowed: tuple[str, ...] = SCENARIO_PLANNER_SECTIONS
                         ) -> dict[str, Any]:
    """Read the ``--config`` YAML file and check its sections against ``allowed``."""
    return check_sections(read_yaml(path), allowed)


def resolve_configs(scenario: str, variant: str = "default", *, duration_s: float | None = None,
                    scenario_settings: Mapping[str, Any] | None = None,
                    sections: Mapping[str, Any] | None = None,
                    allowed_sections: tuple[str, ...] = SCENARIO_PLANNER_SECTIONS,
                    trained_planner: Callable[[Any], Mapping[str, Any]] | None = None) -> ResolvedConfigs:
    """Validate the scenario, variant, episode length and config sections; resolve both configs in the
    module's merge order.

    ``sections`` is the config file's content (``read_config_sections``); only its ``scenario`` and
    ``planner`` sections are used here. ``trained_planner(scenario_config)`` returns the planner settings a
    checkpoint's policy was trained through (it may load and check the checkpoint against the scenario).
    """
    sections = check_sections(sections or {}, allowed_sections)
    scenario_config = resolve_scenario_config(scenario, variant, duration_s=duration_s, settings=scenario_settings,
                                              overrides=sections.get("scenario"))
    planner_config = planner_limits_from(scenario_config)
    if trained_planner is not None:
        planner_config = from_dict(PlannerConfig, dict(trained_planner(scenario_config)),
                                   where="checkpoint planner_config", base=planner_config)
    if sections.get("planner"):
        planner_config = from_dict(PlannerConfig, sections["planner"], where="planner", base=planner_config)
    check_planner_against_scenario(planner_config, scenario_config)
    return ResolvedConfigs(scenario_config=scenario_config, planner_config=planner_config)


def check_planner_against_scenario(planner: PlannerConfig, scenario) -> None:
    """The rules between the planner's and the scenario's settings (one line naming the planner setting):
    the planner steps as the scenario does, plans for a box at least the vehicle's, and that box fits in the
    narrowest lane with the planner's road margin on both sides."""
    if abs(planner.dt - scenario.dt) > 1e-9:
        raise fail("planner.dt", planner.dt, f"must equal the scenario's step scenario.dt = {scenario.dt:g} s")
    for name in ("length", "width"):
        own, vehicle = getattr(planner.geometry, name), getattr(scenario.vehicle, name)
        if own < vehicle - 1e-9:
            raise fail(f"planner.geometry.{name}", own,
                       f"must be at least the vehicle's, scenario.vehicle.{name} = {vehicle:g} m")
    narrowest = min(scenario.lane_widths) if scenario.lane_widths is not None else scenario.lane_width
    room = planner.geometry.width + 2 * planner.road_margin
    if not narrowest > room:
        raise fail("planner.road_margin", planner.road_margin,
                   f"must leave the planner's {planner.geometry.width:g} m wide box room in the narrowest lane "
                   f"({narrowest:g} m): width + 2 road_margin < lane width")


def resolve_scenario_config(scenario: str, variant: str = "default", *, duration_s: float | None = None,
                            settings: Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | None = None):
    """Steps 1-3: the variant's ``ScenarioConfig`` with the episode length, the command line's scenario
    ``settings`` and the ``scenario:`` section."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"--scenario: unknown scenario '{scenario}'; allowed: {', '.join(sorted(SCENARIOS))}")
    spec = SCENARIOS[scenario]
    try:
        variant = spec.resolve_variant(variant)  # "default" names the scenario's first variant
    except ConfigError:
        raise ConfigError(f"--variant: unknown variant '{variant}' of {scenario}; "
                          f"allowed: {', '.join(spec.variants)}") from None
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration: must be > 0 seconds, got {duration_s}")
    scenario_config = spec.config(variant, **({} if duration_s is None else {"duration_s": duration_s}),
                                  **dict(settings or {}))
    if overrides:
        scenario_config = with_recorded_road(from_dict(ScenarioConfig, dict(overrides), where="scenario",
                                                       base=scenario_config))
    return scenario_config


# The planner settings planner_limits_from takes from the scenario (its vehicle, time step and desired speed).
SCENARIO_PLANNER_LIMITS = ("dt", "desired_speed", "max_speed", "max_steer", "geometry", "accel_rate",
                           "emergency_decel")


def planner_limits_from(scenario_config, base: PlannerConfig | None = None) -> PlannerConfig:
    """``base`` (default settings if None) with every limit the scenario's vehicle sets: the planner must
    not plan what the plant cannot do (the plant clips speed changes to ``[-max_decel, max_accel] * dt``)."""
    return dataclasses.replace(
        base or PlannerConfig(),
        dt=scenario_config.dt,
        desired_speed=scenario_config.ego_desired_speed,
        max_speed=scenario_config.v_max,
        max_steer=scenario_config.max_steer,
        geometry=scenario_config.vehicle,
        accel_rate=scenario_config.max_accel,
        emergency_decel=scenario_config.max_decel,
    )


def scenario_settings(scenario: str, *, simulator: str | None = None, scenario_file: str | pathlib.Path | None = None,
                      scenario_dir: str | pathlib.Path | None = None, reactive: bool = False,
                      duration: float | None = None, episodes: int | None = None) -> tuple[dict[str, Any], int | None]:
    """The scenario settings an evaluation's options name (``--simulator``, ``--scenario-file``,
    ``--scenario-dir``, ``--reactive``), checked against the scenario, and its episode count: a replay's default
    is every recorded vehicle (None here), an interactive scenario's 1; any other scenario needs one. Each
    refusal is one line naming the option."""
    spec = SCENARIOS.get(scenario)
    if spec is None:
        raise ConfigError(f"--scenario: unknown scenario '{scenario}'; allowed: {', '.join(sorted(SCENARIOS))}")
    if "interactive" in spec.simulators:
        return _interactive_settings(scenario, simulator=simulator, scenario_file=scenario_file,
                                     scenario_dir=scenario_dir, duration=duration), episodes or 1
    if scenario_dir is not None:
        raise ConfigError("--scenario-dir: only applies to --scenario commonroad-interactive")
    replay = "replay" in spec.simulators
    settings: dict[str, Any] = {}
    if scenario_file is not None:
        if not replay:
            replays = [name for name, s in SCENARIOS.items() if "replay" in s.simulators]
            raise ConfigError(f"--scenario-file: only applies to --scenario {' or '.join(replays)}")

        settings["scenario_file"] = str(check_scenario_file(scenario_file))
    elif replay:
        raise ConfigError(f"--scenario {scenario}: needs --scenario-file PATH (.xml or .xml.gz)")
    if reactive:
        if not replay:
            raise ConfigError(f"--reactive: only applies to a replay (--scenario commonroad), not {scenario}")
        settings["reactive"] = True
    if simulator is not None:
        if replay:
            raise ConfigError(f"--simulator: --scenario {scenario} replays its recording; drop --simulator")
        if simulator not in spec.simulators:
            raise ConfigError(f"--simulator: '{simulator}' does not run {scenario}; "
                              f"allowed: {', '.join(spec.simulators)}")
        settings["simulator"] = simulator
    if episodes is None and not replay:
        raise ConfigError("--episodes: required (>= 1)")
    if replay and duration is not None:
        window = load_recording(settings["scenario_file"]).duration_s
        if duration > window + 1e-9:
            raise ConfigError(f"--duration: {duration} s is longer than the recorded window ({window:.1f} s)")
    return settings, episodes


def _interactive_settings(scenario: str, *, simulator, scenario_file, scenario_dir, duration) -> dict[str, Any]:
    """``--scenario-dir`` of ``--scenario commonroad-interactive`` as scenario settings."""
    if scenario_dir is None:
        raise ConfigError(f"--scenario {scenario}: needs --scenario-dir DIR (a folder of the interactive "
                          "benchmark)")
    for flag, given in (("--scenario-file", scenario_file), ("--simulator", simulator)):
        if given is not None:
            raise ConfigError(f"{flag}: --scenario {scenario} runs its folder's SUMO files; drop {flag}")

    folder = str(check_scenario_dir(scenario_dir).resolve())
    if duration is not None and duration > load_interactive(folder).duration_s + 1e-9:
        raise ConfigError(f"--duration: {duration} s is longer than the scenario "
                          f"({load_interactive(folder).duration_s:.1f} s)")
    return {"simulator": "interactive", "scenario_dir": folder}
