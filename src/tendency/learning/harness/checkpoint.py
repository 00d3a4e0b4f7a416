"""Training checkpoints (one zip file, written atomically, that resumes a run bit-exactly) and policy exports.

No member is a pickle, and nothing is unpickled on load: JSON is read with ``json``, arrays with
``np.load(..., allow_pickle=False)`` (an object array is refused), weights with
``torch.load(..., weights_only=True)`` (any pickled object other than tensors and plain containers is
refused). ``checkpoint.zip`` members:

- ``meta.json``           format, version, agent, scenario, variant, seed, step, feature names and settings,
                           resolved configs, versions;
- ``model.json``          the SB3 SAC described (:mod:`tendency.learning.harness.sac`): hyper-parameters, observation
                           and action spaces, seed, step and update counters, episode info buffers, last
                           observation;
- ``weights.pt``          policy (actor, twin critics, target critics), the optimisers' states, the log
                           temperature and its optimiser's state (tensors and state dicts only);
- ``replay_buffer.npz``   the replay buffer's filled rows (observations, next_observations, actions, rewards,
                           dones, timeouts) and ``replay_buffer.json`` its ``pos`` and ``full``;
- ``env_state.json``      the training env mid-episode: the episode's seed and what was applied since its reset
                           (replayed on resume, :meth:`tendency.learning.env.TendencyEnv.set_state`), bookkeeping;
- ``rng.json``            Python, NumPy and torch global RNG states and the action space's RNG;
- ``progress.json``       the training loop's bookkeeping: finished episodes, safety counters, solve times.

It is written to ``checkpoint.zip.tmp`` in the same directory, flushed, fsynced and renamed over the old
one, so a crash or a signal at any moment leaves either the previous or the new checkpoint, never a torn one.

A *policy export* (``policy.zip``, written by ``tendency export-model``; the shipped models) is the part of a
checkpoint a trained policy needs to drive: ``meta.json`` (the checkpoint's, with format
``tendency-sac-policy-2`` and an ``exported_from`` record), ``model.json`` and ``weights.pt``. It has no
replay buffer, env state, RNG states or progress, so it cannot resume training. :func:`read_meta` and
:func:`read_model` read both kinds; :func:`read_checkpoint` only training checkpoints.

Files of the first, pickled format (``tendency-sac-checkpoint`` / ``tendency-sac-policy``: an SB3
``model.zip`` and ``*.pkl`` members) are refused with one line before anything in them but ``meta.json`` is
read; ``scripts/convert_pickled_models.py`` converts a policy export one trusts (it unpickles: maintainers
only, never on a load path).
"""
from __future__ import annotations

import io
import json
import os
import pathlib
import zipfile
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency.errors import ConfigError
from tendency.names import TENDENCY
from tendency.learning.harness.sac import BUFFER_ARRAYS

FORMAT = "tendency-sac-checkpoint-2"
VERSION = 2
FILENAME = "checkpoint.zip"
POLICY_FORMAT = "tendency-sac-policy-2"  # a policy export (same VERSION)
POLICY_FILENAME = "policy.zip"
PICKLED_FORMATS = ("tendency-sac-checkpoint", "tendency-sac-policy")  # version 1: SB3 model.zip and *.pkl
CONVERTER = "scripts/convert_pickled_models.py"
_MODEL_MEMBERS = ("model.json", "weights.pt")
_MEMBERS = {FORMAT: ("meta.json", *_MODEL_MEMBERS, "replay_buffer.npz", "replay_buffer.json", "env_state.json",
                     "rng.json", "progress.json"),
            POLICY_FORMAT: ("meta.json", *_MODEL_MEMBERS)}


@dataclass
class SavedModel:
    """A SAC model as saved: its JSON description and its weights file (:mod:`tendency.learning.harness.sac`)."""

    description: dict[str, Any]
    weights: bytes


@dataclass
class Checkpoint:
    path: pathlib.Path
    meta: dict[str, Any]
    model: SavedModel
    replay_buffer: dict[str, np.ndarray]
    replay_buffer_info: dict[str, Any]
    env_state: bytes
    rng: dict[str, Any]
    progress: dict[str, Any]


def write_checkpoint(path: pathlib.Path, *, meta: dict[str, Any], model: SavedModel,
                     replay_buffer: tuple[dict[str, np.ndarray], dict[str, Any]], env_state: bytes,
                     rng: dict[str, Any], progress: dict[str, Any]) -> None:
    """Write all members to ``path`` atomically (temp file in the same directory + fsync + rename)."""
    arrays, info = replay_buffer
    _write_zip(path, {"meta.json": json.dumps({**meta, "format": FORMAT, "version": VERSION}, indent=2),
                      **_model_members(model), "replay_buffer.npz": _npz_bytes(arrays),
                      "replay_buffer.json": json.dumps(info), "env_state.json": env_state,
                      "rng.json": json.dumps(rng), "progress.json": json.dumps(progress)})


