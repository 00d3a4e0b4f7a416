"""The cyclic garbage collector kept out of the control loop.

CPython's collector stops the process for as long as it takes to scan the objects of the generation it
collects. With the libraries a run holds (torch, CasADi, gymnasium, SB3) a full collection can take longer
than several control steps, and it starts whenever allocations cross a threshold, inside whichever step is
running (docs/design.md has the measurements). A controller must not stop at random. So an episode's control loop runs with the collector off (:func:`collector_off`), and
the episode's cyclic garbage (a few dozen objects: reference counting frees everything else as usual) is
collected before the next episode starts. That collection is short because what existed before the first
episode (modules, models, the planner's solvers) is frozen then (``gc.freeze``: never scanned again) until
:func:`thaw`.
"""
from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

_frozen = False  # whether this module froze the objects that existed before the first episode


@contextmanager
def collector_off() -> Iterator[None]:
    """Run the block (one episode's control loop) without the cyclic collector; see the module docstring."""
    global _frozen
    if not _frozen:
        gc.collect()
        gc.freeze()
        _frozen = True
    gc.collect()  # the last episode's cycles, outside the loop (the frozen objects are not scanned)
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def thaw() -> None:
    """Give the objects frozen by :func:`collector_off` back to the collector (when a run's episodes are done and
    its agent and environment may go: frozen cycles would never be freed)."""
    global _frozen
    if _frozen:
        gc.unfreeze()
        _frozen = False
