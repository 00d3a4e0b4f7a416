"""scripts/highway_env_peers.py: highway-env's own baselines (DQN, PPO as its example scripts train them, its
IDM/MOBIL vehicle as the ego) in the stock environment, on the episode seeds our evaluations use."""
from __future__ import annotations

import json

import pytest
import torch
from conftest import load_script

from tendency.episodes import episode_seeds


@pytest.fixture(scope="module")
def script():
    return load_script("scripts/highway_env_peers.py")


@pytest.fixture(scope="module")
def peers_run(script, tmp_path_factory):
    out = tmp_path_factory.mktemp("peers") / "run"
    assert script.main(["--env", "highway-fast-v0", "--episodes", "2", "--seed", "3", "--train-steps", "64",
                        "--peers", "dqn", "idm", "--out", str(out)]) == 0
    return out


def test_peers__drive_our_episode_seeds_and_write_their_record(peers_run):
    report = json.loads((peers_run / "peers.json").read_text())
    assert report["episode_seeds"] == episode_seeds(3, 2) and report["train_env"] == "highway-fast-v0"
    for name in ("dqn", "idm"):
        peer = report["peers"][name]
        assert peer["episodes"] == 2 and [r["seed"] for r in peer["per_episode"]] == episode_seeds(3, 2)
        for row in peer["per_episode"]:
            assert 0 < row["steps"] <= 30 and row["episode_s"] == row["steps"]  # highway-fast-v0: 1 Hz, 30 s
            assert 0.0 <= row["return"] <= row["steps"] and row["mean_speed_mps"] > 0
    assert report["peers"]["idm"]["collisions"] == 0  # highway-env's IDM/MOBIL ego in its own traffic
    weights = torch.load(peers_run / "dqn" / "weights.pt", weights_only=True)  # a state dict, no pickle
    assert any(k.startswith("q_net") for k in weights)
    assert (peers_run / "peers.md").read_text().count("| peer: ") == 2


def test_peers__same_seed_same_numbers(script, peers_run, tmp_path):
    out = tmp_path / "again"
    assert script.main(["--env", "highway-fast-v0", "--episodes", "2", "--seed", "3", "--train-steps", "64",
                        "--peers", "dqn", "idm", "--out", str(out)]) == 0
    first, again = (json.loads((d / "peers.json").read_text())["peers"] for d in (peers_run, out))
    for name in first:
        assert first[name]["per_episode"] == again[name]["per_episode"]


def test_peers__table_pairs_our_runs_on_the_same_episodes_only(script, peers_run, tmp_path, capsys):
    ours = tmp_path / "ours"
    ours.mkdir()
    per = [{"seed": s, "collided": False, "mean_speed_mps": 24.0,
            "highway_env": {"return": 25.0, "episode_s": 30.0, "crashed": False}} for s in episode_seeds(3, 2)]
    (ours / "metrics.json").write_text(json.dumps({"agent": "mpc", "tendency": None, "per_episode": per}))
    assert script.main(["--table", str(peers_run), "--ours", str(ours)]) == 0
    out = capsys.readouterr().out
    assert "| mpc | 0 of 2 | 24.00 ± 0.00 | 25.00 ± 0.00 | 30.0 |" in out and "| peer: dqn |" in out
    per[0]["seed"] += 1
    (ours / "metrics.json").write_text(json.dumps({"agent": "mpc", "tendency": None, "per_episode": per}))
    assert script.main(["--table", str(peers_run), "--ours", str(ours)]) == 2
    assert "drove other episodes" in capsys.readouterr().err


def test_peers__refuses_a_used_out(script, peers_run, tmp_path, capsys):
    before = (peers_run / "peers.json").read_text()
    assert script.main(["--env", "highway-fast-v0", "--episodes", "1", "--out", str(peers_run)]) == 2
    assert "other settings" in capsys.readouterr().err and (peers_run / "peers.json").read_text() == before
    (tmp_path / "notes.txt").write_text("mine")
    assert script.main(["--env", "highway-fast-v0", "--episodes", "1", "--out", str(tmp_path)]) == 2
    assert "not a peers run" in capsys.readouterr().err


def test_peers__the_same_command_continues_a_stopped_run(script, peers_run, tmp_path):
    """A run stopped after the DQN's training (its weights written, no record) drives it from those weights and
    keeps what had finished; the numbers are those of the run that was not stopped."""
    out = tmp_path / "stopped"
    (out / "dqn").mkdir(parents=True)
    (out / "dqn" / "weights.pt").write_bytes((peers_run / "dqn" / "weights.pt").read_bytes())
    args = ["--env", "highway-fast-v0", "--episodes", "2", "--seed", "3", "--train-steps", "64", "--out", str(out)]
    assert script.main([*args, "--peers", "dqn"]) == 0
    assert script.main([*args, "--peers", "dqn", "idm"]) == 0
    first, resumed = (json.loads((d / "peers.json").read_text())["peers"] for d in (peers_run, out))
    assert resumed["dqn"]["train_wall_s"] is None and set(resumed) == {"dqn", "idm"}
    for name in first:
        assert first[name]["per_episode"] == resumed[name]["per_episode"]
