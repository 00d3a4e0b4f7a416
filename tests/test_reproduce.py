"""``tendency reproduce`` on a tiny budget: the plan, the outputs (figures, videos, report), resume after an
interrupt, refusal of a foreign directory, ``tendency plot`` on a reproduction directory, ``--retrain``."""
from __future__ import annotations

import json
import pathlib

import pytest
import yaml

from tendency import models
from tendency.cli import main
from tendency.errors import ConfigError
from tendency.learning.learners import END_TO_END, TENDENCY
from tendency.learning.train import resolve_run, start_run, train_seed
from tendency.reproduce import Preset, Request, build_plan, reproduce
from tendency.reproduce.figures import CAPTIONS
from tendency.reproduce.plan import MAIN_AGENTS, Plan
from tendency.reproduce.runner import StopForTest
from tendency.reproduce.workdir import PLAN_FILE, is_finished

SCENARIO = "dense-highway"
TRAIN = {"training": {"episode_duration_s": 3.0, "checkpoint_every": 30, "log_every": 15},
         "sac": {"learning_starts": 30, "batch_size": 16, "buffer_size": 500}}
TINY = Preset("test", episodes=1, duration_s=3.0, scenario_episodes=1, scenario_duration_s=3.0,
              density_counts=(8, 16), density_episodes=1, density_duration_s=3.0,
              tendency_steps=60, tendency_seeds=1, e2e_steps=60, e2e_seeds=1,
              training={TENDENCY: TRAIN, END_TO_END: TRAIN}, video_s=1.0, video_fps=5)
REQUEST = Request(preset="test")


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """Tiny tendency and sac-e2e models exported under their SHIPPED names; ``models_dir`` points at them."""
    root = tmp_path_factory.mktemp("models")
    for agent in (TENDENCY, END_TO_END):
        spec = resolve_run(scenario=SCENARIO, steps=60, seeds=(0,), overrides=TRAIN, agent=agent)
        run = tmp_path_factory.mktemp(f"train-{agent}")
        start_run(run, spec)
        train_seed(spec, 0, run / "seed_0", show_progress=False)
        assert main(["export-model", str(run), "--out", str(root / models.SHIPPED[(agent, SCENARIO, "paper")])]) == 0
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(models, "models_dir", lambda: root)
        yield root


@pytest.fixture(scope="module")
def finished(shipped, tmp_path_factory):
    """An uninterrupted tiny reproduction: its directory."""
    out = tmp_path_factory.mktemp("repro") / "r"
    reproduce(REQUEST, out, preset=TINY, show_progress=False)
    return out


def _numbers(comparison: dict) -> dict:
    """comparison.json without what depends on the machine's speed (solve times)."""
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k != "planner_ms"}
        if isinstance(v, list):
            return [strip(x) for x in v]
        return v
    return strip(comparison)


def _snapshot(root: pathlib.Path) -> dict:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*")}


# --- the plan ---------------------------------------------------------------------------------------
def test_plan__same_seeds_for_every_agent_and_density_reuses_the_main_runs(shipped):
    plan = build_plan(REQUEST, TINY)
    main_jobs = plan.group("main")
    assert list(main_jobs) == list(MAIN_AGENTS)
    assert {(j.seed, j.episodes, j.duration_s) for j in main_jobs.values()} == {(0, 1, 3.0)}
    assert plan.density[16] == {a: f"main-{a}" for a in ("mpc", "greedy", "learned")}  # the paper variant's count
    assert plan.job(plan.density[8]["learned"]).n_traffic == 8
    assert not any(j.kind == "train" for j in plan.jobs)
    assert {m["source"] for m in plan.models.values()} == {"shipped"}
    assert Plan.from_identity(yaml.safe_load(yaml.safe_dump(plan.identity()))) == plan
    retrain = build_plan(Request(preset="test", retrain=True), TINY)
    assert [j.name for j in retrain.jobs[:2]] == ["train-tendency-dense-highway-paper",
                                                    "train-sac-e2e-dense-highway-paper"]


def test_plan__missing_shipped_model_names_retrain(monkeypatch, tmp_path):
    monkeypatch.setattr(models, "models_dir", lambda: tmp_path)
    with pytest.raises(ConfigError, match="--retrain"):
        build_plan(REQUEST, TINY)


