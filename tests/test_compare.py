"""`tendency compare`: paired per-episode differences, and refusal of runs that drove other episodes."""
from __future__ import annotations

import json

import pytest
import yaml

from tendency.cli import main


def _run(dir_, agent, seeds, speeds, tendency=None, scenario="dense-highway"):
    dir_.mkdir()
    per = [{"seed": s, "mean_speed_mps": v, "time_in_lane": [0.0, 1.0 - 0.1 * (k % 2), 0.1 * (k % 2)]}
           for k, (s, v) in enumerate(zip(seeds, speeds))]
    metrics = {"agent": agent, "scenario": scenario, "variant": "default", "collisions": 0, "completion_rate": 1.0, "mean_speed_mps": sum(speeds) / len(speeds),
               "speed_std_mps": 0.1, "min_distance_m": 0.5, "planner": {"fallbacks": 3}, "per_episode": per}
    (dir_ / "metrics.json").write_text(json.dumps(metrics))
    (dir_ / "config.yaml").write_text(yaml.safe_dump({"agent": agent, "tendency": tendency}))
    return dir_


def test_compare__paired_difference_standard_error_and_wins(tmp_path, capsys):
    base = _run(tmp_path / "mpc", "mpc", [1, 2, 3, 4], [7.0, 8.0, 6.0, 9.0])
    run = _run(tmp_path / "learned", "tendency", [1, 2, 3, 4], [7.5, 8.1, 6.0, 9.4], tendency="learned")
    assert main(["compare", str(run), "--baseline", str(base), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    vs = rows[1]["vs_baseline"]
    assert rows[0]["vs_baseline"] is None and rows[1]["label"] == "tendency (learned)"
    assert vs["mean_diff_mps"] == pytest.approx(0.25)  # diffs 0.5, 0.1, 0.0, 0.4
    assert vs["se_mps"] == pytest.approx(0.238047614 / 2, rel=1e-6)
    assert (vs["faster_episodes"], vs["slower_episodes"], vs["episodes"]) == (3, 0, 4)
    assert rows[1]["left_start_lane_episodes"] == 2  # episodes 1 and 3 spent 10 % in the left lane
    assert main(["compare", str(run), "--baseline", str(base)]) == 0
    assert "| 2/4 | +0.25 ± 0.12 | 3/4 |" in capsys.readouterr().out


def test_compare__runs_on_other_episodes_are_refused_with_one_line(tmp_path, capsys):
    base = _run(tmp_path / "mpc", "mpc", [1, 2], [7.0, 8.0])
    other = _run(tmp_path / "other", "tendency", [1, 5], [7.0, 8.0], tendency=0.0)
    assert main(["compare", str(other), "--baseline", str(base)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "different episodes" in err
    assert main(["compare", str(other), "--baseline", str(tmp_path / "missing")]) == 2
    assert "not a finished evaluation run" in capsys.readouterr().err


def test_compare__runs_of_another_scenario_are_refused(tmp_path, capsys):
    base = _run(tmp_path / "mpc", "mpc", [1, 2], [7.0, 8.0])
    other = _run(tmp_path / "cutin", "mpc", [1, 2], [9.0, 9.0], scenario="cut-in")
    assert main(["compare", str(other), "--baseline", str(base)]) == 2
    assert "compare like with like" in capsys.readouterr().err
