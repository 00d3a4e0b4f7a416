"""The measurement scripts under scripts/ run on a tiny budget and report what their docs say."""
from __future__ import annotations

import json

from conftest import load_script


def test_random_tendency_ladder__counts_every_step_once(capsys):
    script = load_script("scripts/random_tendency_ladder.py")
    assert script.main(["--variant", "congested", "--episodes", "1", "--steps", "20", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["steps"] == 20 and sum(result["rungs"].values()) == 20
    assert result["collisions"] == 0 and 0 <= result["deferred_lane_changes"] <= 20
    assert script.failure_kind("nominal:Solve_Succeeded: ends in lane 0 unable to stop behind its leader") == \
        "nominal:ends unable to stop behind a leader"
