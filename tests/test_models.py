"""Trained policies beyond training: the sac-e2e learner's resume, evaluating sac-e2e checkpoints, policy
exports (``tendency export-model``), the shipped models and the defaults that use them."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch
import yaml

import tendency
from tendency import models
from tendency.cli import main
from tendency.e2e import observation_names
from tendency.evaluation.agents import AgentFlags, evaluation_agent
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.learners import END_TO_END, TENDENCY
from tendency.learning.policy import load_policy, resolve_checkpoint
from tendency.learning.train import resolve_run, start_run, train_seed
from tendency.scenarios import make_scenario
from training_helpers import TINY, rows

SCENARIO = "dense-highway"  # its default variant is "paper"
E2E_STEPS = 300  # 7.5 episodes of 40 steps
E2E_TINY = {**TINY, "training": {**TINY["training"], "checkpoint_every": 60, "log_every": 30}}
TENDENCY_STEPS = 80  # 2 episodes; updates from step 40


def _train(tmp_path_factory, name: str, agent: str, steps: int, overrides: dict):
    spec = resolve_run(scenario=SCENARIO, steps=steps, seeds=(0,), overrides=overrides, agent=agent)
    out = tmp_path_factory.mktemp(name)
    start_run(out, spec)
    train_seed(spec, 0, out / "seed_0", show_progress=False)
    return spec, out


@pytest.fixture(scope="module")
def e2e_run(tmp_path_factory):
    """An uninterrupted tiny sac-e2e run: (spec, run directory)."""
    return _train(tmp_path_factory, "e2e", END_TO_END, E2E_STEPS, E2E_TINY)


@pytest.fixture(scope="module")
def tendency_run(tmp_path_factory):
    return _train(tmp_path_factory, "tendency", TENDENCY, TENDENCY_STEPS, TINY)


@pytest.fixture(scope="module")
def exports(tmp_path_factory, e2e_run, tendency_run):
    """Both runs exported, under the names SHIPPED gives their scenario and variant: agent -> model dir."""
    root = tmp_path_factory.mktemp("models")
    out = {}
    for agent, (_, run) in ((END_TO_END, e2e_run), (TENDENCY, tendency_run)):
        out[agent] = root / models.SHIPPED[(agent, SCENARIO, "paper")]
        assert main(["export-model", str(run), "--out", str(out[agent])]) == 0
    return out


def _load(resolved, agent, n_lanes=3):
    names = tuple(observation_names(n_lanes)) if agent == END_TO_END else tuple(resolved.meta["feature_names"])
    return load_policy(resolved, agent=agent, scenario=SCENARIO, n_lanes=n_lanes, observation_names=names)


def _eval_args(agent, out, *extra, scenario=SCENARIO):
    return ["evaluate", "--agent", agent, "--scenario", scenario, "--episodes", "1", "--duration", "1",
            "--seed", "0", "--out", str(out), *extra]


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


# --- the sac-e2e learner --------------------------------------------------------------------------
def test_e2e_train__interrupt_then_resume_matches_the_uninterrupted_run(e2e_run, tmp_path):
    spec, ref = e2e_run
    seed_dir = tmp_path / "seed_0"
    assert train_seed(spec, 0, seed_dir, show_progress=False, stop_after=150) is None  # as if signalled at 150
    assert ckpt.read_meta(seed_dir / ckpt.FILENAME)["step"] == 150
    resumed = train_seed(spec, 0, seed_dir, show_progress=False)
    reference = json.loads((ref / "seed_0" / "training_summary.json").read_text())
    assert resumed["steps"] == E2E_STEPS and "off_road" in resumed
    assert [p["return"] for p in resumed["return_curve"]] == [p["return"] for p in reference["return_curve"]]
    a = _load(resolve_checkpoint(ref), END_TO_END).policy.state_dict()
    b = _load(resolve_checkpoint(seed_dir), END_TO_END).policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    steps = [int(r["time/total_timesteps"]) for r in rows(seed_dir / "progress.csv")]
    assert steps == list(range(30, E2E_STEPS + 1, 30))  # no duplicated rows after the resume


def test_cli_evaluate__sac_e2e_checkpoint_writes_metrics_with_finite_speeds(e2e_run, tmp_path):
    out = tmp_path / "eval"
    assert main([*_eval_args(END_TO_END, out, "--checkpoint", str(e2e_run[1])), "--episodes", "2"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["agent"] == END_TO_END and m["episodes"] == 2
    assert np.isfinite(m["mean_speed_mps"]) and np.isfinite(m["speed_std_mps"]) and m["mean_speed_mps"] > 0
    assert 0 <= m["collision_rate"] <= 1 and 0 <= m["completion_rate"] <= 1
    rec = m["checkpoint"]
    assert rec["agent"] == END_TO_END and rec["kind"] == "training checkpoint" and rec["trained_steps"] == E2E_STEPS
    assert yaml.safe_load((out / "config.yaml").read_text())["checkpoint"]["seed"] == 0
    assert len(list((out / "episodes").glob("episode_*.npz"))) == 2


@pytest.mark.parametrize("flag", ["--tendency=0.5", "--online"])
def test_cli_evaluate__sac_e2e_refuses_tendency_flags(e2e_run, tmp_path, capsys, flag):
    out = tmp_path / "eval"
    assert main([*_eval_args(END_TO_END, out, "--checkpoint", str(e2e_run[1])), flag]) == 2
    assert "only applies to --agent tendency" in _one_line_error(capsys)
    assert not out.exists()


# --- export-model ---------------------------------------------------------------------------------
@pytest.mark.parametrize("agent", [END_TO_END, TENDENCY])
def test_export_model__round_trip_gives_the_checkpoints_actions(e2e_run, tendency_run, exports, agent):
    run = (e2e_run if agent == END_TO_END else tendency_run)[1]
    model_dir = exports[agent]
    assert sorted(p.name for p in model_dir.iterdir()) == [ckpt.POLICY_FILENAME, "training_summary.json"]
    with zipfile.ZipFile(model_dir / ckpt.POLICY_FILENAME) as zf:
        assert sorted(zf.namelist()) == ["meta.json", "model.json", "weights.pt"]  # no replay buffer, env state, pickle
    assert ((model_dir / "training_summary.json").read_bytes()
            == (run / "seed_0" / "training_summary.json").read_bytes())
    source, exported = resolve_checkpoint(run), resolve_checkpoint(model_dir)
    assert exported.is_export and not source.is_export and exported.seed == 0
    assert set(exported.meta) - set(source.meta) == {"exported_from"}
    assert {k: v for k, v in exported.meta.items() if k not in ("format", "exported_from")} == \
           {k: v for k, v in source.meta.items() if k != "format"}
    assert resolve_checkpoint(model_dir / ckpt.POLICY_FILENAME).meta == exported.meta  # the file itself too
    a, b = _load(source, agent), _load(exported, agent)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, a.observation_space.shape[0])).astype(np.float32)
    np.testing.assert_array_equal(a.predict(obs, deterministic=True)[0], b.predict(obs, deterministic=True)[0])


def test_cli_evaluate__from_an_export_records_it(exports, tmp_path):
    out = tmp_path / "eval"
    assert main(_eval_args(END_TO_END, out, "--checkpoint", str(exports[END_TO_END]))) == 0
    rec = json.loads((out / "metrics.json").read_text())["checkpoint"]
    assert rec["kind"] == "policy export" and rec["path"].endswith(ckpt.POLICY_FILENAME)


def test_cli_evaluate__online_from_an_export_starts_with_an_empty_buffer(exports, tmp_path):
    out = tmp_path / "online"
    assert main([*_eval_args(TENDENCY, out, "--checkpoint", str(exports[TENDENCY]), "--online"),
                 "--duration", "5"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    rec, steps = m["checkpoint"], m["steps"]
    assert m["tendency"] == "learned (online)" and rec["online_initial_buffer"] == 0
    assert rec["online_transitions"] == steps - 1  # the first step has no predecessor
    first_update_at = max(TINY["sac"]["learning_starts"], TINY["sac"]["batch_size"])  # transitions in the buffer
    assert rec["online_updates"] == rec["online_transitions"] - first_update_at + 1 > 0


@pytest.mark.parametrize("case,needle", [
    ("not_a_run", "RUN_DIR: no checkpoint.zip or policy.zip"),
    ("missing", "RUN_DIR: '"),
    ("out_not_empty", "already exists and is not empty"),
    ("unfinished_seed", "RUN_DIR: no training_summary.json"),
])
def test_cli_export_model__bad_input_is_one_line_exit_2(tendency_run, tmp_path, capsys, case, needle):
    source, out = tendency_run[1], tmp_path / "model"
    if case == "not_a_run":
        source = tmp_path
    elif case == "missing":
        source = tmp_path / "nowhere"
    elif case == "out_not_empty":
        out.mkdir()
        (out / "x").write_text("x")
    else:
        source = tmp_path / "seed_0"
        source.mkdir()
        (source / ckpt.FILENAME).write_bytes((tendency_run[1] / "seed_0" / ckpt.FILENAME).read_bytes())
    assert main(["export-model", str(source), "--out", str(out)]) == 2
    err = _one_line_error(capsys)
    assert needle in err and "--checkpoint" not in err  # export-model has no such flag
    assert case == "out_not_empty" or not out.exists()


def test_cli_evaluate__a_model_on_another_variant_drives_with_a_note(exports, tmp_path, capsys):
    out = tmp_path / "eval"
    model = exports[TENDENCY]
    assert main(_eval_args(TENDENCY, out, "--checkpoint", str(model), "--variant", "congested")) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err == [f"tendency: note: model '{model / ckpt.POLICY_FILENAME}' was trained on {SCENARIO}/paper; "
                   f"driving {SCENARIO}/congested"], err
    assert json.loads((out / "metrics.json").read_text())["model_trained_on"] == f"{SCENARIO}/paper"
    assert yaml.safe_load((out / "config.yaml").read_text())["model_trained_on"] == f"{SCENARIO}/paper"


# --- models that do not fit -----------------------------------------------------------------------
@pytest.mark.parametrize("agent,model,config,needle", [
    (END_TO_END, TENDENCY, None, "trained by agent 'tendency', not 'sac-e2e'"),
    (TENDENCY, END_TO_END, None, "trained by agent 'sac-e2e', not 'tendency'"),
    (END_TO_END, END_TO_END, "scenario:\n  n_lanes: 4\n", "trained on 3 lanes; this scenario has 4"),
])
def test_cli_evaluate__a_model_that_does_not_fit_is_refused(exports, tmp_path, capsys, agent, model, config, needle):
    extra = ["--checkpoint", str(exports[model])]
    if config is not None:
        (tmp_path / "c.yaml").write_text(config)
        extra += ["--config", str(tmp_path / "c.yaml")]
    out = tmp_path / "eval"
    assert main(_eval_args(agent, out, *extra)) == 2
    assert needle in _one_line_error(capsys)
    assert not out.exists()


# --- defaults: the shipped models -----------------------------------------------------------------
@pytest.fixture
def shipped(monkeypatch, exports):
    """models/ with the two tiny exports under their SHIPPED names (the congested tendency model missing)."""
    root = exports[TENDENCY].parent
    monkeypatch.setattr(models, "models_dir", lambda: root)
    return root


@pytest.mark.parametrize("agent,tendency", [(END_TO_END, None), (TENDENCY, "learned")])
def test_cli_evaluate__without_checkpoint_uses_the_shipped_model(shipped, tmp_path, capsys, agent, tendency):
    out = tmp_path / "eval"
    assert main(_eval_args(agent, out)) == 0
    assert "note" not in capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert "model_trained_on" not in m  # trained on the traffic it drives
    name = models.SHIPPED[(agent, SCENARIO, "paper")]
    assert m["tendency"] == tendency and m["checkpoint"]["selection"].startswith(f"shipped model '{name}'")
    assert m["checkpoint"]["path"] == str(shipped / name / ckpt.POLICY_FILENAME)


def test_cli_evaluate__tendency_without_a_shipped_model_drives_constant_zero_with_a_note(shipped, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(_eval_args(TENDENCY, out, scenario="cut-in")) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "note: --agent tendency: no shipped model for cut-in" in err[0], err
    m = json.loads((out / "metrics.json").read_text())
    assert m["tendency"] == 0.0 and "checkpoint" not in m


@pytest.mark.parametrize("args,needle", [
    (["--agent", END_TO_END, "--scenario", "cut-in"], "--agent sac-e2e: no shipped model for cut-in"),
    (["--agent", TENDENCY, "--scenario", "cut-in", "--online"], "--online: no shipped model for cut-in"),
    (["--agent", TENDENCY, "--scenario", SCENARIO, "--variant", "congested"],
     "shipped model 'tendency-dense-highway-congested' (the default of --agent tendency on dense-highway, "
     "variant congested) is missing"),
])
def test_cli_evaluate__no_usable_shipped_model_is_one_line_exit_2(shipped, tmp_path, capsys, args, needle):
    out = tmp_path / "eval"
    assert main(["evaluate", *args, "--episodes", "1", "--seed", "0", "--out", str(out)]) == 2
    assert needle in _one_line_error(capsys)
    assert not out.exists()


def test_cli_evaluate__shipped_model_of_the_wrong_agent_is_refused(shipped, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(models.SHIPPED, (TENDENCY, SCENARIO, "paper"), models.SHIPPED[(END_TO_END, SCENARIO, "paper")])
    out = tmp_path / "eval"
    assert main(_eval_args(TENDENCY, out)) == 2
    assert "trained by agent 'sac-e2e', not 'tendency'" in _one_line_error(capsys)
    assert not out.exists()


def test_models_dir__outside_the_source_repository_is_one_line_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(tendency, "__file__", str(tmp_path / "site-packages" / "tendency" / "__init__.py"))
    assert main(_eval_args(END_TO_END, tmp_path / "eval")) == 2
    err = _one_line_error(capsys)
    assert "not in its source repository" in err and "pass --checkpoint" in err


def test_shipped_models__load_and_give_finite_actions():
    """Every entry of SHIPPED has its model in the repository's models/, trained for that entry, and drives
    with finite actions (fails until the models are committed)."""
    root = models.models_dir()
    missing = [name for name in models.SHIPPED.values() if not (root / name / ckpt.POLICY_FILENAME).is_file()]
    assert not missing, f"SHIPPED names models that are not in {root}: {missing}"
    for (agent, scenario, variant), name in models.SHIPPED.items():
        setup = evaluation_agent(AgentFlags(agent=agent), scenario=scenario, variant=variant)
        meta = setup.learned.resolved.meta
        assert (meta["agent"], meta["scenario"], meta["variant"]) == (agent, scenario, variant), name
        env = make_scenario(scenario, variant, config=setup.scenario_config)
        env.reset(seed=0)
        setup.agent.reset()
        decision = setup.agent.act(env.unwrapped.scene)
        assert np.all(np.isfinite(decision.control)), name
        if agent == END_TO_END:
            assert np.all(np.isfinite(decision.plant_input)), name
        else:
            assert np.isfinite(decision.tendency) and -1 <= decision.tendency <= 1, name


@pytest.mark.parametrize("scenario", ["commonroad", "commonroad-interactive", "highway-env:highway-v0"])
def test_shipped_model__recorded_and_foreign_roads_borrow_the_paper_traffic_model(shipped, scenario):
    """Where no model is trained for a scenario (recorded US-101 roads, SUMO's interactive traffic on them,
    highway-env's own env) the tendency drives with the paper traffic's model, not a constant tendency."""
    assert models.shipped_model(TENDENCY, scenario, "default") == shipped / models.SHIPPED[(TENDENCY, SCENARIO, "paper")]
    assert models.shipped_model(END_TO_END, scenario, "default") is None
