"""CommonRoad's interactive benchmark (--scenario commonroad-interactive --scenario-dir DIR): SUMO traffic from the
folder's own .sumo.cfg reacting to the ego, the goal region, success metrics, the directory runner."""
from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from conftest import load_script

from tendency.cli import build_parser, main
from tendency.errors import ConfigError
from tendency.scenarios import SCENARIOS

DATA = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "commonroad-interactive"
# a lanelet goal reached after 2.7 s: a short episode
SHORT = DATA / "USA_US101-10_2_I-1-1"
needs_data = pytest.mark.skipif(not SHORT.is_dir(), reason="needs the shared interactive benchmark folders")


def _needs_backends():
    pytest.importorskip("commonroad", reason="needs commonroad-io (tendency[commonroad])")
    pytest.importorskip("libsumo", reason="needs libsumo (tendency[sumo])")


def test_listed_and_documented():
    assert "commonroad-interactive" in SCENARIOS
    assert SCENARIOS["commonroad-interactive"].simulators == ("interactive",)
    evaluate = next(a for a in build_parser()._subparsers._group_actions[0].choices.items() if a[0] == "evaluate")[1]
    assert "--scenario-dir" in evaluate.format_help()


@pytest.mark.parametrize("make, message", [
    (lambda tmp: tmp / "missing", "is not a directory"),
    (lambda tmp: (tmp / "X_1").mkdir() or tmp / "X_1", "has no X_1.cr.xml"),
])
def test_bad_folder__one_line_exit_2_nothing_written(tmp_path, capsys, make, message):
    folder = make(tmp_path)
    out = tmp_path / "run"
    code = main(["evaluate", "--agent", "mpc", "--scenario", "commonroad-interactive", "--scenario-dir", str(folder),
                 "--seed", "0", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--scenario-dir" in err and message in err
    assert not out.exists()


def test_scenario_dir_needed_and_only_here(tmp_path, capsys):
    assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad-interactive", "--seed", "0",
                 "--out", str(tmp_path / "a")]) == 2
    assert "needs --scenario-dir" in capsys.readouterr().err
    assert main(["evaluate", "--agent", "mpc", "--scenario", "cut-in", "--episodes", "1", "--scenario-dir",
                 str(tmp_path), "--seed", "0", "--out", str(tmp_path / "b")]) == 2
    assert "only applies to --scenario commonroad-interactive" in capsys.readouterr().err


@needs_data
def test_folder__road_frame_start_and_goal():
    _needs_backends()
    from tendency.scenarios.interactive import goal_lane, goal_speed, load_interactive

    sc = load_interactive(SHORT)
    assert sc.dt == 0.1 and sc.presimulation_steps >= 0 and (sc.ego_length, sc.ego_width) == (4.3, 1.6)
    assert sc.start[3] == pytest.approx(9.34) and abs(sc.start[2]) < 0.2  # heading in the road frame
    assert sc.lane_map.right_edge < sc.start[1] < sc.lane_map.left_edge  # the ego starts on the road
    assert sc.goal_steps == (27, 27) and sc.goal_d is not None
    xy, _ = sc.to_global(sc.start)
    assert np.allclose(xy, [0.0, 0.0], atol=1e-6)  # the planning problem's initial position, back again
    assert isinstance(goal_lane(str(sc.folder)), int) and goal_speed(sc) > 0


@needs_data
def test_same_seed_same_episode_and_traffic_reacts_in_sumo():
    _needs_backends()
    from tendency.agents import MpcAgent
    from tendency.evaluation.rollout import run_episode
    from tendency.scenarios import make_scenario

    env = make_scenario("commonroad-interactive", simulator="interactive", scenario_dir=str(SHORT), duration_s=1.0)
    try:
        agent = MpcAgent(n_lanes=env.unwrapped.lane_map.n_lanes, lane="start")
        first = run_episode(env, agent, 7)
        second = run_episode(env, agent, 7)
        assert first.steps == second.steps == 10
        assert np.array_equal(np.array(first.ego), np.array(second.ego))
        assert all(np.array_equal(a, b) for a, b in zip(first.traffic, second.traffic))
        assert len(first.traffic[0]) > 0 and not first.collided
        assert "ego" in env.unwrapped.simulator._sumo.vehicle.getIDList()  # the ego is a SUMO vehicle
    finally:
        env.close()


