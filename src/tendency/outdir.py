"""Output paths of the commands (``--out``): checked before anything is written, and files written whole."""
from __future__ import annotations

import os
import pathlib
import tempfile

import yaml

from tendency.errors import ConfigError

CONFIG_FILE = "config.yaml"  # a run directory's resolved settings
METRICS_FILE = "metrics.json"  # an evaluation's results: present once it finished


def check_writable(out: pathlib.Path, flag: str = "--out") -> None:
    """Refuse a path that cannot become (or be written as) a directory: an existing file, a path under a
    file, or a place where no file can be created. Tried by creating and removing an empty temporary
    directory where ``out``'s first missing part would go: permission bits do not stop every user (root)
    nor show a read-only file system."""
    out = pathlib.Path(out)
    base = out
    try:
        while not base.exists() and base.parent != base:  # the nearest part of the path that exists
            base = base.parent
        is_dir = base.is_dir()
    except OSError as exc:
        raise ConfigError(f"{flag} '{out}': cannot look at '{base}' ({exc.strerror or exc})") from None
    if not is_dir:
        where = "it" if base == out else f"'{base}'"
        raise ConfigError(f"{flag} '{out}': {where} is a file, not a directory; choose a directory path")
    try:
        probe = tempfile.mkdtemp(prefix=".tendency-write-check-", dir=base)
    except OSError as exc:
        raise ConfigError(f"{flag} '{out}': cannot create files in '{base}' ({exc.strerror or exc})") from None
    os.rmdir(probe)


def write_atomically(path: pathlib.Path, data: bytes | str) -> None:
    """Write ``data`` to a hidden temporary file beside ``path``, then rename it to ``path``: a reader (or a
    rerun after a kill) finds the old file or the whole new one, never half of it."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("wb") as fh:
        fh.write(data.encode() if isinstance(data, str) else data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def check_out_dir(out: pathlib.Path, *, resumable: bool = False) -> None:
    """Refuse an output directory that cannot be written or already holds files: a run never overwrites
    another's. ``resumable``: also let through an unfinished evaluation (``config.yaml`` of ``tendency
    evaluate``, no ``metrics.json``); :func:`evaluate` then checks that it is the same configuration."""
    check_writable(out)
    if out.is_dir() and any(out.iterdir()) and not (resumable and is_partial_evaluation(out)):
        raise ConfigError(f"--out '{out}' already exists and is not empty; choose a new directory")


def is_partial_evaluation(out: pathlib.Path) -> bool:
    """``out`` holds the config of an evaluation and not yet its metrics: an interrupted ``tendency evaluate``."""
    if (out / METRICS_FILE).exists() or not (out / CONFIG_FILE).is_file():
        return False
    try:
        stored = yaml.safe_load((out / CONFIG_FILE).read_text())
    except (OSError, ValueError, yaml.YAMLError):
        return False
    return isinstance(stored, dict) and stored.get("command") == "evaluate"
