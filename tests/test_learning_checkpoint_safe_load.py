"""No model or checkpoint file runs code when loaded: payloads planted where the first, pickled format kept
pickles (SB3's ``data``, ``rng.pkl``, the replay buffer, ``env_state``), an object array in an ``.npz`` and a
pickled object in ``weights.pt`` are refused with one line (exit 2 through the CLI), and the payload never runs."""
from __future__ import annotations

import base64
import io
import json
import pathlib
import pickle
import shutil
import zipfile

import numpy as np
import pytest
import torch

from tendency import models
from tendency.cli import main
from tendency.errors import ConfigError
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.policy import resolve_checkpoint
from tendency.learning.train import resolve_run, start_run, train_seed
from training_helpers import TINY

STEPS = 80


class Payload:
    """Unpickling this creates the file ``marker``: proof that a load ran code from the file."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = pathlib.Path(marker)

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def _sb3_model_zip(marker) -> bytes:
    """An SB3 ``model.zip`` whose ``data`` carries a cloudpickled payload, as SB3's own save writes objects."""
    payload = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": payload}}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("data", json.dumps(data))
        zf.writestr("_stable_baselines3_version", "2.9.2")
    return buf.getvalue()


def _rewrite(src, dst, *, meta=None, members=None, drop=()):
    """Copy the zip ``src`` to ``dst``, with meta.json changed by ``meta``, ``members`` set and ``drop`` gone."""
    members = dict(members or {})
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name in drop or name in members:
                continue
            data = zin.read(name)
            if name == "meta.json" and meta:
                data = json.dumps({**json.loads(data), **meta}).encode()
            zout.writestr(name, data)
        for name, data in members.items():
            zout.writestr(name, data)


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny tendency run interrupted at step 40 (a checkpoint mid-run, resumable)."""
    spec = resolve_run(scenario="dense-highway", steps=STEPS, seeds=(0,), overrides=TINY)
    out = tmp_path_factory.mktemp("run")
    start_run(out, spec)
    assert train_seed(spec, 0, out / "seed_0", show_progress=False, stop_after=40) is None
    return out


def _planted_run(run, tmp_path, name, **rewrite) -> pathlib.Path:
    copy = tmp_path / name
    shutil.copytree(run, copy)
    path = copy / "seed_0" / ckpt.FILENAME
    _rewrite(run / "seed_0" / ckpt.FILENAME, path, **rewrite)
    return copy


OLD_CHECKPOINT = {"format": "tendency-sac-checkpoint", "version": 1}
NEW_MEMBERS = ("model.json", "weights.pt", "replay_buffer.npz", "replay_buffer.json", "env_state.json", "rng.json")


def _old_members(marker) -> dict[str, bytes]:
    pkl = pickle.dumps(Payload(marker))
    return {"model.zip": _sb3_model_zip(marker), "replay_buffer.pkl": pkl, "env_state.pkl": pkl, "rng.pkl": pkl}


# --- the payloads are live: SB3's and pickle's own loaders run them ----------------------------------
def test_planted_payloads_run_when_unpickled(tmp_path):
    from stable_baselines3.common.save_util import load_from_zip_file

    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.exists()
    marker.unlink()
    load_from_zip_file(io.BytesIO(_sb3_model_zip(marker)))  # what SAC.load does first
    assert marker.exists()


# --- policy files (evaluate --checkpoint) ------------------------------------------------------------
@pytest.mark.parametrize("case", ["old_format", "model_zip_member", "weights_pickle"])
def test_cli_evaluate__planted_policy_is_refused_and_never_runs(tmp_path, capsys, case):
    marker = tmp_path / "ran"
    shipped = models.models_dir() / models.SHIPPED[("tendency", "dense-highway", "paper")] / ckpt.POLICY_FILENAME
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    planted = model_dir / ckpt.POLICY_FILENAME
    if case == "old_format":  # the first format: meta.json + SB3 model.zip with a payload in its data
        _rewrite(shipped, planted, meta={"format": "tendency-sac-policy", "version": 1},
                 members={"model.zip": _sb3_model_zip(marker)}, drop=("model.json", "weights.pt"))
        needle = "old pickled model format (format 'tendency-sac-policy')"
    elif case == "model_zip_member":  # a current meta.json does not make a pickled member acceptable
        _rewrite(shipped, planted, members={"model.zip": _sb3_model_zip(marker)})
        needle = "old pickled model format (member model.zip)"
    else:  # weights.pt holding a pickled object besides tensors: torch.load(weights_only=True) refuses it
        buf = io.BytesIO()
        torch.save({"policy": Payload(marker)}, buf)
        _rewrite(shipped, planted, members={"weights.pt": buf.getvalue()})
        needle = "weights refused or unreadable"
    out = tmp_path / "eval"
    assert main(["evaluate", "--agent", "tendency", "--checkpoint", str(model_dir), "--scenario", "dense-highway",
                 "--episodes", "1", "--duration", "1", "--seed", "0", "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert needle in err and str(planted) in err, err
    if case != "weights_pickle":
        assert ckpt.CONVERTER in err
    assert not marker.exists() and not out.exists()


# --- training checkpoints (train --resume) -----------------------------------------------------------
@pytest.mark.parametrize("case", ["old_format", "rng_pkl", "replay_buffer_pkl", "env_state_pkl",
                                  "npz_object_array", "env_state_pickle_bytes", "weights_pickle"])
def test_cli_train_resume__planted_checkpoint_is_refused_and_never_runs(run, tmp_path, capsys, case):
    marker = tmp_path / "ran"
    pkl = pickle.dumps(Payload(marker))
    rewrite = {
        "old_format": dict(meta=OLD_CHECKPOINT, members={**_old_members(marker),
                                                         "progress.json": b"{}"}, drop=NEW_MEMBERS),
        "rng_pkl": dict(members={"rng.pkl": pkl}, drop=("rng.json",)),
        "replay_buffer_pkl": dict(members={"replay_buffer.pkl": pkl}, drop=("replay_buffer.npz",)),
        "env_state_pkl": dict(members={"env_state.pkl": pkl}, drop=("env_state.json",)),
        "npz_object_array": dict(members={"replay_buffer.npz": _npz(
            observations=np.array([Payload(marker)], dtype=object), next_observations=np.zeros(1),
            actions=np.zeros(1), rewards=np.zeros(1), dones=np.zeros(1), timeouts=np.zeros(1))}),
        "env_state_pickle_bytes": dict(members={"env_state.json": pkl}),
        "weights_pickle": dict(members={"weights.pt": _torch_payload(marker)}),
    }[case]
    needle = {"old_format": "old pickled model format (format 'tendency-sac-checkpoint')",
              "rng_pkl": "old pickled model format (member rng.pkl)",
              "replay_buffer_pkl": "old pickled model format (member replay_buffer.pkl)",
              "env_state_pkl": "old pickled model format (member env_state.pkl)",
              "npz_object_array": "replay_buffer.npz: arrays refused or unreadable",
              "env_state_pickle_bytes": "env state is not JSON",
              "weights_pickle": "weights refused or unreadable"}[case]
    planted = _planted_run(run, tmp_path, "run", **rewrite)
    before = {p: p.read_bytes() for p in planted.rglob("*") if p.is_file()}
    assert main(["train", "--resume", str(planted)]) == 2
    err = _one_line(capsys)
    assert needle in err and "checkpoint.zip" in err, err
    assert not marker.exists()
    assert {p: p.read_bytes() for p in planted.rglob("*") if p.is_file()} == before  # nothing written


def _torch_payload(marker) -> bytes:
    buf = io.BytesIO()
    torch.save({"policy": {"w": torch.zeros(1)}, "extra": Payload(marker)}, buf)
    return buf.getvalue()


def test_read_npz__object_array_is_refused_without_running(tmp_path):
    marker = tmp_path / "ran"
    with pytest.raises(ConfigError, match="arrays refused"):
        ckpt.read_npz(_npz(a=np.array([Payload(marker)], dtype=object)), ("a",), "x.npz")
    assert not marker.exists()


def test_resume_from_the_unpickled_checkpoint_finishes(run, tmp_path):
    """The clean checkpoint of the same fixture resumes through the CLI (the refusals above are the payloads')."""
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    assert main(["train", "--resume", str(copy)]) == 0
    assert ckpt.read_meta(copy / "seed_0" / ckpt.FILENAME)["step"] == STEPS


def test_shipped_models__are_of_the_unpickled_format():
    for name in models.SHIPPED.values():
        path = models.models_dir() / name / ckpt.POLICY_FILENAME
        with zipfile.ZipFile(path) as zf:
            names = sorted(zf.namelist())
        assert names == ["meta.json", "model.json", "weights.pt"], name
        resolved = resolve_checkpoint(path)
        assert resolved.meta["format"] == ckpt.POLICY_FORMAT
        # the first models were exported in the pickled format and converted; later ones are exported as they are
        assert resolved.meta.get("converted_from") is None or resolved.meta["converted_from"]["version"] == 1
        with zipfile.ZipFile(path) as zf:
            state = torch.load(io.BytesIO(zf.read("weights.pt")), weights_only=True)
        assert set(state) >= {"policy", "actor_optimizer", "critic_optimizer"}
