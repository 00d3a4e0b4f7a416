"""`tendency evolve`: frozen and evolving arms on the same episodes, the report, the evolved model, resume,
determinism and bad input. Tiny runs: 3 episodes of 3 s from the shipped paper model with updates from 16
transitions on (batch 16), so the evolving arm takes gradient steps from its first episode on."""
from __future__ import annotations

import json
import shutil
import zipfile

import numpy as np
import pytest
import torch

from tendency.cli import main
from tendency.episodes import EpisodeLog
from tendency.learning.harness import checkpoint as ckpt
from tendency.evaluation.evolve import CHECKPOINT, EVOLVING, FROZEN, EvolveSpec, prepare, run
from tendency.learning.policy import resolve_checkpoint
from tendency.learning.harness.sac import read_weights
from tendency.models import models_dir

EPISODES, SEED, DURATION = 3, 1, 3.0


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """The shipped paper model with a small buffer, batch and learning start (a policy export: empty buffer)."""
    out = tmp_path_factory.mktemp("tiny") / "model"
    out.mkdir()
    with zipfile.ZipFile(models_dir() / "tendency-dense-highway-paper" / ckpt.POLICY_FILENAME) as zin, \
            zipfile.ZipFile(out / ckpt.POLICY_FILENAME, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "model.json":
                desc = json.loads(data)
                desc["hyper_parameters"].update(learning_starts=16, batch_size=16, buffer_size=2000)
                data = json.dumps(desc).encode()
            zout.writestr(name, data)
    return out


def _args(model, out, *extra):
    return ["evolve", "--from", str(model), "--scenario", "dense-highway", "--variant", "paper",
            "--episodes", str(EPISODES), "--seed", str(SEED), "--duration", str(DURATION), "--out", str(out), *extra]


def _report(out) -> dict:
    report = json.loads((out / "evolve.json").read_text())
    report.pop("wall_time_s")
    return report


def _tensors(model_dir) -> dict[str, torch.Tensor]:
    with zipfile.ZipFile(model_dir / ckpt.POLICY_FILENAME) as zf:
        return read_weights(zf.read("weights.pt"), "test")["policy"]


@pytest.fixture(scope="module")
def base(tiny_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("evolve") / "run"
    assert main(_args(tiny_model, out)) == 0
    return out


def test_evolve__both_arms_the_report_and_the_evolved_model(base, tiny_model, tmp_path):
    r = _report(base)
    assert [row["episode"] for row in r["episodes"]] == list(range(EPISODES))
    for row in r["episodes"]:
        assert row["difference_mps"] == pytest.approx(row["evolving_mps"] - row["frozen_mps"])
    diff = np.array([row["difference_mps"] for row in r["episodes"]])
    last = r["last_episodes"]
    assert last["episodes"] == EPISODES and last["mean_mps"] == pytest.approx(diff.mean())
    assert last["se_mps"] == pytest.approx(diff.std(ddof=1) / np.sqrt(EPISODES))
    assert last["above_2se"] == bool(last["mean_mps"] > 2 * last["se_mps"])
    assert r["frozen"]["collisions"] == r["evolving"]["collisions"] == 0
    learner = r["learner"]
    assert learner["initial_buffer"] == 0 and learner["transitions"] == EPISODES * (int(DURATION * 10) - 1)
    assert learner["updates"] == learner["transitions"] - 16 + 1  # one gradient step per transition from 16 on
    assert [row["updates_after"] for row in r["episodes"]][-1] == learner["updates"]
    for name in ("evolve.md", "evolve.png", "evolve.svg", CHECKPOINT):
        assert (base / name).is_file()
    # the arms are ordinary evaluation runs, paired by `tendency compare`
    for arm in (FROZEN, EVOLVING):
        assert json.loads((base / arm / "metrics.json").read_text())["episodes"] == EPISODES
    assert main(["compare", str(base / EVOLVING), "--baseline", str(base / FROZEN), "--json"]) == 0
    # the frozen arm is exactly `tendency evaluate --agent tendency --checkpoint MODEL`
    plain = tmp_path / "plain"
    assert main(["evaluate", "--agent", "tendency", "--checkpoint", str(tiny_model), "--scenario", "dense-highway",
                 "--variant", "paper", "--episodes", str(EPISODES), "--seed", str(SEED), "--duration",
                 str(DURATION), "--out", str(plain)]) == 0
    assert [row["frozen_mps"] for row in r["episodes"]] == \
           [EpisodeLog.load(plain / "episodes" / f"episode_{k:03d}.npz").summary()["mean_speed_mps"]
            for k in range(EPISODES)]
    # the evolved model: a pickle-free model directory that has learned, and that evaluate drives with
    evolved = resolve_checkpoint(base / "model")
    assert evolved.is_export and evolved.meta["evolved"]["updates"] == learner["updates"]
    before, after = _tensors(tiny_model), _tensors(base / "model")
    assert any(not torch.equal(before[k], after[k]) for k in before)
    out = tmp_path / "with_evolved"
    assert main(["evaluate", "--agent", "tendency", "--checkpoint", str(base / "model"), "--scenario",
                 "dense-highway", "--variant", "paper", "--episodes", "1", "--seed", "0", "--duration", "2",
                 "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["checkpoint"]["path"].startswith(str(base / "model"))


def test_evolve__same_command_same_numbers(base, tiny_model, tmp_path):
    again = tmp_path / "again"
    assert main(_args(tiny_model, again)) == 0
    assert _report(again) == _report(base)
    a, b = _tensors(base / "model"), _tensors(again / "model")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_evolve__interrupted_twice_then_resumed_is_the_uninterrupted_run(base, tiny_model, tmp_path):
    out = tmp_path / "resumed"
    spec = EvolveSpec(model=tiny_model, scenario="dense-highway", variant="paper", episodes=EPISODES, seed=SEED,
                      duration_s=DURATION)

    def stop_at(arm_to_stop, k_to_stop):
        def on_episode(arm, k, ep):
            if (arm, k) == (arm_to_stop, k_to_stop):
                raise KeyboardInterrupt
        return on_episode

    with pytest.raises(KeyboardInterrupt):  # in the frozen arm, after its first episode
        run(prepare(spec, out), on_episode=stop_at(FROZEN, 0))
    assert not (out / CHECKPOINT).exists()
    with pytest.raises(KeyboardInterrupt):  # in the evolving arm, after its second episode's checkpoint
        run(prepare(spec, out), on_episode=stop_at(EVOLVING, 1))
    assert ckpt.read_checkpoint(out / CHECKPOINT).progress["episodes_done"] == 2
    # a kill between an episode's log and its checkpoint: a log the checkpoint does not cover is driven again
    episodes = out / EVOLVING / "episodes"
    shutil.copyfile(episodes / "episode_001.npz", episodes / "episode_002.npz")
    assert main(_args(tiny_model, out)) == 0
    assert _report(out) == _report(base)
    a, b = _tensors(base / "model"), _tensors(out / "model")
    assert all(torch.equal(a[k], b[k]) for k in a)
    for k in range(EPISODES):
        name = f"episode_{k:03d}.npz"
        assert EpisodeLog.load(episodes / name).summary() == \
               EpisodeLog.load(base / EVOLVING / "episodes" / name).summary()


@pytest.mark.parametrize("case,needle", [
    ("unknown_scenario", "--scenario: unknown scenario 'nowhere'; allowed:"),
    ("replay", "--scenario commonroad: replays recorded traffic"),
    ("episodes", "--episodes: must be >= 1"),
    ("other_agent", "was trained by agent 'sac-e2e', not 'tendency'"),
    ("other_scenario", "was trained on scenario 'dense-highway', not 'cut-in'"),
    ("other_lanes", "this scenario has 2"),  # 3 lanes trained: a narrower road's "no lane" entries are not learned on
    ("simulator", "--simulator: 'carla' does not run dense-highway"),
    ("missing_model", "--from: '"),
])
def test_evolve__bad_input_is_one_line_exit_2_nothing_written(tiny_model, tmp_path, capsys, case, needle):
    out = tmp_path / "out"
    args = _args(tiny_model, out)
    if case == "unknown_scenario":
        args[args.index("dense-highway")] = "nowhere"
    elif case == "replay":
        args[args.index("dense-highway")] = "commonroad"
    elif case == "episodes":
        args[args.index("--episodes") + 1] = "0"
    elif case == "other_agent":
        args[args.index("--from") + 1] = str(models_dir() / "sac-e2e-dense-highway-paper")
    elif case == "other_scenario":
        args[args.index("dense-highway")] = "cut-in"
        args[args.index("--variant") + 1] = "default"
    elif case == "other_lanes":
        config = tmp_path / "lanes.yaml"
        config.write_text("scenario: {n_lanes: 2}\n")
        args += ["--config", str(config)]
    elif case == "simulator":
        args += ["--simulator", "carla"]
    else:
        args[args.index("--from") + 1] = str(tmp_path / "nowhere")
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


def test_evolve__refuses_a_finished_run_and_other_settings(base, tiny_model, tmp_path, capsys):
    before = {p: p.stat().st_mtime_ns for p in base.rglob("*")}
    assert main(_args(tiny_model, base)) == 2
    assert "holds a finished `tendency evolve` run" in capsys.readouterr().err
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    shutil.copyfile(base / "evolve.yaml", unfinished / "evolve.yaml")
    args = _args(tiny_model, unfinished)
    args[args.index("--seed") + 1] = "2"
    assert main(args) == 2
    assert "holds a `tendency evolve` run of other settings (seed: 1 there, 2 here)" in capsys.readouterr().err
    assert sorted(p.name for p in unfinished.iterdir()) == ["evolve.yaml"]
    assert {p: p.stat().st_mtime_ns for p in base.rglob("*")} == before


def test_evolve__a_wider_road_learns_through_the_lane_window(tiny_model, tmp_path):
    """On 4 lanes the 3-lane network drives and learns through its lane window: the window's scene is a 3-lane
    road, so its transitions are of the network's own kind; the evolved model is saved like any other."""
    config = tmp_path / "lanes.yaml"
    config.write_text("scenario: {n_lanes: 4}\n")
    out = tmp_path / "wide"
    args = _args(tiny_model, out, "--config", str(config))
    args[args.index("--episodes") + 1] = "1"
    assert main(args) == 0
    r = _report(out)
    assert r["learner"]["transitions"] == int(DURATION * 10) - 1 and r["learner"]["updates"] > 0
    assert r["evolving"]["collisions"] == 0
    log = np.load(out / EVOLVING / "episodes" / "episode_000.npz")
    assert int(log["n_lanes"]) == 4 and np.all(np.isfinite(log["tendency"]))
    assert (out / "model" / ckpt.POLICY_FILENAME).is_file()
