"""The stress suite: every family generates what it claims, faults reach the ladder, Ray equals serial."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import make_scene
from tendency.cli import main
from tendency.perception.scene import D, S, SPEED, LaneMap
from tendency.scenarios import make_scenario
from tendency.stress import FAMILIES, families
from tendency.stress.faults import FaultLog, InjectedSolverFault, inject_solver_faults, remove_solver_faults
from tendency.stress.perception import Perception, PerceptionFaults
from tendency.stress.runner import AgentChoice, EpisodeTask, episode_config, run_stress_episode, strip_timing, summarise

HOLD = np.array([8.0, 0.0], dtype=np.float32)


def _paper_env(**overrides):
    return make_scenario("dense-highway", "paper", **overrides).unwrapped


def _row(env, uid):
    return int(np.flatnonzero(env.scene.traffic_ids == uid)[0])


# ------------------------------------------------------------------------------------------------ families
@pytest.mark.parametrize("name", list(FAMILIES))
def test_family__draws_are_deterministic_and_make_valid_configs(name):
    family = FAMILIES[name]
    a = [family.sample(np.random.default_rng(k), 20.0).drawn for k in range(20)]
    b = [family.sample(np.random.default_rng(k), 20.0).drawn for k in range(20)]
    assert a == b
    for k in range(20):
        config, setup, *_ = episode_config(EpisodeTask(AgentChoice("mpc"), name, k, seed=3))
        assert config.duration_s == 20.0 and config.name == "dense-highway"


def test_family_ranges__the_issues_cut_in_and_hard_brake_ranges():
    draws = [FAMILIES["cut-in-right"].sample(np.random.default_rng(k), 20.0) for k in range(200)]
    gap = np.array([d.drawn["cut_in_gap_m"] for d in draws])
    lateral = np.array([d.drawn["cut_in_lateral_time_s"] for d in draws])
    ratio = np.array([d.drawn["cut_in_speed_ratio"] for d in draws])
    assert gap.min() >= 3.0 and gap.max() <= 10.0 and np.ptp(gap) > 5.0
    assert lateral.min() >= 0.3 and lateral.max() <= 0.8 and ratio.min() >= 0.7 and ratio.max() <= 1.0
    assert all(d.scenario["cut_in_lane"] == 0 for d in draws)  # right of the ego's middle lane
    assert FAMILIES["cut-in-left"].sample(np.random.default_rng(0), 20.0).scenario["cut_in_lane"] == 2
    decel = np.array([FAMILIES["hard-brake"].sample(np.random.default_rng(k), 20.0).drawn["lead_brake_decel"]
                      for k in range(200)])
    assert decel.min() >= 6.0 and decel.max() <= 9.0


def test_families__unknown_name_is_one_clear_error():
    from tendency.errors import ConfigError

    with pytest.raises(ConfigError, match="--families: unknown family 'bogus'; allowed: hard-brake, cut-out"):
        families(["hard-brake", "bogus"])
    assert [f.name for f in families(["truck", "hard-brake"])] == ["hard-brake", "truck"]  # the suite's order


def test_hard_brake__leader_decelerates_at_the_sampled_rate_to_a_stop():
    env = _paper_env(lead_gap_m=30.0, lead_speed=10.0, lead_brake_time_s=2.0, lead_brake_decel=7.3, duration_s=8.0)
    env.reset(seed=1)
    lead = _row(env, 0)  # the scripted leader is the first traffic vehicle
    assert env.scene.traffic[lead, D] == pytest.approx(env.scene.ego[D])
    speeds = []
    for _ in range(60):
        env.step(np.array([6.0, 0.0], dtype=np.float32))
        speeds.append(env.scene.traffic[lead, SPEED])
    speeds = np.array(speeds)
    decel = -np.diff(speeds) / 0.1
    braking = (np.arange(1, 60) >= 20) & (speeds[1:] > 0.0) & (speeds[:-1] > 7.3 * 0.1)
    assert braking.sum() >= 10
    assert decel[braking] == pytest.approx(7.3, abs=1e-6)
    assert speeds[-1] == 0.0 and np.all(speeds >= 0.0)  # a standstill, never reverse
    assert np.all(decel[:19] < 3.0)  # before the event it drives as IDM would (no harder than comfortable braking)


def test_cut_out__leader_leaves_late_and_reveals_the_stopped_car():
    env = _paper_env(lead_gap_m=20.0, lead_speed=10.0, lead_cut_out_gap_m=20.0, obstacle_rows=((120.0, (1,)),),
                     duration_s=15.0)
    env.reset(seed=2)
    lead, stopped = _row(env, 0), np.flatnonzero(env.traffic_static)[0]
    assert env.scene.traffic[stopped, S] == pytest.approx(120.0) and env.scene.traffic[stopped, D] == pytest.approx(3.5)
    left_at = speed_then = None
    for _ in range(140):
        env.step(np.array([5.0, 0.0], dtype=np.float32))
        t = env.scene.traffic
        if left_at is None and abs(t[lead, D] - 3.5) > 0.5:
            left_at = t[stopped, S] - t[lead, S] - 5.0  # bumper gap when it had visibly started to leave
            speed_then = t[lead, SPEED]
    assert left_at is not None and 5.0 < left_at <= 20.0
    assert speed_then > 9.0  # near its 10 m/s (less a little IDM following): it had not braked for the stopped car: it revealed it late
    assert abs(env.scene.traffic[lead, D] - 3.5) == pytest.approx(3.5, abs=0.3)  # in a side lane now


def test_cut_in_right__scripted_car_moves_from_the_right_lane_into_the_ego_lane():
    env = _paper_env(cut_in_time_s=3.0, cut_in_lane=0, cut_in_gap_m=6.0, cut_in_lateral_time_s=0.3, duration_s=8.0)
    env.reset(seed=0)
    car = _row(env, 0)
    assert env.scene.traffic[car, D] == pytest.approx(0.0)
    for _ in range(60):
        env.step(np.array([8.0, 0.0], dtype=np.float32))
    assert env.scene.traffic[car, D] == pytest.approx(3.5, abs=0.3)


def test_truck__long_vehicles_have_their_size_in_the_scene_and_the_planners_constraints():
    from tendency.planning.nmpc import Objective, TendencyPlanner
    from tendency.resolve import planner_limits_from

    config, setup, seed, *_ = episode_config(EpisodeTask(AgentChoice("mpc"), "truck", 0, seed=0))
    env = make_scenario("dense-highway", "paper", config=config).unwrapped
    env.reset(seed=seed)
    sizes = env.scene.traffic_sizes(5.0, 2.0)
    trucks = sizes[:, 0] > 5.0
    assert trucks.sum() == setup.drawn["n_trucks"] and 3 <= trucks.sum() <= 5
    assert np.all((sizes[trucks, 0] >= 12.0) & (sizes[trucks, 0] <= 16.0)) and np.all(sizes[trucks, 1] == 2.5)
    assert np.all(env.scene.traffic[trucks, SPEED] <= 9.0)
    assert np.all(sizes[~trucks] == [5.0, 2.0])
    # the planner's slots carry each selected vehicle's own size
    planner = TendencyPlanner(planner_limits_from(config))
    scene = make_scene([0.0, 3.5, 0.0, 10.0], [[30.0, 3.5, 0.0, 7.0], [5.0, 0.0, 0.0, 8.0]],
                       sizes=[[14.0, 2.5], [5.0, 2.0]])
    impact = planner.select(scene)
    step = planner.step_data(scene, Objective(np.zeros((3, 3)), np.array([0.0, 1.0, 0.0])), impact)
    assert any(np.allclose(size, [14.0, 2.5]) for size in step.obstacle_size)
    assert any(np.allclose(size, [5.0, 2.0]) for size in step.obstacle_size)


def test_truck__traffic_behind_a_truck_keeps_its_distance():
    env = _paper_env(n_trucks=5, duration_s=30.0)
    env.reset(seed=4)
    for _ in range(300):
        _, _, term, _, info = env.step(np.array([0.0, 0.0], dtype=np.float32))  # the ego stops, out of the way
        if term:
            break
    assert info["traffic_crashes"] == 0


def test_stalled__stopped_car_is_perceived_only_within_the_discovery_range():
    config, setup, seed, noise, _ = episode_config(EpisodeTask(AgentChoice("mpc"), "stalled", 0, seed=0))
    env = make_scenario("dense-highway", "paper", config=config).unwrapped
    env.reset(seed=seed)
    stopped = np.flatnonzero(env.traffic_static)
    assert len(stopped) == 1
    perception = Perception(setup.perception, noise, env.traffic_static, 5.0)
    scene = env.scene
    uid = scene.traffic_ids[stopped[0]]
    far = perception.perceive(scene)
    assert uid not in far.traffic_ids and len(far.traffic) == len(scene.traffic) - 1
    near_s = scene.traffic[stopped[0], S] - 5.0 - setup.drawn["discovered_at_m"] + 1.0
    near = perception.perceive(make_scene([near_s, 3.5, 0.0, 8.0], scene.traffic))
    assert uid in near.traffic_ids


def test_dense__thirty_or_more_vehicles():
    for k in range(20):
        config, _, seed, *_ = episode_config(EpisodeTask(AgentChoice("mpc"), "dense", k, seed=0))
        env = make_scenario("dense-highway", "paper", config=config).unwrapped
        env.reset(seed=seed)
        assert config.n_traffic >= len(env.scene.traffic) >= 30


def test_lanes__two_or_four_lanes_of_the_drawn_width():
    seen = set()
    for k in range(8):
        config, setup, seed, *_ = episode_config(EpisodeTask(AgentChoice("mpc"), "lanes", k, seed=0))
        env = make_scenario("dense-highway", "paper", config=config).unwrapped
        env.reset(seed=seed)
        lanes = env.scene.lane_map
        assert lanes.n_lanes in (2, 4) and 3.0 <= lanes.lane_width <= 3.75
        assert lanes.lane_width == setup.drawn["lane_width"]
        seen.add(lanes.n_lanes)
    assert seen == {2, 4}


def test_noisy__perception_noise_and_dropouts_at_the_stated_rates():
    faults = PerceptionFaults(position_noise_m=0.2, speed_noise_mps=0.2, drop_probability=0.02, drop_steps=(2, 5))
    truth = make_scene([0.0, 3.5, 0.0, 10.0], [[20.0 + 10 * k, 3.5 * (k % 3), 0.0, 9.0] for k in range(20)])
    perception = Perception(faults, np.random.default_rng(0), np.zeros(20, dtype=bool), 5.0)
    errors, speed_errors, seen = [], [], 0
    for _ in range(500):
        scene = perception.perceive(truth)
        ids = scene.traffic_ids
        errors.append(scene.traffic[:, [S, D]] - truth.traffic[ids][:, [S, D]])
        speed_errors.append(scene.traffic[:, SPEED] - truth.traffic[ids][:, SPEED])
        seen += len(ids)
    assert np.std(np.concatenate(errors)) == pytest.approx(0.2, rel=0.05)
    assert np.std(np.concatenate(speed_errors)) == pytest.approx(0.2, rel=0.05)
    # a dropout starts with p = 0.02 per visible vehicle-step and lasts 2-5 steps (3.5 on average)
    missing = 1.0 - seen / (500 * 20)
    assert 0.03 < missing < 0.10 and perception.dropouts > 50


def test_noisy__one_step_of_actuator_delay():
    from tendency.stress.runner import _drive
    from tendency.stress.families import EpisodeSetup

    class Recorder:
        """Commands a new speed every step and remembers what it asked for."""
        name = "recorder"

        def __init__(self, planner_agent):
            self.inner, self.asked = planner_agent, []

        def reset(self):
            self.inner.reset()

        def act(self, scene):
            decision = self.inner.act(scene)
            control = np.array([8.0 + 0.1 * len(self.asked), 0.0])
            self.asked.append(control)
            from dataclasses import replace
            return replace(decision, control=control)

    from tendency.agents import MpcAgent

    env = _paper_env(duration_s=1.0)
    env.reset(seed=0)
    agent = Recorder(MpcAgent())
    setup = EpisodeSetup(perception=PerceptionFaults(actuator_delay_steps=1))
    record = _drive(env, agent, setup, np.random.default_rng(0), FaultLog(), 0)
    assert record["steps"] == 10 and not record["collided"]
    # the vehicle applies the command of the step before (the first step holds the start speed, 8 m/s)
    assert env.scene.ego[SPEED] == pytest.approx(agent.asked[-2][0], abs=1e-6)
    assert agent.asked[-1][0] > agent.asked[-2][0]


# ------------------------------------------------------------------------------------------------ faults
@pytest.mark.parametrize("kind", ["failure", "nan", "exception"])
def test_faults__every_injected_fault_is_answered_by_the_ladder(kind):
    from tendency.agents import MpcAgent
    from tendency.planning.nmpc import Rung
    from tendency.stress import faults as fault_module

    agent = MpcAgent()
    log = FaultLog()
    rng = np.random.default_rng(0)
    inject_solver_faults(agent.planner, rng, 1.0, log)
    for problem in ("_nominal", "_retry", "_relaxed"):  # every call a fault of this kind
        getattr(agent.planner, problem).solver.rng = _Fixed(kind)
    scene = make_scene([0.0, 3.5, 0.0, 10.0], [[40.0, 3.5, 0.0, 8.0]])
    decision = agent.act(scene)
    assert np.all(np.isfinite(decision.control))
    assert decision.plan.rung == Rung.EMERGENCY  # every rung failed: the emergency plan decided
    assert len(log.faults) >= 1 and {k for _, _, k in log.faults} == {kind}
    assert len(decision.plan.failures) >= len(log.faults)
    if kind == "exception":
        assert any(InjectedSolverFault.__name__ in f for f in decision.plan.failures)
    if kind == "failure":
        assert all(fault_module.INJECTED_FAILURE_STATUS in f for f in decision.plan.failures)
    remove_solver_faults(agent.planner)
    assert agent.act(scene).plan.rung == Rung.NOMINAL  # the planner is itself again


class _Fixed:
    """A stand-in generator: every call is a fault of one kind."""

    def __init__(self, kind):
        from tendency.stress.faults import FAULT_KINDS

        self.index = FAULT_KINDS.index(kind)

    def random(self):
        return 0.0

    def integers(self, n):
        return self.index


def test_faults_family__faults_logged_and_answered_no_collision():
    record = run_stress_episode(EpisodeTask(AgentChoice("mpc"), "faults", 0, seed=0, duration_s=10.0, fault_rate=0.2))
    assert record["injected_faults"]["exception"] > 0 and record["injected_faults"]["nan"] > 0
    assert record["injected_faults"]["failure"] > 0
    assert record["failed_attempts"] >= sum(record["injected_faults"].values())
    assert record["unhandled_failures"] == 0 and not record["collided"] and record["steps"] == 100


# ------------------------------------------------------------------------------------------------ at fault
@pytest.mark.parametrize("other,size,at_fault", [
    ([91.5, 3.5, 0.0, 12.0], [14.0, 2.5], False),  # rear-ended by a truck in a held lane (its centre 8.5 m behind)
    ([108.0, 3.5, 0.0, 6.0], [14.0, 2.5], True),  # drove into a truck's tail
    ([100.0, 1.3, 0.0, 6.0], [14.0, 2.5], True),  # side contact with a wide truck
])
def test_at_fault__long_vehicles_are_judged_with_their_own_box(other, size, at_fault):
    env = make_scenario("dense-highway").unwrapped
    env.reset(seed=0)
    scene = make_scene([100.0, 3.5, 0.0, 10.0], [other], time=10.0, sizes=[size],
                       lane_map=LaneMap(n_lanes=3, lane_width=3.5, right_edge=-1.75))
    env._lane, env._lane_since = scene.ego_lane, 5.0
    assert env._contact(scene)[0]  # they do touch (with the default box the first case would not)
    assert env.at_fault(scene) is at_fault


# ------------------------------------------------------------------------------------------------ runs
def test_summarise__counts_rungs_faults_and_worst_step():
    base = {"collided": False, "at_fault_collision": False, "off_road": False, "completed": True, "steps": 10,
            "mean_speed_mps": 10.0, "min_distance_m": 2.0, "fallbacks": {"retry": 1, "relaxed": 0, "emergency": 2},
            "worst_step_ms": 5.0, "failed_attempts": 3, "injected_faults": {"failure": 1, "nan": 0, "exception": 2},
            "unhandled_failures": 0}
    other = {**base, "collided": True, "at_fault_collision": True, "min_distance_m": 0.0, "worst_step_ms": 9.0}
    s = summarise([base, other])
    assert (s["episodes"], s["collisions"], s["at_fault_collisions"], s["min_distance_m"]) == (2, 1, 1, 0.0)
    assert s["fallbacks"] == {"retry": 2, "relaxed": 0, "emergency": 4} and s["worst_step_ms"] == 9.0
    assert s["injected_faults"] == {"failure": 2, "nan": 0, "exception": 4, "total": 6}


def test_summarise__counts_nuplans_at_fault_rule_beside_ours():
    base = {"collided": True, "at_fault_collision": True, "at_fault_nuplan_collision": False, "off_road": False,
            "completed": False, "steps": 10, "mean_speed_mps": 10.0, "min_distance_m": 0.0,
            "fallbacks": {"retry": 0, "relaxed": 0, "emergency": 0}, "worst_step_ms": 5.0, "failed_attempts": 0,
            "injected_faults": {"failure": 0}, "unhandled_failures": 0}
    s = summarise([base, {**base, "at_fault_nuplan_collision": True}, {**base, "at_fault_collision": False}])
    assert (s["at_fault_collisions"], s["at_fault_nuplan_collisions"]) == (2, 1)
    assert 0 < s["at_fault_nuplan_rate_upper_95"] < 1


def _stress_cli(out, *extra):
    return main(["stress", "--agent", "mpc", "--families", "hard-brake", "faults", "--episodes-per-family", "1",
                 "--seed", "2", "--duration", "10", "--out", str(out), *extra])


@pytest.mark.slow
def test_stress__ray_and_serial_runs_give_the_same_stress_json(tmp_path):
    assert _stress_cli(tmp_path / "serial", "--jobs", "1") == 0
    assert _stress_cli(tmp_path / "ray", "--jobs", "2") == 0
    serial, ray = (json.loads((tmp_path / d / "stress.json").read_text()) for d in ("serial", "ray"))
    assert strip_timing(serial) == strip_timing(ray)
    assert serial["total"]["episodes"] == 2 and serial["families"]["faults"]["injected_faults"]["total"] > 0
    for d in ("serial", "ray"):
        assert {"config.yaml", "stress.json", "stress.md", "episodes.json", "run.json"} <= \
            {p.name for p in (tmp_path / d).iterdir()}
    assert json.loads((tmp_path / "ray" / "run.json").read_text())["ray"] is True


@pytest.mark.parametrize("argv,message", [
    (["--families", "bogus"], "--families: unknown family 'bogus'; allowed: hard-brake"),
    (["--episodes-per-family", "0"], "--episodes-per-family: must be >= 1"),
    (["--duration", "5"], "--duration: must be >= 10 s"),
    (["--jobs", "0"], "--jobs: must be >= 1"),
    (["--fault-rate", "2"], "--fault-rate: must be in [0, 1]"),
    (["--agent", "mpc", "--checkpoint", "models/x"], "--checkpoint: only applies to --agent tendency or sac-e2e"),
])
def test_stress_cli__bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    args = {"--agent": "mpc", "--families": "hard-brake", "--episodes-per-family": "1", "--seed": "0",
            "--out": str(tmp_path / "run")}
    flags = dict(zip(argv[::2], argv[1::2]))
    args.update(flags)
    rc = main(["stress", *[x for kv in args.items() for x in kv]])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "run").exists()


def test_stress_cli__refuses_a_non_empty_out(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x").write_text("")
    assert _stress_cli(tmp_path / "run", "--jobs", "1") == 2
    assert "already exists and is not empty" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate__episodes_as_ray_tasks_give_the_serial_logs(tmp_path):
    argv = ["evaluate", "--agent", "mpc", "--scenario", "cut-in", "--episodes", "2", "--seed", "4", "--duration", "4"]
    assert main([*argv, "--out", str(tmp_path / "serial")]) == 0
    assert main([*argv, "--jobs", "2", "--out", str(tmp_path / "ray")]) == 0
    for k in range(2):
        a, b = (np.load(tmp_path / d / "episodes" / f"episode_{k:03d}.npz") for d in ("serial", "ray"))
        for key in ("ego", "control", "rung", "traffic", "min_gap_m"):
            assert np.array_equal(a[key], b[key]), key
    serial, ray = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("serial", "ray"))
    assert serial["collisions"] == ray["collisions"] and serial["mean_speed_mps"] == ray["mean_speed_mps"]
