"""The measurement scripts under scripts/ run on a tiny budget and report what their docs say."""
from __future__ import annotations

import json

import numpy as np
import yaml
from conftest import load_script


def test_random_tendency_ladder__counts_every_step_once(capsys):
    script = load_script("scripts/random_tendency_ladder.py")
    assert script.main(["--variant", "congested", "--episodes", "1", "--steps", "20", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["steps"] == 20 and sum(result["rungs"].values()) == 20
    assert result["collisions"] == 0 and 0 <= result["deferred_lane_changes"] <= 20
    assert script.failure_kind("nominal:Solve_Succeeded: ends in lane 0 unable to stop behind its leader") == \
        "nominal:ends unable to stop behind a leader"


def test_replay_windows__every_window_every_tracked_vehicle_totals(tmp_path, capsys):
    import pytest

    pytest.importorskip("commonroad", reason="needs commonroad-io (tendency[commonroad])")
    from commonroad_files import Road, constant_speed, write_scenario

    data = tmp_path / "data"
    data.mkdir()
    steps = 11  # 1 s windows
    write_scenario(data / "DEU_A-1_1_T-1.xml.gz", Road(), [constant_speed(1, 20.0, 3.4, 12.0, steps),
                                                            constant_speed(2, 60.0, 0.0, 10.0, steps)])
    write_scenario(data / "DEU_B-1_1_T-1.xml", Road(), [constant_speed(5, 30.0, 7.2, 14.0, steps)])
    (data / "NOTICE.md").write_text("not a scenario")
    script = load_script("scripts/replay_windows.py")
    assert script.main(["--data", str(data), "--agent", "mpc", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["windows"], summary["episodes"], summary["collisions"]) == (2, 3, 0)
    assert summary["human_mean_speed_mps"] == pytest.approx(12.0)  # (12 + 10 + 14) / 3
    assert summary["human_distance_m"] == pytest.approx(12.0 * 0.9)  # 9 steps of 0.1 s at 12 m/s on average
    assert "3 episodes in 2 windows" in capsys.readouterr().out
    # --config reaches every window's evaluation
    config = tmp_path / "sqp.yaml"
    config.write_text("planner:\n  solver: sqp\n")
    assert script.main(["--data", str(data), "--agent", "mpc", "--config", str(config),
                        "--out", str(tmp_path / "sqp")]) == 0
    for window in ("DEU_A-1_1_T-1", "DEU_B-1_1_T-1"):
        resolved = yaml.safe_load((tmp_path / "sqp" / window / "config.yaml").read_text())
        assert resolved["planner_config"]["solver"] == "sqp"


def test_replay_windows__reactive_counts_handovers_and_nuplans_at_fault_rule(tmp_path, capsys):
    import pytest

    pytest.importorskip("commonroad", reason="needs commonroad-io (tendency[commonroad])")
    from commonroad_files import Road, constant_speed, write_scenario

    data = tmp_path / "data"
    data.mkdir()
    # the follower 2 is within its braking distance of vehicle 1 (the ego of episode 0) from the start
    write_scenario(data / "DEU_R-1_1_T-1.xml", Road(), [constant_speed(1, 40.0, 3.4, 10.0, 11),
                                                         constant_speed(2, 20.0, 3.4, 12.0, 11)])
    script = load_script("scripts/replay_windows.py")
    assert script.main(["--data", str(data), "--agent", "mpc", "--reactive", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["handovers"] >= 1 and summary["traffic_crashes"] == 0
    assert summary["at_fault_nuplan_collisions"] == 0 and summary["at_fault_nuplan_episodes"] == []
    resolved = yaml.safe_load((tmp_path / "out" / "DEU_R-1_1_T-1" / "config.yaml").read_text())
    assert resolved["scenario_config"]["reactive"] is True
    assert "handovers" in capsys.readouterr().out


def test_lookahead_headroom_and_its_student__pair_every_episode_and_keep_the_teachers_decisions(tmp_path, capsys):
    headroom = load_script("scripts/lookahead_headroom.py")
    out = tmp_path / "teacher"
    args = ["--episodes", "2", "--duration", "4", "--every", "2", "--horizon", "2", "--hold", "1", "--out", str(out)]
    assert headroom.main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["collisions"] == {"greedy": 0, "lookahead": 0}
    assert sorted(p.name for p in (out / "decisions").iterdir()) == ["episode_000.npz", "episode_001.npz"]
    assert headroom.main(args) == 0  # resumed: nothing driven again
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 4
    assert headroom.main([*args[:-2], "--shard", "2/2", "--out", str(out)]) == 2  # a shard out of range

    student = load_script("scripts/lookahead_student.py")
    model = tmp_path / "student"
    assert student.main(["fit", "--decisions", str(out), "--out", str(model)]) == 0
    meta = json.loads((model / "student.json").read_text())
    assert meta["decisions"] == 4 and meta["episodes"] == 2
    ev = tmp_path / "eval"
    assert student.main(["evaluate", "--student", str(model), "--episodes", "1", "--duration", "4",
                         "--out", str(ev)]) == 0
    result = json.loads((ev / "summary.json").read_text())
    assert result["episodes"] == 1 and result["collisions"] == {"greedy": 0, "student": 0}

    # the teacher's episodes again, with what the scene does not hold; a student that reads the history drives
    replayed = tmp_path / "replayed"
    assert student.main(["replay", "--decisions", str(out), "--out", str(replayed)]) == 0
    with np.load(out / "decisions" / "episode_001.npz") as z, np.load(replayed / "decisions" / "episode_001.npz") as r:
        assert all(np.array_equal(z[key], r[key], equal_nan=True) for key in z.files)
        history, desired, traffic = r["traffic_history"], r["traffic_desired_speed"], r["traffic"]
    assert np.array_equal(np.isfinite(history[..., 0]), np.isfinite(traffic[..., 0]))
    seen = np.isfinite(traffic[..., 0])
    assert (history[..., 0][seen] >= traffic[..., 3][seen] - 1e-9).all() and (desired[seen] > 0).all()
    assert student.main(["fit", "--decisions", str(out), "--extra", "history", "--out", str(tmp_path / "x")]) == 2
    assert "replay" in capsys.readouterr().err
    for extra in ("history", "desired"):
        assert student.main(["fit", "--decisions", str(replayed), "--extra", extra, "--out",
                             str(tmp_path / extra)]) == 0
    assert student.main(["evaluate", "--student", str(tmp_path / "desired"), "--episodes", "1", "--duration", "4",
                         "--out", str(tmp_path / "ev-desired")]) == 2
    assert "allowed for evaluate: none, history" in capsys.readouterr().err
    assert student.main(["evaluate", "--student", str(tmp_path / "history"), "--episodes", "1", "--duration", "4",
                         "--out", str(tmp_path / "ev-history")]) == 0
    assert json.loads((tmp_path / "ev-history" / "summary.json").read_text())["collisions"]["student"] == 0
