"""A directory sweep of the measurement scripts (``scripts/replay_windows.py``, ``scripts/run_interactive.py``):
one ``tendency evaluate`` run per input under one output directory, optionally one shard of the inputs, runs
that already have their metrics skipped (so an interrupted sweep continues). It drives the command line, so it
sits above ``cli`` in the layers."""
from __future__ import annotations

import pathlib
import shutil
from collections.abc import Callable, Sequence
from typing import TypeVar

from tendency.cli import main as tendency_main
from tendency.errors import ConfigError

T = TypeVar("T")


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"K/N"`` as ``(K, N)`` with ``0 <= K < N`` (None: no shard); one-line :class:`ConfigError` otherwise."""
    if text is None:
        return None
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        k, n = -1, 0
    if not 0 <= k < n:
        raise ConfigError(f"--shard {text}: need K/N with 0 <= K < N")
    return k, n


def evaluate_each(items: Sequence[T], *, out: pathlib.Path, name: Callable[[T], str],
                  evaluate_args: Callable[[T, pathlib.Path], list[str]],
                  shard: tuple[int, int] | None = None) -> list[pathlib.Path] | int:
    """Run ``tendency evaluate *evaluate_args(item, run_dir)`` for every item of this shard (every ``N``-th from
    the ``K``-th) into ``out / name(item)``, unless that run already has its ``metrics.json`` (a run directory
    without one, an interrupted run, is started again). Returns the run directories, or the first non-zero
    exit code of an evaluation."""
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for index, item in enumerate(items):
        if shard is not None and index % shard[1] != shard[0]:
            continue
        run = out / name(item)
        if not (run / "metrics.json").exists():
            if run.exists():
                shutil.rmtree(run)
            code = tendency_main(["evaluate", *evaluate_args(item, run)])
            if code:
                return code
        runs.append(run)
    return runs
