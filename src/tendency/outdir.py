"""Output paths of the commands (``--out``): checked before anything is written, and files written whole."""
from __future__ import annotations

import os
import pathlib
import tempfile

from tendency.errors import ConfigError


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
