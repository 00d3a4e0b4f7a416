"""SAC training through the planner: smoke run, logs, checkpoints, save/load, interrupt/resume, CLI errors."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
from conftest import load_script
import torch
import yaml

from tendency.cli import main
from tendency.errors import ConfigError
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.policy import load_model, resolve_checkpoint
from tendency.learning.harness.sac import describe_sac, load_sac, sac_weights
from tendency.learning.train import RunSpec, resolve_run, start_run, train_seed
from training_helpers import TINY, rewrite_meta, rows

STEPS = 160


@pytest.fixture(scope="module")
def spec() -> RunSpec:
    return resolve_run(scenario="dense-highway", steps=STEPS, seeds=(0,), overrides=TINY)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, spec):
    """One uninterrupted tiny run (4 episodes of 40 steps, updates from step 40)."""
    out = tmp_path_factory.mktemp("smoke")
    start_run(out, spec)
    summary = train_seed(spec, 0, out / "seed_0", show_progress=False)
    return out, summary


def test_train__smoke_run_writes_logs_checkpoint_and_summary(smoke):
    out, summary = smoke
    seed_dir = out / "seed_0"
    assert summary["steps"] == STEPS and summary["episodes"] == 4 and summary["collisions"] == 0
    for key in ("wall_time_s", "fallbacks", "steps_to_converge", "plateau_return", "return_curve"):
        assert key in summary
    assert json.loads((seed_dir / "training_summary.json").read_text()) == summary
    logged = rows(seed_dir / "progress.csv")
    assert [int(r["time/total_timesteps"]) for r in logged] == list(range(20, STEPS + 1, 20))
    for key in ("rollout/ep_rew_mean", "train/critic_loss", "train/actor_loss", "train/ent_coef",
                "safety/collisions", "safety/fallbacks", "safety/emergency_steps", "safety/min_gap_m",
                "time/planner_ms", "time/steps_per_s"):
        assert key in logged[-1], key
    assert np.isfinite(float(logged[-1]["train/critic_loss"])) and np.isfinite(float(logged[-1]["train/actor_loss"]))
    assert list((seed_dir / "tb").glob("events.out.tfevents.*"))
    with zipfile.ZipFile(seed_dir / ckpt.FILENAME) as zf:
        assert set(zf.namelist()) == {"meta.json", "model.json", "weights.pt", "replay_buffer.npz", "replay_buffer.json",
                                      "env_state.json", "rng.json", "progress.json"}  # no pickle
    meta = ckpt.read_meta(seed_dir / ckpt.FILENAME)
    assert meta["step"] == STEPS and meta["scenario"] == "dense-highway" and len(meta["feature_names"]) == 13
    assert not list(seed_dir.glob("*.tmp"))
    assert len(rows(seed_dir / "episodes.csv")) == 4


def test_train__save_load_gives_the_same_actions(smoke):
    out, _ = smoke
    resolved = resolve_checkpoint(out)
    assert resolved.seed == 0
    model, _ = load_model(resolved, scenario="dense-highway", n_lanes=3)
    obs = np.random.default_rng(0).uniform(0, 1, size=(32, model.observation_space.shape[0])).astype(np.float32)
    a1, _ = model.predict(obs, deterministic=True)
    again, _ = load_model(resolve_checkpoint(out / "seed_0"), scenario="dense-highway", n_lanes=3)
    a2, _ = again.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    rebuilt = load_sac(describe_sac(model), sac_weights(model))  # save -> load round trip
    np.testing.assert_array_equal(rebuilt.predict(obs, deterministic=True)[0], a1)
    assert np.all(np.abs(a1) <= 1.0)


def test_train__interrupt_then_resume_matches_the_uninterrupted_run(smoke, spec, tmp_path):
    ref_dir = smoke[0] / "seed_0"
    seed_dir = tmp_path / "seed_0"
    assert train_seed(spec, 0, seed_dir, show_progress=False, stop_after=100) is None  # as if signalled at 100
    assert ckpt.read_meta(seed_dir / ckpt.FILENAME)["step"] == 100
    resumed = train_seed(spec, 0, seed_dir, show_progress=False)
    reference = json.loads((ref_dir / "training_summary.json").read_text())
    assert [p["return"] for p in resumed["return_curve"]] == [p["return"] for p in reference["return_curve"]]
    a = load_model(resolve_checkpoint(ref_dir), scenario="dense-highway", n_lanes=3)[0].policy.state_dict()
    b = load_model(resolve_checkpoint(seed_dir), scenario="dense-highway", n_lanes=3)[0].policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    steps = [int(r["time/total_timesteps"]) for r in rows(seed_dir / "progress.csv")]
    assert steps == list(range(20, STEPS + 1, 20))  # no duplicated rows after the resume


def test_checkpoint__write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / ckpt.FILENAME
    kw = dict(meta={"scenario": "x"}, model=ckpt.SavedModel({}, b"m"), replay_buffer=({}, {}), env_state=b"e",
              rng={}, progress={})
    ckpt.write_checkpoint(path, **kw)
    before = path.read_bytes()

    def crash(*_a, **_k):
        raise OSError("disk full")

    monkeypatch.setattr(ckpt.os, "replace", crash)
    with pytest.raises(OSError):
        ckpt.write_checkpoint(path, **{**kw, "model": ckpt.SavedModel({}, b"other")})
    assert path.read_bytes() == before  # the old checkpoint is untouched
    assert ckpt.read_meta(path)["scenario"] == "x"


# --- CLI --------------------------------------------------------------------------------------------
def _eval_args(checkpoint, out, scenario="dense-highway"):
    return ["evaluate", "--agent", "tendency", "--checkpoint", str(checkpoint), "--scenario", scenario,
            "--episodes", "1", "--duration", "1", "--seed", "0", "--out", str(out)]


def test_cli_evaluate__learned_tendency_records_its_checkpoint(smoke, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(_eval_args(smoke[0], out)) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["checkpoint"]["seed"] == 0 and m["tendency"] == "learned" and m["collisions"] == 0
    assert yaml.safe_load((out / "config.yaml").read_text())["checkpoint"]["trained_steps"] == STEPS
    assert np.isfinite(np.load(out / "episodes" / "episode_000.npz")["tendency"]).all()
    analyse = load_script("scripts/tendency_vs_open_lane.py").main

    capsys.readouterr()
    assert analyse([str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 10


def test_cli_evaluate__online_keeps_training(smoke, tmp_path):
    out = tmp_path / "online"
    assert main([*_eval_args(smoke[0] / "seed_0", out), "--online"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["checkpoint"]["online"] and m["checkpoint"]["online_updates"] == 9  # 10 steps, first has no predecessor
    # deployed, it drives with the network's mean tendency (as frozen) and learns at a tenth of training's rate
    assert m["checkpoint"]["online_actions"] == "mean" and m["checkpoint"]["online_learning_rate"] == 1e-4
    frozen = tmp_path / "frozen"
    assert main(_eval_args(smoke[0] / "seed_0", frozen)) == 0
    online_eps, frozen_eps = (np.load(d / "episodes" / "episode_000.npz")["tendency"] for d in (out, frozen))
    assert online_eps[0] == frozen_eps[0]  # before its first update the online network is the frozen one


@pytest.mark.parametrize("case,needle", [
    ("missing", "does not exist"),
    ("empty_dir", "no checkpoint.zip"),
    ("truncated", "truncated or corrupt"),
    ("features", "trained on features"),
    ("scenario", "trained on scenario 'dense-highway', not 'cut-in'"),
])
def test_cli_evaluate__bad_checkpoint_is_one_line_exit_2(smoke, tmp_path, capsys, case, needle):
    good = smoke[0] / "seed_0" / ckpt.FILENAME
    target, scenario = tmp_path / "ckpt", "dense-highway"
    target.mkdir()
    if case == "missing":
        target = tmp_path / "nothing_here"
    elif case == "truncated":
        data = good.read_bytes()
        (target / ckpt.FILENAME).write_bytes(data[: len(data) // 2])
    elif case == "features":
        rewrite_meta(good, target / ckpt.FILENAME, feature_names=["D_0", "L_0", "D_1", "L_1", "D_2", "L_2", "ego_speed"])
    elif case == "scenario":
        shutil.copy(good, target / ckpt.FILENAME)
        scenario = "cut-in"
    out = tmp_path / "out"
    assert main(_eval_args(target, out, scenario)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


@pytest.mark.parametrize("args,text,needle", [
    (["--scenario", "dense-highway"], None, "--out: required"),
    (["--scenario", "nowhere"], None, "allowed: commonroad, commonroad-interactive, curved-highway, "
                                     "cut-in, dense-highway, highway-env:highway-fast-v0, "
                                     "highway-env:highway-v0, highway-env:merge-v0, lane-drop, "
                                     "on-ramp, static-obstacles"),
    (["--scenario", "dense-highway", "--steps", "0"], None, "--steps"),
    (["--scenario", "dense-highway", "--seeds", "1", "1"], None, "repeated seed"),
    (["--scenario", "dense-highway"], "sac:\n  gama: 0.9\n", "'sac.gama'"),
    (["--scenario", "dense-highway"], "sac:\n  learning_starts: -1\n", "'sac.learning_starts'"),
    (["--scenario", "dense-highway"], "reward: [1, 2]\n", "section 'reward' must be a mapping"),
    (["--scenario", "dense-highway"], "sac: {gamma: 0.9\n", "not valid YAML"),
])
def test_cli_train__bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, text, needle):
    out = tmp_path / "run"
    argv = ["train", *args]
    if text is not None:
        (tmp_path / "c.yaml").write_text(text)
        argv += ["--config", str(tmp_path / "c.yaml")]
    if needle != "--out: required":
        argv += ["--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


def test_cli_train__resume_refuses_non_runs_and_broken_checkpoints(smoke, tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "no config.yaml" in capsys.readouterr().err
    run = tmp_path / "run"
    shutil.copytree(smoke[0], run)
    data = (run / "seed_0" / ckpt.FILENAME).read_bytes()
    (run / "seed_0" / ckpt.FILENAME).write_bytes(data[:1000])
    assert main(["train", "--resume", str(run)]) == 2
    assert "truncated or corrupt" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--steps", "5"]) == 2
    assert "drop --steps" in capsys.readouterr().err


def test_cli_train__resume_of_a_finished_run_changes_nothing(smoke, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(smoke[0], run)
    before = (run / "seed_0" / ckpt.FILENAME).read_bytes()
    assert main(["train", "--resume", str(run)]) == 0
    assert (run / "seed_0" / ckpt.FILENAME).read_bytes() == before
    assert (run / "learning_curve.png").exists() and (run / "learning_curve.csv").exists()


@pytest.mark.slow
def test_cli_train__sigterm_checkpoints_and_resume_finishes(tmp_path):
    """A real signal to the real command: checkpoint on SIGTERM, exit 130, --resume completes the run."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({**TINY, "training": {**TINY["training"], "checkpoint_every": 1000}}))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "tendency.cli", "train", "--scenario", "dense-highway", "--steps", "400",
           "--config", str(cfg), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.time() + 120
    while not (out / "seed_0" / "progress.csv").exists() and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    step = ckpt.read_meta(out / "seed_0" / ckpt.FILENAME)["step"]
    assert 0 < step < 400
    done = subprocess.run([sys.executable, "-m", "tendency.cli", "train", "--resume", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "seed_0" / "training_summary.json").read_text())["steps"] == 400


