"""Training checkpoints (one zip file, written atomically, that resumes a run bit-exactly) and policy exports.

``checkpoint.zip`` members:

- ``meta.json``      format, version, scenario, variant, seed, step, feature names and settings, resolved configs;
- ``model.zip``      stable-baselines3's own save: policy (actor, twin critics, targets), optimiser states,
                      temperature and its optimiser, step and episode counters, the last observation;
- ``replay_buffer.pkl`` the replay buffer (SB3 pickle);
- ``env_state.pkl``  the tendency env mid-episode: simulator with its RNG, planner warm start, bookkeeping;
- ``rng.pkl``        Python, NumPy and torch global RNG states and the action space's RNG;
- ``progress.json``  the training loop's bookkeeping: finished episodes, safety counters, solve times.

It is written to ``checkpoint.zip.tmp`` in the same directory, flushed, fsynced and renamed over the old
one, so a crash or a signal at any moment leaves either the previous or the new checkpoint, never a torn one.

A *policy export* (``policy.zip``, written by ``tendency export-model``; the shipped models) is the part of a
checkpoint a trained policy needs to drive: ``meta.json`` (the checkpoint's, with format
``tendency-sac-policy`` and an ``exported_from`` record) and ``model.zip`` (the same SB3 save). It has no
replay buffer, env state, RNG states or progress, so it cannot resume training. :func:`read_meta` and
:func:`read_model_bytes` read both kinds; :func:`read_checkpoint` only training checkpoints.
"""
from __future__ import annotations

import io
import json
import os
import pathlib
import pickle
import zipfile
from dataclasses import dataclass
from typing import Any

from tendency.errors import ConfigError
from tendency.learning.learners import TENDENCY

FORMAT = "tendency-sac-checkpoint"
VERSION = 1
FILENAME = "checkpoint.zip"
POLICY_FORMAT = "tendency-sac-policy"  # a policy export (same VERSION)
POLICY_FILENAME = "policy.zip"
_MEMBERS = {FORMAT: ("meta.json", "model.zip", "replay_buffer.pkl", "env_state.pkl", "rng.pkl", "progress.json"),
            POLICY_FORMAT: ("meta.json", "model.zip")}


@dataclass
class Checkpoint:
    path: pathlib.Path
    meta: dict[str, Any]
    model: bytes
    replay_buffer: bytes
    env_state: bytes
    rng: dict[str, Any]
    progress: dict[str, Any]


def write_checkpoint(path: pathlib.Path, *, meta: dict[str, Any], model: bytes, replay_buffer: bytes,
                     env_state: bytes, rng: dict[str, Any], progress: dict[str, Any]) -> None:
    """Write all members to ``path`` atomically (temp file in the same directory + fsync + rename)."""
    _write_zip(path, {"meta.json": json.dumps({"format": FORMAT, "version": VERSION, **meta}, indent=2),
                      "model.zip": model, "replay_buffer.pkl": replay_buffer, "env_state.pkl": env_state,
                      "rng.pkl": pickle.dumps(rng, protocol=pickle.HIGHEST_PROTOCOL),
                      "progress.json": json.dumps(progress)})


def write_policy(path: pathlib.Path, *, meta: dict[str, Any], model: bytes) -> None:
    """Write a policy export (module doc) to ``path`` atomically; ``meta`` is the source checkpoint's."""
    meta = {**meta, "format": POLICY_FORMAT, "version": VERSION}
    _write_zip(path, {"meta.json": json.dumps(meta, indent=2), "model.zip": model})


