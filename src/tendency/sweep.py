"""A directory sweep of the measurement scripts (``scripts/replay_windows.py``, ``scripts/run_interactive.py``):
one evaluation (:func:`tendency.api.evaluate`, what ``tendency evaluate`` runs) per input under one output
directory, optionally one shard of the inputs; runs that already have their metrics are skipped and an
interrupted one is continued, so an interrupted sweep continues."""
from __future__ import annotations

import pathlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from tendency import api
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
                  evaluate_kwargs: Callable[[T], Mapping[str, Any]], shard: tuple[int, int] | None = None,
                  label: str = "sweep") -> list[pathlib.Path] | int:
    """Run :func:`tendency.api.evaluate` with ``evaluate_kwargs(item)`` for every item of this shard (every
    ``N``-th from the ``K``-th) into ``out / name(item)``, unless that run already has its ``metrics.json`` (an
    unfinished run is continued: only its missing episodes are driven). One line per run on stdout, notes on
    stderr. Returns the run directories, or 2 after the first refused evaluation (its one-line reason on
    stderr, prefixed with ``label``)."""
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for index, item in enumerate(items):
        if shard is not None and index % shard[1] != shard[0]:
            continue
        run = out / name(item)
        if not (run / "metrics.json").exists():
            try:
                result = api.evaluate(**{"episodes": None, **evaluate_kwargs(item)}, out=run,
                                      on_note=lambda text: print(f"{label}: note: {text}", file=sys.stderr))
            except ConfigError as exc:
                print(f"{label}: error: {exc}", file=sys.stderr)
                return 2
            print(f"{run.name}: {len(result.episodes)} episodes, {result.mean_speed_mps:.2f} m/s, "
                  f"{result.collisions} collisions ({result.at_fault_collisions} at fault)")
        runs.append(run)
    return runs
