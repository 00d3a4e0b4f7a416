"""`tendency falsify` and `tendency evaluate --case`: the families' parameter boxes, the objective, the search
finding a planted weakness, case files replayed bit for bit, and the committed worst cases as regression tests."""
from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.stress import FAMILIES
from tendency.stress.falsify import CASE_FORMAT, default_families, min_ttc_s, objective, read_case, replay_case

CASES = sorted((pathlib.Path(__file__).parent / "data" / "cases").glob("*.json"))
# Cases the default planner still fails, each a known, documented defect to fix (strict: the test says so once
# the case passes). docs/stress.md, "Falsification results".
KNOWN_FAILURES: dict[str, str] = {}  # case file stem -> why today's planner still fails it (strict xfail)
# a planner that assumes the leader can brake at only 1 m/s^2 and checks that only at the horizon's end
WEAK_PLANNER = "planner:\n  stopping_rows: terminal\n  lead_brake_decel: 1.0\n"
# the stopping constraint at every step of the plan, for a leader that brakes as hard as hard-brake's can
SAFE_STOPPING = {"stopping_rows": "every-step", "lead_brake_decel": 9.0}


@pytest.mark.parametrize("name", list(FAMILIES))
def test_family_box__explicit_parameters_rebuild_the_random_draw(name):
    family = FAMILIES[name]
    for k in range(20):
        for duration in (10.0, 20.0):
            drawn = family.sample(np.random.default_rng(k), duration, 0.1)
            params = family.draw_parameters(np.random.default_rng(k), duration)
            assert family.setup(params, duration, 0.1) == drawn
            for p in family.box(duration):  # every drawn value lies in its box
                assert p.check(params[p.name], name) == params[p.name]


def test_family_box__names_kinds_and_the_issues_ranges():
    box = {p.name: p for p in FAMILIES["hard-brake"].box(20.0)}
    assert (box["lead_brake_decel"].kind, box["lead_brake_decel"].low, box["lead_brake_decel"].high) == ("float", 6.0, 9.0)
    assert (box["lead_brake_time_s"].low, box["lead_brake_time_s"].high) == (3.0, 12.0)
    assert FAMILIES["hard-brake"].box(10.0)[2].fixed  # too short for the range: the middle, not searched
    lanes = {p.name: p for p in FAMILIES["lanes"].box(20.0)}
    assert lanes["n_lanes"].choices == (2, 4) and lanes["start_lane_index"].kind == "int"
    assert FAMILIES["noisy"].box(20.0) == () and FAMILIES["faults"].box(20.0) == ()
    assert [f.name for f in default_families("sac-e2e", 20.0)] == [
        "hard-brake", "cut-out", "cut-in-left", "cut-in-right", "truck", "stalled", "dense"]