def _write_zip(path: pathlib.Path, members: dict[str, bytes | str]) -> None:
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            for name, data in members.items():
                zf.writestr(name, data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _open(path: pathlib.Path) -> zipfile.ZipFile:
    if not path.is_file():
        raise ConfigError(f"checkpoint '{path}' does not exist")
    try:
        zf = zipfile.ZipFile(path)
        bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ConfigError(f"checkpoint '{path}' is truncated or corrupt ({exc})") from None
    if bad is not None:
        raise ConfigError(f"checkpoint '{path}' is truncated or corrupt (bad member {bad})")
    if "meta.json" not in zf.namelist():
        raise ConfigError(f"checkpoint '{path}' is incomplete (missing meta.json)")
    return zf


def read_meta(path: pathlib.Path) -> dict[str, Any]:
    """The ``meta.json`` of a training checkpoint or a policy export, after checking the file is whole, of one
    of these formats and has that format's members."""
    with _open(pathlib.Path(path)) as zf:
        try:
            meta = json.loads(zf.read("meta.json"))
        except (ValueError, zipfile.BadZipFile) as exc:
            raise ConfigError(f"checkpoint '{path}' has unreadable metadata ({exc})") from None
        names = zf.namelist()
    if meta.get("format") not in _MEMBERS:
        raise ConfigError(f"'{path}' is not a tendency SAC checkpoint or policy export")
    if meta.get("version") != VERSION:
        raise ConfigError(f"checkpoint '{path}' has format version {meta.get('version')}; this code reads {VERSION}")
    missing = [m for m in _MEMBERS[meta["format"]] if m not in names]
    if missing:
        raise ConfigError(f"checkpoint '{path}' is incomplete (missing {missing[0]})")
    return meta


def is_policy_export(meta: dict[str, Any]) -> bool:
    return meta.get("format") == POLICY_FORMAT


def read_checkpoint(path: pathlib.Path) -> Checkpoint:
    """Every member of a training checkpoint (a policy export is refused: it cannot resume training)."""
    path = pathlib.Path(path)
    meta = read_meta(path)
    if is_policy_export(meta):
        raise ConfigError(f"'{path}' is a policy export (no replay buffer or training state), not a training "
                          f"checkpoint")
    with _open(path) as zf:
        try:
            return Checkpoint(path=path, meta=meta, model=zf.read("model.zip"),
                              replay_buffer=zf.read("replay_buffer.pkl"), env_state=zf.read("env_state.pkl"),
                              rng=pickle.loads(zf.read("rng.pkl")), progress=json.loads(zf.read("progress.json")))
        except (ValueError, pickle.UnpicklingError, zipfile.BadZipFile, EOFError) as exc:
            raise ConfigError(f"checkpoint '{path}' is truncated or corrupt ({exc})") from None


def read_model_bytes(path: pathlib.Path) -> bytes:
    """Only the SB3 model member (what evaluation needs), of a checkpoint or a policy export."""
    with _open(pathlib.Path(path)) as zf:
        if "model.zip" not in zf.namelist():
            raise ConfigError(f"checkpoint '{path}' is incomplete (missing model.zip)")
        return zf.read("model.zip")


def check_trained_by(meta: dict[str, Any], agent: str, path) -> None:
    """Refuse a checkpoint of another learner than ``agent`` (one line)."""
    trained_by = meta.get("agent", TENDENCY)  # checkpoints from before --agent are the tendency learner's
    if trained_by != agent:
        raise ConfigError(f"checkpoint '{path}' was trained by agent '{trained_by}', not '{agent}'")


def check_compatible(meta: dict[str, Any], *, scenario: str, n_lanes: int, feature_names: tuple[str, ...],
                     path) -> None:
    """Refuse a checkpoint trained on another scenario, lane count or with other features (one line)."""
    if meta.get("scenario") != scenario:
        raise ConfigError(f"checkpoint '{path}' was trained on scenario '{meta.get('scenario')}', not '{scenario}'")
    if meta.get("n_lanes") is not None and meta["n_lanes"] != n_lanes:
        raise ConfigError(f"checkpoint '{path}' was trained on {meta['n_lanes']} lanes; this scenario has {n_lanes}")
    if tuple(meta.get("feature_names", ())) != tuple(feature_names):
        raise ConfigError(f"checkpoint '{path}' was trained on features {list(meta.get('feature_names', []))}; "
                          f"this run produces {list(feature_names)}")


def to_bytes(save) -> bytes:
    """Run ``save(file_like)`` into memory and return the bytes."""
    buf = io.BytesIO()
    save(buf)
    return buf.getvalue()