@needs_data
def test_run_interactive__goal_reached_success_and_not_run_folders(tmp_path, capsys):
    _needs_backends()
    data = tmp_path / "data"
    data.mkdir()
    (data / SHORT.name).symlink_to(SHORT.resolve())
    (data / "USA_US101-0_0_I-1-1").mkdir()  # incomplete: no .cr.xml
    unread = data / "USA_US101-0_1_I-1-1"  # complete, but the reader refuses it (here: not CommonRoad XML)
    unread.mkdir()
    for name in (f"{unread.name}.cr.xml", f"{unread.name}.sumo.cfg", "simulation_config.json"):
        (unread / name).write_text("{}" if name.endswith(".json") else "<commonRoad/>")
    script = load_script("scripts/run_interactive.py")
    assert script.main(["--data", str(data), "--agent", "mpc", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["scenarios"], summary["episodes"], summary["collisions"]) == (1, 1, 0)
    assert summary["success_rate"] == 1.0 and summary["time_to_goal_s"] == pytest.approx(2.7)
    assert list(summary["not_run"]) == ["USA_US101-0_0_I-1-1", unread.name]
    metrics = json.loads((tmp_path / "out" / SHORT.name / "metrics.json").read_text())
    assert metrics["success_rate"] == 1.0 and metrics["per_episode"][0]["end_reason"] == "goal_reached"
    assert {"collision_rate", "at_fault_collisions", "completion_rate"} <= set(metrics)
    assert "success 100.0 %" in capsys.readouterr().out
    # a second call finds the finished folder and only summarises
    assert script.main(["--data", str(data), "--agent", "mpc", "--out", str(tmp_path / "out")]) == 0
    # --include repeats (any glob); matching refused folders only is one line naming why each was refused
    assert script.main(["--data", str(data), "--agent", "mpc", "--include", "nothing*", "--include", SHORT.name,
                        "--out", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    assert script.main(["--data", str(data), "--agent", "mpc", "--include", "USA_US101-0_1*",
                        "--out", str(tmp_path / "out2")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{unread.name}: --scenario-dir" in err and not (tmp_path / "out2").exists()


def test_check_scenario_dir__needs_all_three_files(tmp_path):
    from tendency.scenarios.interactive import check_scenario_dir

    folder = tmp_path / "A_1"
    folder.mkdir()
    (folder / "A_1.cr.xml").write_text("<commonRoad/>")
    (folder / "A_1.sumo.cfg").write_text("<configuration/>")
    with pytest.raises(ConfigError, match="simulation_config.json"):
        check_scenario_dir(folder)


@needs_data
def test_goal_reference__ends_the_plan_at_the_goal_on_time():
    _needs_backends()
    from types import SimpleNamespace

    from tendency.scenarios.interactive import GoalReference, load_interactive

    folder = DATA / "USA_US101-10_1_I-1-1"  # a 2.2 m rectangle to be crossed at t = 7.0-8.0 s
    sc, reference = load_interactive(folder), GoalReference(str(folder))
    low, high = sc.goal_s
    # arrival where a steady change of speed gets there, inside the interval by a quarter of it
    assert low <= reference.s_goal <= high and 7.25 <= reference.t_goal <= 7.75
    assert reference.d == pytest.approx(sc.goal_d)  # the goal's lateral centre, not its lane's
    start = SimpleNamespace(ego=sc.start, time=0.0)
    assert reference(start, 3.0) < reference(start, reference.t_goal) == pytest.approx(reference.s_goal)
    late = SimpleNamespace(ego=np.array([reference.s_goal, 0.0, 0.0, 5.0]), time=8.0)
    assert reference(late, 3.0) > reference.s_goal  # past the goal's time: on as far as the speed allows


def _tiny_folder(root: pathlib.Path, *, goal_at: tuple[float, float] = (40.0, 3.5), steps: tuple[int, int] = (15, 25),
                 speeds: tuple[float, float] = (5.0, 15.0), simulation_steps: int = 40,
                 start_at: tuple[float, float, float] = (20.0, 3.5, 0.0)) -> pathlib.Path:
    """A folder of the interactive format written here: a straight 3-lane road (CommonRoad lanelets and the same
    road as a SUMO net built by netconvert), two SUMO cars, an ego starting in lane 1 at 10 m/s and a goal
    rectangle (4 m x 2 m) at ``goal_at`` (road x, y; lane 1's centre is y = 3.5), by default 20 m ahead of the ego
    in its lane, in the time steps ``steps`` and the speed interval ``speeds``; ``start_at``: the ego's road x, y
    and heading to the road."""
    import subprocess

    from commonroad_files import Road, scenario_xml

    from tendency.scenarios.sumo import _binary

    name = "ZAM_Tiny-1_1_I-1-1"
    folder = root / name
    folder.mkdir()
    road = Road(widths=(3.5, 3.5, 3.5), angle=0.5)
    start, goal = road.world(*start_at[:2]), road.world(*goal_at)
    problem = (f'<planningProblem id="1"><initialState><position><point><x>{start[0]:.6f}</x><y>{start[1]:.6f}</y>'
               f'</point></position><orientation><exact>{road.angle + start_at[2]}</exact></orientation>'
               '<time><exact>0</exact>'
               '</time><velocity><exact>10.0</exact></velocity><yawRate><exact>0.0</exact></yawRate><slipAngle>'
               '<exact>0.0</exact></slipAngle></initialState><goalState><position><rectangle><length>4.0</length>'
               f'<width>2.0</width><orientation>{road.angle}</orientation><center><x>{goal[0]:.6f}</x>'
               f'<y>{goal[1]:.6f}</y></center></rectangle></position><time><intervalStart>{steps[0]}</intervalStart>'
               f'<intervalEnd>{steps[1]}</intervalEnd></time><velocity><intervalStart>{speeds[0]}</intervalStart>'
               f'<intervalEnd>{speeds[1]}</intervalEnd></velocity></goalState></planningProblem>')
    xml = scenario_xml(road, []).replace("</commonRoad>", problem + "</commonRoad>")
    (folder / f"{name}.cr.xml").write_text(xml)
    a, b = road.world(0.0, 3.5), road.world(road.length, 3.5)  # the edge's centre line: lane 1's centre
    (folder / "n.nod.xml").write_text(f'<nodes><node id="a" x="{a[0]}" y="{a[1]}"/><node id="b" x="{b[0]}" '
                                      f'y="{b[1]}"/></nodes>')
    (folder / "e.edg.xml").write_text('<edges><edge id="r" from="a" to="b" numLanes="3" width="3.5" speed="30" '
                                      'spreadType="center"/></edges>')
    subprocess.run([_binary("netconvert"), "--node-files", str(folder / "n.nod.xml"), "--edge-files",
                    str(folder / "e.edg.xml"), "-o", str(folder / f"{name}.net.xml"), "--offset.disable-normalization",
                    "true", "--no-turnarounds", "true", "--no-warnings", "true"], check=True, capture_output=True)
    (folder / f"{name}.vehicles.rou.xml").write_text(
        '<routes><vType id="car" length="5.0" width="2.0" sigma="0.5"/><route id="r" edges="r"/>'
        '<vehicle id="1" type="car" route="r" depart="0" departLane="1" departPos="70" departSpeed="10"/>'
        '<vehicle id="2" type="car" route="r" depart="0" departLane="0" departPos="30" departSpeed="9"/></routes>')
    (folder / f"{name}.sumo.cfg").write_text(
        f'<configuration><input><net-file value="{name}.net.xml"/><route-files value="{name}.vehicles.rou.xml"/>'
        '</input><time><begin value="0"/><step-length value="0.1"/></time></configuration>')
    (folder / "simulation_config.json").write_text(json.dumps(
        {"dt": 0.1, "presimulation_steps": 0, "simulation_steps": simulation_steps, "ego_veh_length": 4.3,
         "ego_veh_width": 1.6}))
    return folder


def test_tiny_folder__goal_reached_same_command_same_episode(tmp_path):
    _needs_backends()
    folder = _tiny_folder(tmp_path)
    runs = []
    for out in ("a", "b"):
        assert main(["evaluate", "--agent", "mpc", "--scenario", "commonroad-interactive", "--scenario-dir",
                     str(folder), "--seed", "3", "--out", str(tmp_path / out)]) == 0
        metrics = json.loads((tmp_path / out / "metrics.json").read_text())
        with np.load(tmp_path / out / "episodes" / "episode_000.npz") as z:
            runs.append((metrics, z["ego"].copy(), z["traffic"].copy()))
    (metrics, ego, traffic), (_, ego_b, traffic_b) = runs
    assert metrics["success_rate"] == 1.0 and metrics["collisions"] == 0
    assert 1.5 <= metrics["time_to_goal_s"] <= 2.5 and metrics["per_episode"][0]["end_reason"] == "goal_reached"
    assert np.array_equal(ego, ego_b) and np.array_equal(traffic, traffic_b, equal_nan=True)
    assert traffic.shape[1] == 2  # both SUMO cars in the scene
    assert not any(p.name.startswith("output") or p.suffix == ".txt" for p in folder.iterdir())  # only read


def test_tiny_folder__bad_settings_are_one_line(tmp_path):
    _needs_backends()
    from tendency.scenarios.interactive import load_interactive

    folder = _tiny_folder(tmp_path)
    (folder / "simulation_config.json").write_text(json.dumps({"dt": 0.1, "presimulation_steps": -1}))
    with pytest.raises(ConfigError, match=r"'presimulation_steps' = -1; allowed: an integer in \[0, 100000\]"):
        load_interactive(folder)


def test_tiny_folder__an_ego_starting_on_a_lanelet_that_joins_at_an_angle_is_refused_in_one_line(tmp_path):
    """ZAM_Merge's ego starts on a ramp that joins at an angle, which the lane map leaves out: it was moved 30 m
    sideways onto the road and off it at once; it is refused (the tiny folder's ramp lanelet, 900)."""
    _needs_backends()
    from tendency.scenarios.interactive import load_interactive

    folder = _tiny_folder(tmp_path, start_at=(60.0, -1.75 - 3.5 - 12.5 + 1.75, 0.2))  # on the ramp, half-way
    with pytest.raises(ConfigError, match=r"starts off the road's lanes .* joins the road at an angle"):
        load_interactive(folder)


def test_lane_map__a_lanelet_running_the_other_way_is_no_lane_of_the_road():
    """DEU_B471: the far carriageway's lanelet beside the ego's runs the other way (its left and right bounds
    swapped in the road's frame): it made the lanes overlap and the folder was refused."""
    from commonroad.scenario.lanelet import Lanelet
    from commonroad_files import Road

    from tendency.scenarios.commonroad import FrenetFrame, _lane_map

    road = Road(widths=(3.5, 3.5), angle=0.3)
    s = np.linspace(0.0, road.length, 7)
    bounds = road.boundaries()
    own = Lanelet(road.world(s, bounds[1]), road.world(s, 0.0), road.world(s, bounds[0]), 1)
    # the oncoming lane left of it, its vertices in its own driving direction (s decreasing)
    oncoming = Lanelet(road.world(s[::-1], bounds[1]), road.world(s[::-1], 3.5), road.world(s[::-1], bounds[2]), 2)
    frame = FrenetFrame(own.center_vertices)
    lanes = _lane_map([own, oncoming], frame)
    assert lanes.n_lanes == 1 and lanes.widths[0] == pytest.approx(3.5)


def test_frenet_frame__to_world_inverts_to_frenet_along_a_bent_polyline():
    from tendency.scenarios.commonroad import FrenetFrame

    theta = np.linspace(0.0, 0.6, 13)  # a 200 m radius arc as a polyline
    frame = FrenetFrame(np.column_stack([200.0 * np.sin(theta), 200.0 * (1.0 - np.cos(theta))]))
    rng = np.random.default_rng(0)
    s, d = rng.uniform(5.0, 110.0, 50), rng.uniform(-6.0, 6.0, 50)
    xy, yaw = frame.to_world(s, d, 0.1)
    s2, d2, direction = frame.to_frenet(xy)
    # off the kinks (every 10 m) the projection is the segment's own: exact; near one, within the kink's wedge
    err = np.hypot(s2 - s, d2 - d)
    assert np.mean(err < 1e-6) > 0.9 and err.max() < 0.2
    assert np.allclose(yaw - direction, 0.1, atol=0.06)


def test_tiny_folder__settings_left_out_take_the_benchmark_interfaces_defaults(tmp_path):
    """Some published folders give only the traffic settings (no dt, no step counts): those take sumocr's
    defaults, as the benchmark's own simulation does; a value given but out of range is still refused."""
    _needs_backends()
    from tendency.scenarios.interactive import SUMOCR_DEFAULTS, load_interactive

    folder = _tiny_folder(tmp_path)
    (folder / "simulation_config.json").write_text(json.dumps({"veh_per_second": 5, "with_sumo_gui": True}))
    sc = load_interactive(folder)
    assert (sc.dt, sc.presimulation_steps, sc.simulation_steps) == (0.1, 30, 1000)
    assert SUMOCR_DEFAULTS["ego_veh_length"] == 4.3 and SUMOCR_DEFAULTS["ego_veh_width"] == 1.6
    (folder / "simulation_config.json").write_text(json.dumps({"dt": None}))
    with pytest.raises(ConfigError, match=r"'dt' = None; allowed: a number"):
        load_interactive(folder)


@needs_data
def test_goal_speed__a_goal_spot_is_arrived_at_the_middle_of_its_speed_interval():
    """A rectangle about a recorded driver's pose with a speed interval about its speed: the arrival speed is that
    speed (the interval's middle), not the average speed that reaches the spot, which sat at the interval's low
    end (USA_US101-15_3: 11.6 m/s needed on average, interval 12.5-18.5 m/s, arrival 12.1 m/s: missed)."""
    from tendency.scenarios.interactive import GOAL_SPOT_MAX_M, goal_speed, load_interactive

    sc = load_interactive(DATA / "USA_US101-15_3_I-1-1")
    assert sc.goal_s[1] - sc.goal_s[0] <= GOAL_SPOT_MAX_M
    assert goal_speed(sc) == pytest.approx(0.5 * (sc.goal_speed[0] + sc.goal_speed[1]))
    lanelet_goal = load_interactive(DATA / "USA_US101-11_2_I-1-1")  # a goal lanelet: the whole road's length
    assert lanelet_goal.goal_s[1] - lanelet_goal.goal_s[0] > GOAL_SPOT_MAX_M
    assert goal_speed(lanelet_goal) > 0.5 * (lanelet_goal.goal_speed[0] + lanelet_goal.goal_speed[1])


@needs_data
def test_goal_reference__a_goal_of_time_only_keeps_the_road_until_its_time():
    """USA_US101-5_2: survive 10 s on a 119 m road from s = 43.6 m at 8.4 m/s, which would leave the road at
    about 9 s: the desired speed and the terminal target are those that make the road last."""
    from types import SimpleNamespace

    from tendency.scenarios.interactive import GoalReference, goal_speed, load_interactive

    folder = DATA / "USA_US101-5_2_I-1-1"
    sc = load_interactive(folder)
    assert sc.goal_s is None and sc.start[3] * sc.duration_s > sc.lane_map.route_length - sc.start[0]
    room = sc.lane_map.route_length - sc.ego_length - sc.start[0]
    assert goal_speed(sc) == pytest.approx(room / sc.duration_s)
    ref = GoalReference(str(folder))
    scene = SimpleNamespace(ego=np.array(sc.start), time=0.0)
    assert ref(scene, 3.0) == pytest.approx(sc.start[0] + 3.0 * room / sc.duration_s)
    late = SimpleNamespace(ego=np.array([ref.s_end - 1.0, 0.0, 0.0, 8.0]), time=sc.duration_s - 1.0)
    assert ref(late, 3.0) == pytest.approx(ref.s_end - 1.0 + 3.0)  # 1 m left for the last second: 1 m/s


@needs_data
def test_arrival_time__a_long_goal_interval_is_no_call_for_speed():
    """USA_US101-22_4: a spot 213 m ahead, to be reached anywhere in 0-16.6 s. The interval's middle (8.3 s) asked
    for 26 m/s; the arrival is when the initial speed gets there, inside the interval by 1 s."""
    from tendency.scenarios.interactive import arrival_time, goal_speed, load_interactive

    sc = load_interactive(DATA / "USA_US101-22_4_I-1-1")
    t = arrival_time(sc)
    assert t == pytest.approx(sc.duration_s - 1.0) and goal_speed(sc) < 1.1 * sc.start[3]


def _episode(tmp_path, folder, *agent) -> dict:
    out = tmp_path / f"run-{'-'.join(agent).replace('--', '')}"
    assert main(["evaluate", *agent, "--scenario", "commonroad-interactive", "--scenario-dir", str(folder),
                 "--seed", "0", "--out", str(out)]) == 0
    return json.loads((out / "metrics.json").read_text())["per_episode"][0]


def test_tiny_folder__a_tendency_away_from_the_goal_lane_is_overridden_by_the_route(tmp_path):
    """The goal 40 m ahead in the left lane at t = 3.5-4.5 s: the tendency -1 (the right lane) would never get there;
    the route (the goal lane by its deadline, 4 s: no time for another lane) takes the ego into the left lane."""
    _needs_backends()
    folder = _tiny_folder(tmp_path, goal_at=(60.0, 7.0), steps=(35, 45), simulation_steps=60)
    from tendency.evaluation.agents import goal_route
    from tendency.scenarios.config import ScenarioConfig

    route = goal_route(ScenarioConfig(simulator="interactive", scenario_dir=str(folder)))
    assert route.goal_lane == 2 and 3.5 <= route.deadline_s <= 4.5 and route.lane_band(0.0, 3) == (2, 2)
    episode = _episode(tmp_path, folder, "--agent", "tendency", "--tendency", "-1")
    assert episode["success"] and episode["lane_changes"] >= 1 and not episode["collided"]


def test_tiny_folder__a_stop_goal_is_reached_at_standstill(tmp_path):
    """A goal rectangle 30 m ahead with a speed interval of 0-0.1 m/s (the benchmark's ACC scenes), anywhere in
    0.5-9 s: the reference arrives there at standstill and stays; the MPC and the greedy rule stop inside it."""
    _needs_backends()
    from types import SimpleNamespace

    from tendency.scenarios.interactive import GoalReference, load_interactive

    folder = _tiny_folder(tmp_path, goal_at=(50.0, 3.5), steps=(5, 90), speeds=(0.0, 0.1), simulation_steps=100)
    sc, reference = load_interactive(folder), GoalReference(str(folder))
    assert sc.goal_is_stop and reference.arrival_speed == 0.0
    assert reference.s_goal == pytest.approx(0.5 * (sc.goal_s[0] + sc.goal_s[1]))  # the middle, not the near end
    assert reference.t_goal <= 9.0 - 1.0  # standstill well before the goal's time ends
    there = SimpleNamespace(ego=np.array([reference.s_goal - 0.5, 0.0, 0.0, 0.3]), time=reference.t_goal + 0.5)
    assert reference(there, 3.0) == reference.s_goal  # after the arrival: stand still at the goal
    for agent in (["--agent", "mpc"], ["--agent", "tendency", "--tendency", "greedy"]):
        episode = _episode(tmp_path, folder, *agent)
        assert episode["success"], agent
