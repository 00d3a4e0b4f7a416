"""The peer planner ``--agent reactive-planner`` (CommonRoad's reactive planner, tendency[peers]): refused in one
line without the package; on a small replay window written here it drives without raising, with finite commands,
the same episode for the same seed; where it finds no trajectory it brakes and the run counts it."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from tendency.cli import main
from tendency.planning.results import Rung

ROAD_STEPS = 41  # recorded steps of the window written here (4 s at 0.1 s)


def _without_planner(monkeypatch) -> None:
    """As if commonroad-reactive-planner were not installed (its modules refuse to import)."""
    for name in [n for n in sys.modules if n == "commonroad_rp" or n.startswith("commonroad_rp.")] + ["commonroad_rp"]:
        monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.parametrize("scenario", [["--scenario", "dense-highway", "--episodes", "1"],
                                      ["--scenario", "commonroad", "--scenario-file", "FILE"]])
def test_without_the_package__one_line_naming_the_extra_exit_2_nothing_written(tmp_path, capsys, monkeypatch,
                                                                               scenario):
    _without_planner(monkeypatch)
    (tmp_path / "w.xml").write_text("<commonRoad/>")  # refused before the file is read
    out = tmp_path / "run"
    args = [a.replace("FILE", str(tmp_path / "w.xml")) for a in scenario]
    code = main(["evaluate", "--agent", "reactive-planner", *args, "--seed", "0", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "--agent reactive-planner" in err and "tendency[peers]" in err
    assert not out.exists()


def test_flags_of_other_agents_are_refused(tmp_path, capsys):
    for extra in (["--tendency", "0.5"], ["--checkpoint", str(tmp_path)], ["--online"]):
        code = main(["evaluate", "--agent", "reactive-planner", "--scenario", "dense-highway", "--episodes", "1",
                     "--seed", "0", "--out", str(tmp_path / "run"), *extra])
        assert code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


# --- with the package -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """(agent, env) on a 3-lane window: the ego replaces a car in lane 1 at 12 m/s behind a slower one (10 m/s,
    30 m ahead), cars beside it in lanes 0 and 2."""
    pytest.importorskip("commonroad_rp", reason="needs commonroad-reactive-planner (tendency[peers])")
    from commonroad_files import Road, constant_speed, write_scenario

    from tendency.evaluation.agents import AgentFlags, evaluation_agent
    from tendency.scenarios import make_scenario

    vehicles = [constant_speed(10, 20.0, 3.4, 12.0, ROAD_STEPS),  # the ego's car (tracked first)
                constant_speed(11, 50.0, 3.4, 10.0, ROAD_STEPS),
                constant_speed(12, 15.0, 0.0, 11.0, ROAD_STEPS, length=12.0, width=2.5),
                constant_speed(13, 40.0, 7.2, 13.0, ROAD_STEPS)]
    path = write_scenario(tmp_path_factory.mktemp("cr") / "DEU_Test-1_1_T-1.xml.gz", Road(), vehicles)
    setup = evaluation_agent(AgentFlags(agent="reactive-planner"), scenario="commonroad",
                             scenario_settings={"scenario_file": str(path)})
    env = make_scenario("commonroad", setup.scenario_config.variant, config=setup.scenario_config)
    yield setup.agent, env
    env.close()
    setup.agent.reset()  # lets the planner and its collision objects go


def test_drives_a_replay_window__finite_commands_its_own_trajectories(replay):
    from tendency.evaluation.rollout import run_episode

    agent, env = replay
    log = run_episode(env, agent, 7, options={"ego_vehicle": 0})
    control = np.array(log.control)
    assert log.steps == ROAD_STEPS - 1 and np.isfinite(control).all()
    assert not log.collided and not log.off_road and log.end_reason == "time_limit"
    assert set(log.rung) == {int(Rung.NOMINAL)} and log.failures == 0  # a trajectory at every cycle here
    assert agent.cycles == -(-log.steps // agent.replanning_frequency)  # a new one every 3 steps
    assert np.array(log.plan).shape == (log.steps, agent.planner_config.horizon + 1, 3)
    assert 9.0 < np.mean(np.array(log.ego)[:, 3]) < 14.0  # it drives on, near the traffic's speeds
    assert agent.name == "reactive-planner"


def test_same_seed_same_episode(replay):
    from tendency.evaluation.rollout import run_episode

    agent, env = replay
    first = run_episode(env, agent, 3, options={"ego_vehicle": 0})
    second = run_episode(env, agent, 3, options={"ego_vehicle": 0})
    assert np.array_equal(np.array(first.control), np.array(second.control))
    assert np.array_equal(np.array(first.ego), np.array(second.ego))


@pytest.mark.parametrize("outcome, failure", [("none", "no feasible trajectory"),
                                              ("raise", "reactive planner error (RuntimeError: boom)")])
def test_no_trajectory__brakes_records_the_fallback_and_plans_again(replay, monkeypatch, outcome, failure):
    from commonroad_rp.reactive_planner import ReactivePlanner

    agent, env = replay

    def plan(self, *args, **kwargs):  # no trajectory (None), or an error
        if outcome == "raise":
            raise RuntimeError("boom")

    monkeypatch.setattr(ReactivePlanner, "plan", plan)
    env.reset(seed=0, options={"ego_vehicle": 0})
    agent.reset()
    scene = env.unwrapped.scene
    first = agent.act(scene)
    assert first.plan.rung == Rung.EMERGENCY and failure in first.plan.failures[0]
    assert np.isfinite(first.control).all() and first.control[0] < scene.ego[3]  # it brakes
    env.step(first.control)
    second = agent.act(env.unwrapped.scene)
    assert second.plan.rung == Rung.EMERGENCY and len(second.plan.failures) == 1  # it tried again at once
    assert (agent.cycles, agent.failed_cycles) == (2, 2)


def test_cli_replay_and_interactive_metrics(tmp_path):
    """The same command and metrics as our agents: a replay window and a small interactive folder."""
    pytest.importorskip("commonroad_rp", reason="needs commonroad-reactive-planner (tendency[peers])")
    pytest.importorskip("libsumo", reason="the interactive folder needs libsumo (tendency[sumo])")
    from commonroad_files import Road, constant_speed, write_scenario
    from test_scenarios_interactive import _tiny_folder

    path = write_scenario(tmp_path / "DEU_Test-1_1_T-1.xml", Road(),
                          [constant_speed(10, 20.0, 3.4, 12.0, 21), constant_speed(11, 40.0, 0.0, 11.0, 21)])
    assert main(["evaluate", "--agent", "reactive-planner", "--scenario", "commonroad", "--scenario-file", str(path),
                 "--seed", "0", "--out", str(tmp_path / "replay")]) == 0
    metrics = json.loads((tmp_path / "replay" / "metrics.json").read_text())
    assert metrics["agent"] == "reactive-planner" and metrics["episodes"] == 2
    assert {"collisions", "at_fault_collisions", "mean_speed_mps", "speed_vs_human_mps"} <= set(metrics)
    assert metrics["planner"]["unhandled_failures"] == 0

    folder = _tiny_folder(tmp_path)
    assert main(["evaluate", "--agent", "reactive-planner", "--scenario", "commonroad-interactive", "--scenario-dir",
                 str(folder), "--seed", "3", "--out", str(tmp_path / "interactive")]) == 0
    metrics = json.loads((tmp_path / "interactive" / "metrics.json").read_text())
    assert {"success_rate", "collisions", "at_fault_collisions", "mean_speed_mps"} <= set(metrics)
    assert metrics["collisions"] == 0 and metrics["planner"]["unhandled_failures"] == 0
