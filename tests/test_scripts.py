"""The measurement scripts under scripts/ run on a tiny budget and report what their docs say."""
from __future__ import annotations

import importlib.util
import json
import pathlib

SCRIPTS = pathlib.Path(__file__).resolve().parents[1] / "scripts"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_random_tendency_ladder__counts_every_step_once(capsys):
    script = _load("random_tendency_ladder")
    assert script.main(["--variant", "congested", "--episodes", "1", "--steps", "20", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["steps"] == 20 and sum(result["rungs"].values()) == 20
    assert result["collisions"] == 0 and 0 <= result["deferred_lane_changes"] <= 20
    assert script.failure_kind("nominal:Solve_Succeeded: ends in lane 0 unable to stop behind its leader") == \
        "nominal:ends unable to stop behind a leader"
