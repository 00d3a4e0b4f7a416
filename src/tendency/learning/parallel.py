"""Every seed of a run, one after another or as Ray tasks (``--jobs``, ``--ray-address``), then the run's
learning curve.

Signals: SIGINT/SIGTERM in the main process become a stop file in the run directory that every seed's task
watches; each finishes its step, checkpoints and reports itself interrupted (``signals.py``).
"""
from __future__ import annotations

import pathlib
import signal
import threading
from typing import Any

from tendency.fanout import map_tasks, ray_session
from tendency.learning.harness.loop import train_seed
from tendency.learning.learners import learner_for
from tendency.learning.harness.run import RunSpec, seed_dir
from tendency.learning.harness.signals import StopSignals, mark_stop_requested, stop_requested
from tendency.learning.harness.summary import write_run_curve

SeedResult = tuple[int, dict[str, Any] | None]  # (seed, its summary or None if it was interrupted)


def run_seeds(out: pathlib.Path, spec: RunSpec, *, jobs: int = 1, show_progress: bool = True,
              ray_address: str | None = None) -> dict[str, Any]:
    """Train every seed of ``spec`` under ``out`` (sequentially, or as Ray tasks: ``jobs`` CPUs of a local Ray,
    or the cluster at ``ray_address``), then write the learning curve. Returns ``{"summaries": {seed:
    summary}, "interrupted": [seeds]}``."""
    if ray_address is None and (jobs <= 1 or len(spec.seeds) == 1):
        results = _run_sequential(out, spec, show_progress)
    else:
        results = _run_parallel(out, spec, jobs, show_progress, ray_address)
    summaries = {seed: summary for seed, summary in results if summary is not None}
    interrupted = [seed for seed, summary in results if summary is None]
    if not interrupted:
        write_run_curve(out, spec, summaries)
    return {"summaries": summaries, "interrupted": interrupted}



def _run_sequential(out: pathlib.Path, spec: RunSpec, show_progress: bool) -> list[SeedResult]:
    results: list[SeedResult] = []
    with StopSignals():
        for seed in spec.seeds:
            if stop_requested():  # the seeds after an interrupted one are not started
                results.append((seed, None))
                continue
            results.append((seed, train_seed(learner_for(spec.agent), spec, seed, seed_dir(out, seed), show_progress=show_progress)))
    return results


STOP_FILE = ".stop"  # in the run directory while seeds run as Ray tasks: its appearance asks them to stop


class _StopFileWatcher(threading.Thread):
    """In a seed's Ray task: turns the run's stop file into a stop request (checkpoint at the next step, stop).

    Signals reach the process that runs ``tendency train``, not the Ray workers (on a cluster they run on
    other machines); a file in the run directory reaches every worker that can write the run's checkpoints."""

    def __init__(self, path: pathlib.Path) -> None:
        super().__init__(daemon=True)
        self.path, self.done = path, threading.Event()

    def run(self) -> None:
        while not self.done.wait(0.5):
            if self.path.exists():  # (marked again every poll: training may clear a flag set before it began)
                mark_stop_requested()


def _seed_task(args) -> SeedResult:
    # Ray pickles these arguments and the result between this process and its own workers; no file is
    # unpickled (each worker reads its seed's checkpoint like a serial run: JSON, npz, weights_only).
    out, spec, seed, position, show_progress = args
    watcher = _StopFileWatcher(out / STOP_FILE)
    watcher.start()
    try:
        return seed, train_seed(learner_for(spec.agent), spec, seed, seed_dir(out, seed), show_progress=show_progress, position=position)
    finally:
        watcher.done.set()


def _run_parallel(out: pathlib.Path, spec: RunSpec, jobs: int, show_progress: bool,
                  address: str | None = None) -> list[SeedResult]:
    """Every seed a Ray task (a local Ray of ``jobs`` CPUs, or the cluster at ``address``). SIGINT/SIGTERM here
    write the stop file; each seed then checkpoints and reports itself interrupted."""
    stop_file = out / STOP_FILE
    stop_file.unlink(missing_ok=True)

    def forward(signum, _frame):
        mark_stop_requested()
        stop_file.touch()

    with ray_session(jobs, address):
        # after ray.init, which installs its own (aborting) SIGTERM handler in this process
        old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            # the workers' progress bars would not reach this terminal (Ray does not forward worker output here)
            tasks = [(out, spec, seed, k % jobs, False) for k, seed in enumerate(spec.seeds)]
            return map_tasks(_seed_task, tasks, jobs=jobs, address=address)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            stop_file.unlink(missing_ok=True)