@pytest.mark.parametrize("params, message", [
    ({"lead_gap_m": 20.0, "lead_speed": 9.0, "lead_brake_time_s": 4.0}, "parameters.lead_brake_decel: missing"),
    ({"lead_gap_m": 20.0, "lead_speed": 9.0, "lead_brake_time_s": 4.0, "lead_brake_decel": 12.0},
     "parameters.lead_brake_decel: hard-brake takes a number in [6, 9], got 12.0"),
    ({"lead_gap_m": 20.0, "lead_speed": 9.0, "lead_brake_time_s": 4.0, "lead_brake_decel": 7.0, "x": 1},
     "parameters.x: not a parameter of hard-brake"),
])
def test_family_setup__bad_parameters_are_one_clear_error(params, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        FAMILIES["hard-brake"].setup(params, 20.0)


def test_objective__collisions_below_gaps_at_fault_below_not_at_fault():
    base = dict(unhandled_failures=0, collided=False, at_fault_collision=False, off_road=False, min_distance_m=2.5)
    safe = objective(base)
    off = objective({**base, "off_road": True})
    hit = objective({**base, "collided": True, "closing_speed_mps": 3.0})
    fault_slow = objective({**base, "collided": True, "at_fault_collision": True, "closing_speed_mps": 1.0})
    fault_fast = objective({**base, "collided": True, "at_fault_collision": True, "closing_speed_mps": 9.0})
    unhandled = objective({**base, "unhandled_failures": 1})
    assert safe == 2.5 > off > hit > fault_slow > fault_fast > unhandled
    assert hit == -13.0 and fault_fast == -109.0


def test_min_ttc__gap_over_closing_speed_to_the_box_ahead():
    ego = [np.array([0.0, 0.0, 0.0, 10.0])]
    traffic = [np.array([[25.0, 0.5, 0.0, 6.0], [15.0, 3.5, 0.0, 0.0], [-20.0, 0.0, 0.0, 20.0]])]
    # only the first is ahead and overlapping sideways: gap 20 m, closing 4 m/s
    assert min_ttc_s(ego, traffic, None, (5.0, 2.0)) == pytest.approx(5.0)
    assert min_ttc_s(ego, [traffic[0][1:]], None, (5.0, 2.0)) == np.inf


def _falsify(tmp_path, name, *extra, budget="8", family="hard-brake"):
    out = tmp_path / name
    rc = main(["falsify", "--agent", "mpc", "--family", family, "--budget", budget, "--seed", "0", "--duration", "10",
               "--out", str(out), *extra])
    assert rc == 0
    return out


def test_falsify__finds_the_planted_weak_planners_collision_and_its_case_replays_bit_for_bit(tmp_path, capsys):
    weak = tmp_path / "weak.yaml"
    weak.write_text(WEAK_PLANNER)
    out = _falsify(tmp_path, "weak", "--config", str(weak))
    result = json.loads((out / "falsify.json").read_text())
    fam = result["families"]["hard-brake"]
    assert fam["episodes"] == 8 and fam["at_fault_collisions"] >= 1
    worst = fam["worst"]
    assert worst["outcome"] == "at-fault collision" and worst["objective"] < -100
    assert sorted(p.name for p in (out / "cases").iterdir()) == [f"hard-brake-{k:04d}.json" for k in range(8)]
    case_file = out / worst["case"]
    case = json.loads(case_file.read_text())
    assert case["format"] == CASE_FORMAT and case["planner_overrides"] == {"stopping_rows": "terminal",
                                                                            "lead_brake_decel": 1.0}
    assert case["parameters"] == worst["parameters"] and case["planner_config"]["lead_brake_decel"] == 1.0
    capsys.readouterr()

    replayed = tmp_path / "replay"
    assert main(["evaluate", "--case", str(case_file), "--out", str(replayed)]) == 0
    assert "reproduced the case exactly" in capsys.readouterr().out
    assert json.loads((replayed / "replay.json").read_text())["reproduced"] is True
    episode = json.loads((replayed / "episode.json").read_text())
    assert episode["min_distance_m"] == case["outcome"]["min_distance_m"] and episode["at_fault_collision"]
    with np.load(out / "episodes" / f"hard-brake_{worst['trial']:04d}.npz") as a, \
            np.load(replayed / "episodes" / "episode_000.npz") as b:
        assert np.array_equal(a["ego"], b["ego"]) and np.array_equal(a["control"], b["control"])

    # the same case with the stopping constraint at every step, for a leader braking at 9 m/s^2: no collision
    fixed = replay_case(read_case(case_file), pinned=False, planner=SAFE_STOPPING)
    assert not fixed.record["collided"] and fixed.record["min_distance_m"] > 0.5


def test_falsify__same_seed_same_search(tmp_path):
    a = _falsify(tmp_path, "a", "--batch", "2", "--sampler", "tpe", budget="3", family="cut-in-left")
    b = _falsify(tmp_path, "b", "--batch", "2", "--sampler", "tpe", budget="3", family="cut-in-left")
    ja, jb = (json.loads((d / "falsify.json").read_text()) for d in (a, b))
    assert ja == jb
    ea, eb = (json.loads((d / "episodes.json").read_text()) for d in (a, b))
    assert [(r["parameters"], r["ego_sha256"]) for r in ea] == [(r["parameters"], r["ego_sha256"]) for r in eb]


@pytest.mark.slow
def test_falsify__ray_batches_give_the_serial_search(tmp_path):
    a = _falsify(tmp_path, "serial", "--batch", "2", budget="4", family="cut-in-right")
    b = _falsify(tmp_path, "ray", "--batch", "2", "--jobs", "2", budget="4", family="cut-in-right")
    assert (json.loads((a / "falsify.json").read_text()) == json.loads((b / "falsify.json").read_text()))


@pytest.mark.slow
def test_falsify__finds_the_end_to_end_baselines_collisions(tmp_path):
    out = tmp_path / "e2e"
    assert main(["falsify", "--agent", "sac-e2e", "--family", "hard-brake", "cut-in-left", "--budget", "10",
                 "--seed", "0", "--out", str(out)]) == 0
    assert json.loads((out / "falsify.json").read_text())["total"]["at_fault_collisions"] >= 1


@pytest.mark.parametrize("argv, message", [
    (["--family", "noisy"], "--family: cannot search 'noisy' for --agent mpc: it has no parameter box"),
    (["--family", "nope"], "--families: unknown family 'nope'"),
    (["--budget", "0"], "--budget: must be >= 1"),
    (["--sampler", "grid"], "--sampler: unknown sampler 'grid'; allowed: cmaes, tpe"),
    (["--duration", "5"], "--duration: must be >= 10 s"),
    (["--batch", "0"], "--batch: must be >= 1"),
])
def test_falsify_cli__bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    args = {"--agent": "mpc", "--budget": "2", "--seed": "0", "--out": str(tmp_path / "out")}
    flags = [x for k, v in args.items() if k not in argv for x in (k, v)]
    assert main(["falsify", *flags, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "out").exists()


def test_evaluate_case__contradictions_and_bad_files_are_one_line(tmp_path, capsys):
    case = tmp_path / "case.json"
    good = json.loads(CASES[0].read_text())
    case.write_text(json.dumps(good))
    other = "sac-e2e" if good["agent"] != "sac-e2e" else "mpc"
    for argv, message in [
        (["--agent", other], f"--agent: the case was driven by '{good['agent']}'"),
        (["--scenario", "cut-in"], "--scenario: a case drives dense-highway"),
        (["--seed", str(good["run_seed"] + 1)], "--seed: the case fixes it"),
        (["--episodes", "3"], "--episodes: the case fixes it"),
        (["--tendency", "0.5"], "--tendency: does not apply to --case"),
    ]:
        assert main(["evaluate", "--case", str(case), *argv, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)
    case.write_bytes(b"\x80\x04pickle")
    assert main(["evaluate", "--case", str(case), "--out", str(tmp_path / "out")]) == 2
    assert "--case: cannot read" in capsys.readouterr().err
    case.write_text(json.dumps({**good, "format": "other"}))
    assert main(["evaluate", "--case", str(case), "--out", str(tmp_path / "out")]) == 2
    assert "is not a tendency-falsify-case file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert main(["evaluate", "--agent", "mpc", "--out", str(tmp_path / "out")]) == 2
    assert "--scenario: required (or --case FILE)" in capsys.readouterr().err


def _safety_failure(record) -> bool:
    return bool(record["at_fault_collision"] or record["off_road"] or record["unhandled_failures"])


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.xfail(strict=True, reason=KNOWN_FAILURES[p.stem]))
                                  if p.stem in KNOWN_FAILURES else p for p in CASES], ids=[p.stem for p in CASES])
def test_regression_case__the_default_planner_is_not_at_fault(path):
    """Every worst case the falsifier found for the learned tendency and the MPC, replayed with today's
    default planner: no at-fault collision, no road departure, no unhandled failure."""
    case = read_case(path)
    record = replay_case(case, pinned=False).record
    assert not _safety_failure(record), (record["end_reason"], record["min_distance_m"])