# --- outputs ----------------------------------------------------------------------------------------
def test_reproduce__writes_every_figure_video_and_a_self_contained_report(finished):
    for name in CAPTIONS:
        for ext in ("png", "svg"):
            assert (finished / "figures" / f"{name}.{ext}").stat().st_size > 1000, name
    for agent in MAIN_AGENTS:
        assert (finished / "videos" / f"{agent}.gif").stat().st_size > 1000, agent
    comparison = json.loads((finished / "comparison.json").read_text())
    assert set(comparison["agents"]) == set(MAIN_AGENTS)
    assert comparison["agents"]["learned"]["vs_mpc"]["episodes"] == 1
    assert comparison["training"][TENDENCY]["seeds"][0]["steps"] == 60
    assert set(comparison["density"]) == {"8", "16"}
    md = (finished / "comparison.md").read_text()
    page = (finished / "report.html").read_text()
    for text in (md, page):
        for number in ("paper (CARLA)", "26.7 %", "11.85 ± 0.65", "73.3 %", "3.33 %", "8.93 ± 1.74", "96.67 %",
                       "11.20 ± 0.82", "learned tendency (SAC + NMPC)", "SAC end-to-end"):
            assert number in text, number
    assert page.count("src='data:image/png;base64,") == len(CAPTIONS)
    assert page.count("src='data:image/gif;base64,") == len(MAIN_AGENTS)
    assert "src='http" not in page and "<script" not in page  # nothing to fetch
    assert "tendency reproduce --preset test" in page and "git" in page and "stable-baselines3" in page


def test_reproduce__resume_after_an_interrupt_gives_the_uninterrupted_numbers(finished, tmp_path):
    out = tmp_path / "r"
    with pytest.raises(StopForTest):
        reproduce(REQUEST, out, preset=TINY, show_progress=False, stop_after_jobs=3)
    plan = build_plan(REQUEST, TINY)
    assert [is_finished(out, j) for j in plan.jobs[:4]] == [True, True, True, False]
    half = out / "jobs" / plan.jobs[3].name
    assert (half / "episodes" / "episode_000.npz").is_file()  # half-written: episodes, no metrics.json
    kept = (out / "jobs" / plan.jobs[0].name / "metrics.json").stat().st_mtime_ns
    reproduce(REQUEST, out, preset=TINY, show_progress=False)
    assert (out / "jobs" / plan.jobs[0].name / "metrics.json").stat().st_mtime_ns == kept  # not redone
    assert _numbers(json.loads((out / "comparison.json").read_text())) == \
        _numbers(json.loads((finished / "comparison.json").read_text()))


def test_reproduce__on_ray_gives_the_serial_numbers(finished, tmp_path):
    out = tmp_path / "r"
    reproduce(REQUEST, out, preset=TINY, show_progress=False, jobs=2)
    assert _numbers(json.loads((out / "comparison.json").read_text())) == \
        _numbers(json.loads((finished / "comparison.json").read_text()))


# --- refusals ---------------------------------------------------------------------------------------
def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_cli_reproduce__refuses_another_reproduction_and_unrelated_files(finished, tmp_path, capsys):
    before = _snapshot(finished)
    assert main(["reproduce", "--preset", "quick", "--out", str(finished)]) == 2
    assert "holds another reproduction" in _one_line_error(capsys)
    assert _snapshot(finished) == before
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert main(["reproduce", "--out", str(foreign)]) == 2
    assert "not a reproduction directory" in _one_line_error(capsys)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def test_reproduce__refuses_unrelated_files_in_a_reproduction_directory(finished, tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / PLAN_FILE).write_text((finished / PLAN_FILE).read_text())
    (out / "stray.csv").write_text("x")
    with pytest.raises(ConfigError, match="stray.csv"):
        reproduce(REQUEST, out, preset=TINY, show_progress=False)
    assert sorted(p.name for p in out.iterdir()) == [PLAN_FILE, "stray.csv"]


# --- tendency plot ----------------------------------------------------------------------------------
def test_cli_plot__redraws_a_reproduction_directory(finished, capsys):
    for p in (finished / "figures").iterdir():
        p.unlink()
    (finished / "report.html").unlink()
    assert main(["plot", str(finished)]) == 0
    assert f"{len(CAPTIONS)} figures" in capsys.readouterr().out
    assert all((finished / "figures" / f"{n}.svg").is_file() for n in CAPTIONS)
    assert (finished / "report.html").stat().st_size > 10_000
    assert main(["plot", str(finished), "--episode", "0"]) == 2
    _one_line_error(capsys)


# --- --retrain --------------------------------------------------------------------------------------
def test_reproduce__retrain_evaluates_the_models_it_trained(shipped, tmp_path):
    out = tmp_path / "r"
    done = reproduce(Request(preset="test", retrain=True), out, preset=TINY, show_progress=False)
    training = done["comparison"]["training"]
    assert training[TENDENCY]["source"].startswith("trained here") and training[END_TO_END]["seeds"][0]["steps"] == 60
    cfg = yaml.safe_load((out / "jobs" / "main-learned" / "config.yaml").read_text())
    assert "train-tendency-dense-highway-paper" in cfg["checkpoint"]["path"]
