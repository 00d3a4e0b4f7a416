"""SIGINT / SIGTERM while training: finish the step, checkpoint, stop (a second signal interrupts at once).

The training callback polls :func:`stop_requested` at every step boundary and raises :class:`Interrupted`
after writing the checkpoint, so a signal never tears a step in half.
"""
from __future__ import annotations

import signal
import threading


class Interrupted(Exception):
    """Raised inside ``learn`` at a step boundary after the checkpoint was written."""

    def __init__(self, step: int):
        super().__init__(f"interrupted at step {step}")
        self.step = step


class _StopFlag:
    requested = False


def stop_requested() -> bool:
    return _StopFlag.requested


def mark_stop_requested() -> None:
    """A stop is pending without the second-signal escalation (the stop file of seeds run as Ray tasks)."""
    _StopFlag.requested = True


def request_stop(*_args) -> None:
    """Signal handler: finish the current step, checkpoint, stop. A second signal interrupts at once."""
    if _StopFlag.requested:
        raise KeyboardInterrupt
    _StopFlag.requested = True


class StopSignals:
    """Install ``request_stop`` for SIGINT and SIGTERM while training (main thread only; nests).

    The outermost entry clears a stop left over from an earlier run in the same process.
    """

    depth = 0

    def __enter__(self) -> StopSignals:
        if StopSignals.depth == 0:
            _StopFlag.requested = False
        StopSignals.depth += 1
        self._old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, request_stop)
        return self

    def __exit__(self, *exc) -> bool:
        StopSignals.depth -= 1
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False
