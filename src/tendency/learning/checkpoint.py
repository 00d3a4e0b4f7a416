"""Training checkpoints: one zip file, written atomically, that resumes a run bit-exactly.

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

FORMAT = "tendency-sac-checkpoint"
VERSION = 1
FILENAME = "checkpoint.zip"
_MEMBERS = ("meta.json", "model.zip", "replay_buffer.pkl", "env_state.pkl", "rng.pkl", "progress.json")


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
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    meta = {"format": FORMAT, "version": VERSION, **meta}
    with open(tmp, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            zf.writestr("meta.json", json.dumps(meta, indent=2))
            zf.writestr("model.zip", model)
            zf.writestr("replay_buffer.pkl", replay_buffer)
            zf.writestr("env_state.pkl", env_state)
            zf.writestr("rng.pkl", pickle.dumps(rng, protocol=pickle.HIGHEST_PROTOCOL))
            zf.writestr("progress.json", json.dumps(progress))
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
    missing = [m for m in _MEMBERS if m not in zf.namelist()]
    if missing:
        raise ConfigError(f"checkpoint '{path}' is incomplete (missing {missing[0]})")
    return zf


def read_meta(path: pathlib.Path) -> dict[str, Any]:
    """The checkpoint's ``meta.json``, after checking the file is whole and of this format."""
    with _open(pathlib.Path(path)) as zf:
        try:
            meta = json.loads(zf.read("meta.json"))
        except (ValueError, zipfile.BadZipFile) as exc:
            raise ConfigError(f"checkpoint '{path}' has unreadable metadata ({exc})") from None
    if meta.get("format") != FORMAT:
        raise ConfigError(f"'{path}' is not a tendency SAC checkpoint")
    if meta.get("version") != VERSION:
        raise ConfigError(f"checkpoint '{path}' has format version {meta.get('version')}; this code reads {VERSION}")
    return meta


def read_checkpoint(path: pathlib.Path) -> Checkpoint:
    path = pathlib.Path(path)
    meta = read_meta(path)
    with _open(path) as zf:
        try:
            return Checkpoint(path=path, meta=meta, model=zf.read("model.zip"),
                              replay_buffer=zf.read("replay_buffer.pkl"), env_state=zf.read("env_state.pkl"),
                              rng=pickle.loads(zf.read("rng.pkl")), progress=json.loads(zf.read("progress.json")))
        except (ValueError, pickle.UnpicklingError, zipfile.BadZipFile, EOFError) as exc:
            raise ConfigError(f"checkpoint '{path}' is truncated or corrupt ({exc})") from None


def read_model_bytes(path: pathlib.Path) -> bytes:
    """Only the SB3 model member (what evaluation needs)."""
    with _open(pathlib.Path(path)) as zf:
        return zf.read("model.zip")


def check_compatible(meta: dict[str, Any], *, scenario: str, feature_names: tuple[str, ...], path) -> None:
    """Refuse a checkpoint trained on another scenario or with other features (one line)."""
    if meta.get("scenario") != scenario:
        raise ConfigError(f"checkpoint '{path}' was trained on scenario '{meta.get('scenario')}', not '{scenario}'")
    if tuple(meta.get("feature_names", ())) != tuple(feature_names):
        raise ConfigError(f"checkpoint '{path}' was trained on features {list(meta.get('feature_names', []))}; "
                          f"this run produces {list(feature_names)}")


def to_bytes(save) -> bytes:
    """Run ``save(file_like)`` into memory and return the bytes."""
    buf = io.BytesIO()
    save(buf)
    return buf.getvalue()