def write_policy(path: pathlib.Path, *, meta: dict[str, Any], model: SavedModel) -> None:
    """Write a policy export (module doc) to ``path`` atomically; ``meta`` is the source checkpoint's."""
    meta = {**meta, "format": POLICY_FORMAT, "version": VERSION}
    _write_zip(path, {"meta.json": json.dumps(meta, indent=2), **_model_members(model)})


def _model_members(model: SavedModel) -> dict[str, bytes | str]:
    return {"model.json": json.dumps(model.description, indent=1), "weights.pt": model.weights}


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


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


def refuse_pickled(path, fmt: Any, names: list[str]) -> None:
    """A file of the pickled first format (or with any pickle member) is refused, with how to convert it."""
    pickled = [n for n in names if n.endswith((".pkl", ".pickle")) or n == "model.zip"]
    if fmt in PICKLED_FORMATS or pickled:
        what = f"format '{fmt}'" if fmt in PICKLED_FORMATS else f"member {pickled[0]}"
        raise ConfigError(f"'{path}' is an old pickled model format ({what}) and is refused: loading it could run "
                          f"code stored in it; convert a policy export you trust with `python {CONVERTER} FILE`")


def read_meta(path: pathlib.Path) -> dict[str, Any]:
    """The ``meta.json`` of a training checkpoint or a policy export, after checking the file is whole, not of
    the pickled format, of one of these formats and has that format's members."""
    with _open(pathlib.Path(path)) as zf:
        try:
            meta = json.loads(zf.read("meta.json"))
        except (ValueError, zipfile.BadZipFile) as exc:
            raise ConfigError(f"checkpoint '{path}' has unreadable metadata ({exc})") from None
        names = zf.namelist()
    if not isinstance(meta, dict):
        raise ConfigError(f"checkpoint '{path}' has unreadable metadata (not a JSON object)")
    refuse_pickled(path, meta.get("format"), names)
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


def _json(zf: zipfile.ZipFile, name: str) -> Any:
    return json.loads(zf.read(name))


def _saved_model(zf: zipfile.ZipFile, path) -> SavedModel:
    description = _json(zf, "model.json")
    if not isinstance(description, dict):
        raise ValueError("model.json is not a JSON object")
    return SavedModel(description=description, weights=zf.read("weights.pt"))


def read_npz(data: bytes, keys: tuple[str, ...], where: str) -> dict[str, np.ndarray]:
    """The arrays ``keys`` of an ``.npz`` file, read with ``allow_pickle=False`` (an object array is refused)."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            missing = [k for k in keys if k not in npz.files]
            if missing:
                raise ValueError(f"no array {missing[0]!r}")
            return {k: npz[k] for k in keys}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(f"{where}: arrays refused or unreadable ({exc})") from None


def read_checkpoint(path: pathlib.Path) -> Checkpoint:
    """Every member of a training checkpoint (a policy export is refused: it cannot resume training)."""
    path = pathlib.Path(path)
    meta = read_meta(path)
    if is_policy_export(meta):
        raise ConfigError(f"'{path}' is a policy export (no replay buffer or training state), not a training "
                          f"checkpoint")
    with _open(path) as zf:
        try:
            model = _saved_model(zf, path)
            buffer_npz, env_state = zf.read("replay_buffer.npz"), zf.read("env_state.json")
            buffer_info, rng, progress = _json(zf, "replay_buffer.json"), _json(zf, "rng.json"), _json(zf, "progress.json")
        except (ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ConfigError(f"checkpoint '{path}' is truncated or corrupt ({exc})") from None
    buffer = read_npz(buffer_npz, BUFFER_ARRAYS, f"checkpoint '{path}' replay_buffer.npz")
    return Checkpoint(path=path, meta=meta, model=model, replay_buffer=buffer, replay_buffer_info=buffer_info,
                      env_state=env_state, rng=rng, progress=progress)


def read_model(path: pathlib.Path) -> SavedModel:
    """Only the model (what evaluation needs), of a checkpoint or a policy export."""
    path = pathlib.Path(path)
    read_meta(path)
    with _open(path) as zf:
        try:
            return _saved_model(zf, path)
        except (ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise ConfigError(f"checkpoint '{path}' is truncated or corrupt ({exc})") from None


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
