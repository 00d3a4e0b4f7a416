"""benchmarks/planner_latency.py on a tiny budget: it runs and its JSON has every field, finite."""
from __future__ import annotations

import importlib.util
import json
import math
import pathlib

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "planner_latency.py"
FIELDS = ("median_ms", "p95_ms", "p99_ms", "max_ms", "naive_median_ms", "speedup_median", "failures", "unhandled")


def test_planner_latency__writes_the_json_fields(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("planner_latency", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "latency.json"
    assert bench.main(["--episodes", "1", "--steps", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    for field in FIELDS:
        assert isinstance(result[field], (int, float)) and math.isfinite(result[field]), field
    assert result["steps"] == 5 and result["unhandled"] == 0 and result["codegen"] == "none"
    assert "naive: single shooting, cold" in capsys.readouterr().out