def test_resolve_checkpoint__picks_best_plateau_seed(tmp_path, smoke):
    for seed, plateau in ((0, 10.0), (1, 30.0), (2, 20.0)):
        d = tmp_path / f"seed_{seed}"
        d.mkdir()
        rewrite_meta(smoke[0] / "seed_0" / ckpt.FILENAME, d / ckpt.FILENAME, seed=seed)
        (d / "training_summary.json").write_text(json.dumps({"plateau_return": plateau}))
    chosen = resolve_checkpoint(tmp_path)
    assert chosen.seed == 1 and "best plateau" in chosen.selection
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no checkpoint.zip"):
        resolve_checkpoint(tmp_path / "empty")


@pytest.mark.slow
def test_train__seeds_as_ray_tasks_match_the_serial_run_and_stop_on_sigterm(tmp_path):
    """Two seeds as Ray tasks train exactly what the serial run trains; SIGTERM stops both through the stop file."""
    from tendency.learning.parallel import STOP_FILE
    from tendency.learning.train import run_seeds

    two = resolve_run(scenario="dense-highway", steps=80, seeds=(0, 1), overrides=TINY)
    summaries = {}
    for name, jobs in (("serial", 1), ("ray", 2)):
        start_run(tmp_path / name, two)
        summaries[name] = run_seeds(tmp_path / name, two, jobs=jobs, show_progress=False)["summaries"]
    for seed in (0, 1):
        a, b = (summaries[name][seed] for name in ("serial", "ray"))
        assert a["return_curve"] == b["return_curve"] and a["episodes"] == b["episodes"]
        assert rows(tmp_path / "serial" / f"seed_{seed}" / "episodes.csv") == \
            rows(tmp_path / "ray" / f"seed_{seed}" / "episodes.csv")
    assert not (tmp_path / "ray" / STOP_FILE).exists()

    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({**TINY, "training": {**TINY["training"], "checkpoint_every": 1000}}))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tendency.cli", "train", "--scenario", "dense-highway", "--steps",
                             "2000", "--seeds", "0", "1", "--jobs", "2", "--config", str(cfg), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while not all((out / f"seed_{s}" / "progress.csv").exists() for s in (0, 1)) and time.time() < deadline:
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 130, err
    assert all(0 < ckpt.read_meta(out / f"seed_{s}" / ckpt.FILENAME)["step"] < 2000 for s in (0, 1))
