"""The `tendency` command: outputs of an evaluation run and one-line errors on bad input."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest
import yaml

from tendency.cli import main

METRIC_KEYS = {"agent", "scenario", "variant", "episodes", "seed", "collision_rate", "completion_rate",
               "mean_speed_mps", "speed_std_mps", "min_distance_m", "planner", "per_episode"}


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tendency.cli", *args], capture_output=True, text=True, timeout=300)


def test_scenarios_lists_every_scenario(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("dense-highway", "static-obstacles", "cut-in"):
        assert name in out
    assert "blocked" in out


def test_evaluate__writes_config_metrics_and_episode_logs(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["evaluate", "--agent", "tendency", "--tendency", "0.5", "--scenario", "dense-highway",
                 "--episodes", "2", "--duration", "3", "--seed", "7", "--out", str(out)])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= m.keys()
    assert {"median_ms", "p95_ms", "max_ms", "failures", "fallbacks"} <= m["planner"].keys()
    assert m["episodes"] == 2 and len(m["per_episode"]) == 2 and m["collision_rate"] == 0.0
    assert m["per_episode"][0]["steps"] == 30
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["seed"] == 7 and cfg["tendency"] == 0.5 and cfg["scenario_config"]["duration_s"] == 3.0
    assert sorted(p.name for p in (out / "episodes").iterdir()) == [
        "episode_000.csv", "episode_000.npz", "episode_001.csv", "episode_001.npz"]
    assert "collision rate" in capsys.readouterr().out


def test_evaluate__same_seed_same_numbers(tmp_path):
    args = ["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--duration", "2",
            "--seed", "3"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["per_episode"] == b["per_episode"]


@pytest.mark.parametrize("args,needle", [
    (["--agent", "mpc", "--scenario", "nowhere"], "allowed: commonroad, commonroad-interactive, curved-highway, "
                                                   "cut-in, dense-highway, highway-env:highway-fast-v0, "
                                                   "highway-env:highway-v0, highway-env:merge-v0, lane-drop, "
                                                   "on-ramp, static-obstacles"),
    (["--agent", "nobody", "--scenario", "dense-highway"], "choose from"),
    (["--agent", "mpc", "--scenario", "static-obstacles", "--variant", "x"], "allowed: default, blocked"),
    (["--agent", "tendency", "--tendency", "2", "--scenario", "dense-highway"], "[-1, 1]"),
    (["--agent", "tendency", "--tendency", "left", "--scenario", "dense-highway"], "greedy"),
    (["--agent", "mpc", "--scenario", "dense-highway", "--episodes", "0"], "--episodes"),
    (["--agent", "mpc", "--scenario", "dense-highway", "--config", "/nonexistent/c.yaml"], "cannot read"),
    (["--agent", "mpc", "--scenario", "dense-highway", "--scenario-file", "x.xml"],
     "--scenario-file: only applies to --scenario commonroad"),
    (["--agent", "mpc", "--scenario", "commonroad"], "--scenario commonroad: needs --scenario-file"),
    (["--agent", "mpc", "--scenario", "commonroad", "--scenario-file", "/nonexistent/w.xml.gz"], "does not exist"),
    (["--agent", "mpc", "--scenario", "commonroad", "--scenario-file", "README.md"], "allowed: .xml, .xml.gz"),
    (["--agent", "mpc", "--scenario", "static-obstacles", "--simulator", "sumo"],
     "--simulator: 'sumo' does not run static-obstacles; allowed: highway"),
    (["--agent", "mpc", "--scenario", "dense-highway", "--simulator", "carla"], "allowed: highway, sumo"),
])
def test_evaluate__bad_input_is_one_line_exit_2(tmp_path, args, needle):
    full = ["evaluate", "--episodes", "1", "--seed", "0", *args, "--out", str(tmp_path / "out")]
    if "--episodes" in args:
        full = ["evaluate", "--seed", "0", *args, "--out", str(tmp_path / "out")]
    p = run_cli(*full)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


def test_evaluate__bad_config_key_named(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("planner:\n  horizon_steps: 10\n")
    p = run_cli("evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--seed", "0",
                "--config", str(cfg), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "planner.horizon_steps" in p.stderr and not (tmp_path / "out").exists()
    cfg.write_text("planner: [unclosed\n")
    p = run_cli("evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--seed", "0",
                "--config", str(cfg), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "not valid YAML" in p.stderr


def test_evaluate__refuses_existing_run_and_leaves_it_intact(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text('{"keep": true}')
    p = run_cli("evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--episodes", "1", "--seed", "0",
                "--out", str(out))
    assert p.returncode == 2 and "not empty" in p.stderr
    assert (out / "metrics.json").read_text() == '{"keep": true}' and sorted(out.iterdir()) == [out / "metrics.json"]


def test_plot__redraws_figures_from_a_run(tmp_path):
    run = tmp_path / "run"
    assert main(["evaluate", "--agent", "tendency", "--tendency", "greedy", "--scenario", "cut-in", "--episodes", "1",
                 "--duration", "2", "--seed", "0", "--out", str(run)]) == 0
    assert main(["plot", str(run)]) == 0
    names = sorted(p.name for p in (run / "figures").iterdir())
    assert names == ["episode_000_controls.png", "episode_000_distance.png", "episode_000_spatio_temporal.png",
                     "episode_000_trajectory.png"]
    p = run_cli("plot", str(tmp_path / "nothing"))
    assert p.returncode == 2 and "not a run directory" in p.stderr


def test_plot__a_commonroad_replay_is_drawn_on_its_real_road(tmp_path):
    """The road figure of a replay puts the episode on the scenario's own lanelets, in its own frame (a road at
    0.5 rad with a ramp joining at an angle), not on uniform straight lanes."""
    import numpy as np
    from commonroad_files import Road, constant_speed, write_scenario

    from tendency.scenarios.commonroad import road_geometry

    road = Road(angle=0.5)
    vehicles = [constant_speed(1, 30.0, 3.4, 12.0, 40), constant_speed(2, 60.0, 0.0, 10.0, 40),
                constant_speed(3, 50.0, 7.2, 11.0, 40)]
    path = write_scenario(tmp_path / "DEU_Test-1_1_T-1.xml", road, vehicles)
    run = tmp_path / "run"
    assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad", "--scenario-file", str(path),
                 "--episodes", "1", "--seed", "0", "--out", str(run)]) == 0
    assert main(["plot", str(run)]) == 0
    assert (run / "figures" / "episode_000_road.png").is_file()
    # the logged road coordinates map back onto the recorded world positions (to the centimetre)
    geometry = road_geometry(path)
    s = np.array([30.0, 60.0, 50.0])
    xy, yaw = geometry.to_world(s, [3.4, 0.0, 7.2], 0.0)
    assert np.allclose(xy, road.world(s, [3.4, 0.0, 7.2]), atol=0.01) and np.allclose(yaw, road.angle)
    assert len(geometry.bounds) == 2 * (2 * len(road.widths) + 1)  # both bounds of every lanelet, the ramp's too


@pytest.mark.parametrize("path", sorted((pathlib.Path(__file__).resolve().parents[1] / "configs").glob("*.yaml")),
                         ids=lambda p: p.name)
def test_shipped_config_files__resolve(path):
    # Every config file the docs point users at must pass the --config checks (sections, names, values).
    from tendency.config import read_yaml
    from tendency.resolve import resolve_configs

    sections = read_yaml(path)
    resolved = resolve_configs("dense-highway", "paper", sections={k: v for k, v in sections.items()
                                                                   if k in ("scenario", "planner")})
    for key, value in sections.get("planner", {}).items():
        if not isinstance(value, dict):
            assert getattr(resolved.planner_config, key) == value


def test_the_command_line_starts_without_torch_or_casadi():
    """``tendency --help`` and the refusals of bad input answer at once: parsing imports neither torch, SB3 nor
    CasADi (they load with the command that needs them)."""
    import subprocess
    import sys

    code = "import sys, tendency.cli; print(sorted(m for m in ('torch', 'stable_baselines3', 'casadi') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr
