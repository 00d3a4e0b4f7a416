"""Bad numbers are refused before anything is written: the table of bounds of every config section, the rules
between the planner and the scenario, seeds and episode counts, CommonRoad input bounds, and the rung shares
with the emergency warning of ``tendency evaluate``."""
from __future__ import annotations

import dataclasses
import gzip
import json
import math
import pathlib
import time
import typing

import numpy as np
import pytest

from tendency.cli import main
from tendency.config import read_yaml
from tendency.e2e.config import E2EConfig, PIDGains
from tendency.errors import ConfigError
from tendency.evaluation.metrics import aggregate, emergency_warning, rung_share
from tendency.episodes import EpisodeLog
from tendency.geometry import VehicleGeometry
from tendency.learning.config import (FeatureConfig, LearningConfig, RewardConfig, SacSettings, TrainingSettings,
                                      learning_config_from)
from tendency.planning.config import CostWeights, PlannerConfig
from tendency.planning.results import Rung
from tendency.prediction.idm import IdmParams
from tendency.resolve import resolve_configs
from tendency.scenarios.config import ScenarioConfig
from tendency.validation import Bound, registered, table

REPO = pathlib.Path(__file__).resolve().parents[1]
# checked by their own rules: an obstacle row's s and lanes, a road's curvature breakpoints and the lanes that begin
# or end (ScenarioConfig), "auto" or a number (SacSettings)
STRUCTURED = {"obstacle_rows", "road_curvature", "lane_starts", "lane_ends", "ent_coef"}
CONFIG_CLASSES = (PlannerConfig, CostWeights, VehicleGeometry, IdmParams, ScenarioConfig, FeatureConfig,
                  RewardConfig, SacSettings, TrainingSettings, E2EConfig, PIDGains)
EVALUATE = ["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--seed", "0"]
TRAIN = ["train", "--scenario", "dense-highway", "--steps", "10"]


def _numeric(hint) -> bool:
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple:
        return any(_numeric(a) for a in args if a is not Ellipsis)
    if args:  # X | None
        return any(_numeric(a) for a in args if a is not type(None))
    return hint in (int, float)


# --- the tables ------------------------------------------------------------------------------------------
def test_every_numeric_field_of_every_config_class_has_a_bound():
    assert set(CONFIG_CLASSES) <= set(registered())
    missing = []
    for cls in CONFIG_CLASSES:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if _numeric(hints[f.name]) and f.name not in table(cls) and f.name not in STRUCTURED:
                missing.append(f"{cls.__name__}.{f.name}")
    assert missing == []


def test_bound__admits_and_describes():
    assert Bound(gt=0).admits(1e-9) and not Bound(gt=0).admits(0.0) and not Bound(gt=0).admits(math.nan)
    assert not Bound().admits(math.inf) and not Bound().admits(True) and not Bound().admits("1")
    assert Bound(ge=1, le=5, integer=True).admits(5) and not Bound(ge=1, le=5, integer=True).admits(2.0)
    pair = Bound(gt=0, pair=True)
    assert pair.admits((1.0, 2.0)) and not pair.admits((2.0, 1.0)) and not pair.admits((5.0,))
    assert not pair.admits((1.0, math.inf)) and not pair.admits(None)
    assert Bound(gt=0, optional=True).admits(None)
    assert Bound(gt=0, unit="m").describe() == "a finite number > 0 [m]"
    assert Bound(ge=1, le=10, integer=True).describe() == "an integer in [1, 10]"
    assert Bound(ge=0, lt=0.5).describe() == "a finite number in [0, 0.5)"
    assert Bound(gt=0, optional=True, null_means="no check").describe() == "a finite number > 0, or null (no check)"


def _sections_with_value(section: str, path: tuple[str, ...], value):
    data: dict = {}
    node = data
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value
    return {section: data}


