"""benchmarks/planner_latency.py on a tiny budget: it runs and its JSON has every field, finite."""
from __future__ import annotations

import json
import math

from conftest import load_script

FIELDS = ("median_ms", "p95_ms", "p99_ms", "max_ms", "max_over_median", "naive_median_ms", "speedup_median", "failures",
          "unhandled", "step_iterations")


def run_latency(tmp_path, *args: str) -> dict:
    """``benchmarks/planner_latency.py ARGS --json FILE`` on one episode; the JSON it wrote."""
    bench = load_script("benchmarks/planner_latency.py")
    out = tmp_path / "latency.json"
    assert bench.main(["--episodes", "1", *args, "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_planner_latency__writes_the_json_fields(tmp_path, capsys):
    result = run_latency(tmp_path, "--steps", "5")
    for field in FIELDS:
        assert isinstance(result[field], (int, float)) and math.isfinite(result[field]), field
    assert result["steps"] == 5 and result["unhandled"] == 0 and result["codegen"] == "none"
    assert "naive: single shooting, cold" in capsys.readouterr().out


def test_planner_latency__times_a_step_budget_beside_today_s_configuration(tmp_path, capsys):
    result = run_latency(tmp_path, "--steps", "3", "--step-budget-ms", "25", "--worst-repeats", "2")
    assert result["step_budget_ms"] == 25.0 and result["unhandled"] == 0 and result["today_unhandled"] == 0
    for field in ("worst_median_ms", "worst_max_ms", "worst_solved_max_ms", "today_worst_median_ms",
                  "today_worst_solved_median_ms", "today_median_ms"):
        assert math.isfinite(result[field]), field
    assert "worst-case path" in capsys.readouterr().out


def test_planner_profile__shares_add_up(tmp_path):
    profile = load_script("benchmarks/planner_profile.py")
    out = tmp_path / "profile.json"
    assert profile.main(["--episodes", "1", "--steps", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    shares = [result[k] for k in ("share_function_evaluations", "share_qp", "share_solver_rest",
                                  "share_python_outside_solver")]
    assert all(0.0 <= s <= 1.0 for s in shares) and abs(sum(shares) - 1.0) < 1e-6
    assert result["steps"] == 5 and result["solves_per_step_mean"] >= 1.0 and result["solver"] == "sqp"
    assert result["share_qp"] > 0.0 and result["share_function_evaluations"] > 0.0  # the SQP's pieces are timed
    assert profile.main(["--solver", "ipopt", "--episodes", "1", "--steps", "3", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["solver"] == "ipopt" and result["share_qp"] == 0.0 and result["share_function_evaluations"] > 0.0


def test_planner_latency__times_the_sqp_beside_today_s_configuration(tmp_path, capsys):
    result = run_latency(tmp_path, "--steps", "3", "--solver", "sqp", "--worst-repeats", "1")
    assert result["solver"] == "sqp" and result["unhandled"] == 0 and result["today_unhandled"] == 0
    for field in (*FIELDS, "today_median_ms", "ratio_today_median", "worst_max_ms", "today_worst_max_ms"):
        assert math.isfinite(result[field]), field
    assert "Gauss-Newton SQP" in capsys.readouterr().out
