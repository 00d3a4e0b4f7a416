"""Independent tasks (stress episodes, evaluation episodes, training seeds) run serially or as Ray tasks.

:func:`map_tasks` is the one way the project fans work out. ``jobs=1`` without an address runs the tasks one
after another in this process and never imports Ray. Otherwise every task is a Ray task of one CPU: on a local
Ray instance started here with ``jobs`` CPUs (quietly: no dashboard, worker logs not forwarded) and shut down
afterwards, or on the cluster at ``address`` (``ray start --head`` on one machine, ``ray start --address``
on the others; docs/stress.md). Results come back in the order of the inputs, so a run's output does not
depend on which worker finished first: a task must be a pure function of its argument (every random number
seeded from it) for Ray and serial runs to agree exactly.
"""
from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from tendency.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

log = logging.getLogger(__name__)


def check_jobs(jobs: int, address: str | None = None) -> None:
    """Refuse ``jobs < 1``, and a Ray address where Ray is not installed (one line each)."""
    if jobs < 1:
        raise ConfigError(f"--jobs: must be >= 1, got {jobs}")
    if uses_ray(jobs, address):
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError("--jobs/--ray-address: Ray is not installed (pip install ray); "
                              "or run serially with --jobs 1") from None


def uses_ray(jobs: int, address: str | None) -> bool:
    """Whether :func:`map_tasks` with these settings runs on Ray."""
    return jobs > 1 or address is not None


def map_tasks(fn: Callable[[T], R], items: Sequence[T], *, jobs: int = 1, address: str | None = None,
              on_result: Callable[[int, R], None] | None = None) -> list[R]:
    """``[fn(item) for item in items]``, serially (``jobs == 1``, no address) or as Ray tasks.

    ``on_result(index, result)`` is called in this process as each task finishes (in completion order; the
    returned list is in input order). A task that raises makes this raise (the other results are lost).
    """
    items = list(items)
    if not uses_ray(jobs, address):
        results = []
        for k, item in enumerate(items):
            results.append(fn(item))
            if on_result is not None:
                on_result(k, results[-1])
        return results
    with ray_session(jobs, address) as ray:
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        refs = [remote.remote(item) for item in items]
        index = {ref: k for k, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                # a timeout, so that this process's signal handlers run while it waits
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for ref in done:
                    k = index[ref]
                    results[k] = ray.get(ref)
                    if on_result is not None:
                        on_result(k, results[k])
        except BaseException:  # Ctrl-C or a failed task: the other tasks are not left running
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return results


class ray_session:
    """Context manager: the Ray module, initialised for this run (and shut down after it, if started here).

    An already initialised Ray (a caller's, a test's) is used as it is and left running."""

    def __init__(self, jobs: int, address: str | None = None) -> None:
        self.jobs, self.address = jobs, address
        self._started = False
        self._sigterm: Any = None

    def __enter__(self):
        import ray

        if not ray.is_initialized():
            # Ray's usage-statistics prompt and its worker log forwarding would be noise on the CLI's stderr.
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                          logging_level=logging.ERROR, configure_logging=True)
            in_main_thread = threading.current_thread() is threading.main_thread()
            before = signal.getsignal(signal.SIGTERM) if in_main_thread else None
            if self.address is not None:
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(num_cpus=self.jobs, **kwargs)
            self._started = True
            if in_main_thread:
                # Ray's driver answers SIGTERM with a stack dump and an abort; keep the caller's handler (a
                # training run's stop file), or make SIGTERM an interrupt like Ctrl-C, so that the tasks are
                # cancelled, Ray is shut down and the command ends with its one-line "interrupted".
                custom = callable(before) and before is not signal.default_int_handler
                signal.signal(signal.SIGTERM, before if custom else _sigterm_as_interrupt)
                self._sigterm = before
        return ray

    def __exit__(self, *exc) -> bool:
        if self._started:
            import ray

            ray.shutdown()
            if self._sigterm is not None:
                signal.signal(signal.SIGTERM, self._sigterm)
        return False


def _sigterm_as_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")