def _leaves(cls, prefix=()):
    """(dotted path, type hint) of every numeric setting of ``cls``, nested dataclasses included."""
    hints = typing.get_type_hints(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        current = getattr(default, f.name)
        if dataclasses.is_dataclass(current):
            yield from _leaves(type(current), (*prefix, f.name))
        elif _numeric(hints[f.name]) and f.name not in STRUCTURED:
            yield (*prefix, f.name), hints[f.name]


def _build(section: str, sections: dict):
    if section in ("planner", "scenario"):
        return resolve_configs("dense-highway", "paper", sections=sections)
    if section == "e2e":
        return E2EConfig.from_dict(sections["e2e"])
    return learning_config_from(sections)


ROOTS = {"planner": PlannerConfig, "scenario": ScenarioConfig, "features": FeatureConfig, "reward": RewardConfig,
         "sac": SacSettings, "training": TrainingSettings, "e2e": E2EConfig}


@pytest.mark.parametrize("section", ROOTS)
def test_nan_and_inf_refused_in_every_numeric_setting(section):
    # every numeric setting of every section, nested ones included: NaN and +inf (in each entry of a list)
    # are a one-line error naming the dotted setting
    checked = 0
    for path, hint in _leaves(ROOTS[section]):
        dotted = ".".join((section, *path))
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        is_int = hint is int or (typing.get_origin(hint) is tuple and args and args[0] is int)
        is_list = typing.get_origin(hint) is tuple or any(typing.get_origin(a) is tuple for a in args)
        for bad in ((10**12,) if is_int else (math.nan, math.inf)):
            value = [bad, bad] if is_list else bad
            with pytest.raises(ConfigError) as err:
                _build(section, _sections_with_value(section, path, value))
            message = str(err.value)
            assert f"'{dotted}'" in message and "\n" not in message, (dotted, message)
            checked += 1
    assert checked >= 3


# --- the command line: one line, exit 2, nothing written --------------------------------------------------
CASES = [
    # (command, config file, expected dotted name in the message)
    (EVALUATE, "planner: {safety_distance: .nan}", "planner.safety_distance"),
    (EVALUATE, "planner: {dt: .inf}", "planner.dt"),
    (EVALUATE, "planner: {lead_brake_decel: 0}", "planner.lead_brake_decel"),
    (EVALUATE, "planner: {dt: 0.2}", "planner.dt' = 0.2: must equal the scenario's step scenario.dt = 0.1 s"),
    (EVALUATE, "planner: {geometry: {length: -4}}", "planner.geometry.length"),
    (EVALUATE, "planner: {geometry: {length: 4.0}}", "must be at least the vehicle's, scenario.vehicle.length"),
    (EVALUATE, "planner: {geometry: {wheelbase: 6.0}}", "planner.geometry.wheelbase"),
    (EVALUATE, "planner: {weights: {terminal_scale_s: 0}}", "planner.weights.terminal_scale_s"),
    (EVALUATE, "planner: {idm: {comfort_decel: -1}}", "planner.idm.comfort_decel"),
    (EVALUATE, "planner: {horizon: 100000}", "planner.horizon"),
    (EVALUATE, "planner: {max_iter: 2.5}", "planner.max_iter"),
    (EVALUATE, "planner: {road_margin: 0.9}", "planner.road_margin"),
    (EVALUATE, "scenario: {vehicle: {length: -4}}", "scenario.vehicle.length"),
    (EVALUATE, "scenario: {lane_width: 1.0}", "scenario.vehicle.width' = 2.0: must be narrower than the narrowest"),
    (EVALUATE, "scenario: {traffic_speed_range: [1, .inf]}", "scenario.traffic_speed_range"),
    (EVALUATE, "scenario: {traffic_speed_range: [5]}", "scenario.traffic_speed_range"),
    (EVALUATE, "scenario: {traffic_speed_range: [12, 6]}", "low <= high"),
    (EVALUATE, "scenario: {duration_s: .nan}", "scenario.duration_s"),
    (EVALUATE, "scenario: {n_traffic: 1000000}", "scenario.n_traffic"),
    (EVALUATE, "scenario: {ego_desired_speed: 0}", "scenario.ego_desired_speed"),
    (EVALUATE, "scenario: {lead_gap_m: .inf}", "scenario.lead_gap_m"),
    (TRAIN, "sac: {buffer_size: 100000000000}", "sac.buffer_size' = 100000000000: must be an integer in [1, 10000000]"),
    (TRAIN, "sac: {buffer_size: 1.0e+11}", "sac.buffer_size"),
    (TRAIN, "sac: {learning_rate: .nan}", "sac.learning_rate"),
    (TRAIN, "sac: {actor_layers: [256, 0]}", "sac.actor_layers"),
    (TRAIN, "features: {max_distance_m: -1}", "features.max_distance_m"),
    (TRAIN, "reward: {speed_weight: .inf}", "reward.speed_weight"),
    (TRAIN, "training: {episode_duration_s: 0}", "training.episode_duration_s"),
    (TRAIN, "e2e: {jerk_scale: .nan}", "e2e.jerk_scale"),
    (TRAIN, "e2e: {speed_pid: {kp: -1}}", "e2e.speed_pid.kp"),
    (TRAIN, "e2e: {accel_range: [-3, .inf]}", "e2e.accel_range"),
    (TRAIN, "planner: {safety_distance: .nan}", "planner.safety_distance"),
    (TRAIN, "scenario: {vehicle: {width: .inf}}", "scenario.vehicle.width"),
]


def _run(argv: list[str], capsys) -> tuple[int, list[str]]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    return code, err


@pytest.mark.parametrize("command,text,needle", CASES, ids=[c[1] for c in CASES])
def test_cli__bad_setting_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, command, text, needle):
    config = tmp_path / "c.yaml"
    config.write_text(text + "\n")
    out = tmp_path / "out"
    code, err = _run([*command, "--config", str(config), "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("argv,needle", [
    (["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--seed", "-1"], "--seed"),
    (["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--seed", str(2**32)],
     "--seed"),
    (["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "10000000", "--seed", "0"],
     "--episodes: must be >= 1 and <= 10000"),
    (["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "-3", "--seed", "0"], "--episodes"),
    (["train", "--scenario", "dense-highway", "--seeds", "0", "-1"], "--seeds"),
    (["stress", "--agent", "mpc", "--episodes-per-family", "1", "--seed", "-1"], "--seed"),
    (["stress", "--agent", "mpc", "--episodes-per-family", "10000000", "--seed", "0"], "--episodes-per-family"),
    (["reproduce", "--seed", "-1"], "--seed"),
    (["stress", "--agent", "mpc", "--episodes-per-family", "1", "--seed", "0", "--duration", "1e9"],
     "scenario.duration_s"),
])
def test_cli__bad_seed_or_episode_count_is_one_line_exit_2(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    started = time.perf_counter()
    code, err = _run([*argv, "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and needle in err[0], err
    assert not out.exists() and time.perf_counter() - started < 5  # nothing allocated per episode first


def test_stress__bad_planner_section_refused_before_the_run_directory(tmp_path, capsys):
    config = tmp_path / "c.yaml"
    config.write_text("planner: {emergency_decel: .nan}\n")
    out = tmp_path / "out"
    code, err = _run(["stress", "--agent", "mpc", "--episodes-per-family", "1", "--seed", "0", "--families", "dense",
                      "--jobs", "1", "--config", str(config), "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and "planner.emergency_decel" in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("path", sorted((REPO / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_config_files__every_section_resolves(path):
    sections = read_yaml(path)
    resolve_configs("dense-highway", "paper", sections={k: v for k, v in sections.items()
                                                       if k in ("scenario", "planner")})
    learning = learning_config_from({k: v for k, v in sections.items() if k not in ("scenario", "planner")})
    assert isinstance(learning, LearningConfig)


def test_defaults_of_every_variant_resolve():
    from tendency.scenarios import SCENARIOS

    for name, spec in SCENARIOS.items():
        for variant in spec.variants if not {"replay", "interactive"} & set(spec.simulators) else ():
            resolve_configs(name, variant)
    learning_config_from({})
    E2EConfig()


# --- CommonRoad input bounds -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_xml():
    pytest.importorskip("commonroad", reason="the CommonRoad reader needs commonroad-io (tendency[commonroad])")
    from commonroad_files import Road, constant_speed, scenario_xml

    import tendency.scenarios.commonroad  # noqa: F401 - imported here, so the refusals below time the reading only
    import commonroad.common.file_reader  # noqa: F401
    return scenario_xml(Road(), [constant_speed(1, 20.0, 0.0, 10.0, 30), constant_speed(2, 50.0, 3.6, 10.0, 30)])


def _load_refused(path: pathlib.Path, needle: str) -> None:
    from tendency.scenarios.commonroad import load_recording

    # CPU time of this process, not wall time: other processes on a busy machine do not count
    started = time.process_time()
    with pytest.raises(ConfigError) as err:
        load_recording(path)
    elapsed = time.process_time() - started
    message = str(err.value)
    assert needle in message and str(path.name) in message and "\n" not in message, message
    assert elapsed < 1.0, elapsed


@pytest.mark.parametrize("value", ["nan", "0", "-0.1", "inf"])
def test_commonroad__bad_time_step_size_refused_when_read(tmp_path, good_xml, value):
    path = tmp_path / "DEU_Dt-1_1_T-1.xml"
    path.write_text(good_xml.replace('timeStepSize="0.1"', f'timeStepSize="{value}"'))
    _load_refused(path, "timeStepSize")


def test_commonroad__huge_time_value_refused_before_allocating(tmp_path, good_xml):
    last = "<time><exact>29</exact></time>"
    at = good_xml.rfind(last)
    path = tmp_path / "DEU_Late-1_1_T-1.xml"
    path.write_text(good_xml[:at] + "<time><exact>1000000</exact></time>" + good_xml[at + len(last):])
    _load_refused(path, "time steps 0..1000000; allowed: 0..9999")


@pytest.mark.parametrize("old,new,needle", [
    ("<velocity><exact>10.000000</exact></velocity>", "<velocity><exact>nan</exact></velocity>", "non-finite"),
    ("<width>1.8</width>", "<width>-1.8</width>", "has size"),
    ("<time><exact>0</exact></time>", "<time><intervalStart>0</intervalStart><intervalEnd>2</intervalEnd></time>",
     "has a time step that is not exact"),  # the initial state's (commonroad-io refuses one in a trajectory)
])
def test_commonroad__recorded_values_must_be_exact_and_finite(tmp_path, good_xml, old, new, needle):
    assert old in good_xml
    path = tmp_path / "DEU_Odd-1_1_T-1.xml"
    path.write_text(good_xml.replace(old, new, 1))
    _load_refused(path, needle)


def test_commonroad__gzip_bomb_stops_at_the_decompressed_cap(tmp_path, good_xml):
    from tendency.scenarios.commonroad import MAX_XML_BYTES

    path = tmp_path / "DEU_Bomb-1_1_T-1.xml.gz"
    zeros = bytes(2**20)
    with gzip.open(path, "wb", compresslevel=6) as fh:  # 300 MB of XML-looking padding, ~300 KB on disk
        fh.write(good_xml[:200].encode())
        for _ in range(300):
            fh.write(zeros)
    assert path.stat().st_size < 2 * 2**20
    _load_refused(path, f"decompresses to more than {MAX_XML_BYTES} bytes")


def test_commonroad__oversized_xml_refused_by_its_size(tmp_path, good_xml):
    from tendency.scenarios.commonroad import MAX_XML_BYTES

    path = tmp_path / "DEU_Big-1_1_T-1.xml"
    with path.open("wb") as fh:
        fh.write(good_xml.encode())
        fh.truncate(MAX_XML_BYTES + 1)  # sparse: nothing is written past the XML
    _load_refused(path, f"at most {MAX_XML_BYTES} bytes")


def test_cli__bad_commonroad_time_step_is_one_line_before_any_episode(tmp_path, capsys, good_xml):
    path = tmp_path / "DEU_Dt-1_1_T-1.xml"
    path.write_text(good_xml.replace('timeStepSize="0.1"', 'timeStepSize="nan"'))
    out = tmp_path / "out"
    code, err = _run(["evaluate", "--agent", "mpc", "--scenario", "commonroad", "--scenario-file", str(path),
                      "--seed", "0", "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and "timeStepSize" in err[0], err
    assert not out.exists()


# --- rung shares and the emergency warning ------------------------------------------------------------------
def _log(rungs: list[int]) -> EpisodeLog:
    log = EpisodeLog(seed=0)
    for k, r in enumerate(rungs):
        log.time.append(0.1 * k)
        log.ego.append(np.array([k, 0.0, 0.0, 10.0]))
        log.control.append(np.array([10.0, 0.0]))
        log.tendency.append(0.0)
        log.lane.append(0)
        log.rung.append(r)
        log.solve_ms.append(1.0)
        log.iterations.append(1)
        log.min_gap_m.append(10.0)
    return log


def test_rung_share__per_run_in_the_metrics():
    e, n = int(Rung.EMERGENCY), int(Rung.NOMINAL)
    m = aggregate([_log([n, n, int(Rung.RETRY), e]), _log([e, e, int(Rung.RELAXED), n])])
    assert m["rung_share"] == {"nominal": 3 / 8, "retry": 1 / 8, "relaxed": 1 / 8, "emergency": 3 / 8}
    assert m["planner"]["rungs"] == {"nominal": 3, "retry": 1, "relaxed": 1, "emergency": 3}  # unchanged key
    assert emergency_warning(m) is None
    m = aggregate([_log([e, e, n]), _log([e])])
    assert m["rung_share"]["emergency"] == 0.75
    assert "75 % of all 4 steps were emergency plans" in emergency_warning(m)
    assert "settings may be unusable" in emergency_warning(m)
    assert rung_share(np.zeros(0, int)) == {"nominal": 0.0, "retry": 0.0, "relaxed": 0.0, "emergency": 0.0}


def test_evaluate__warns_when_most_steps_were_emergency_plans(tmp_path, capsys):
    # a step budget no rung fits in: every step is the emergency plan
    config = tmp_path / "c.yaml"
    config.write_text("planner: {step_budget_ms: 0.001}\n")
    out = tmp_path / "out"
    code, err = _run(["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--duration",
                      "0.5", "--seed", "0", "--config", str(config), "--out", str(out)], capsys)
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["rung_share"]["emergency"] == 1.0
    assert len(err) == 1 and err[0].startswith("tendency: warning: 100 % of all 5 steps were emergency plans")
