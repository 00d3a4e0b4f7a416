"""Every seed of a run, one after another or in ``--jobs`` processes, then the run's learning curve.

Signals: in the main process SIGINT/SIGTERM are forwarded to every worker, each of which finishes its
step, checkpoints and reports itself interrupted (``signals.py``).
"""
from __future__ import annotations

import os
import pathlib
import signal
from typing import Any

from tendency.learning.loop import train_seed
from tendency.learning.run import RunSpec, seed_dir
from tendency.learning.signals import StopSignals, install_stop_handlers, mark_stop_requested, stop_requested
from tendency.learning.summary import write_run_curve

SeedResult = tuple[int, dict[str, Any] | None]  # (seed, its summary or None if it was interrupted)


def run_seeds(out: pathlib.Path, spec: RunSpec, *, jobs: int = 1, show_progress: bool = True) -> dict[str, Any]:
    """Train every seed of ``spec`` under ``out`` (sequentially, or ``jobs`` processes), then write the
    learning curve. Returns ``{"summaries": {seed: summary}, "interrupted": [seeds]}``."""
    if jobs <= 1 or len(spec.seeds) == 1:
        results = _run_sequential(out, spec, show_progress)
    else:
        results = _run_parallel(out, spec, jobs, show_progress)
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
            results.append((seed, train_seed(spec, seed, seed_dir(out, seed), show_progress=show_progress)))
    return results


def _seed_worker(args) -> SeedResult:
    out, spec, seed, position, show_progress = args
    install_stop_handlers()
    return seed, train_seed(spec, seed, seed_dir(out, seed), show_progress=show_progress, position=position)


def _run_parallel(out: pathlib.Path, spec: RunSpec, jobs: int, show_progress: bool) -> list[SeedResult]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        def forward(signum, _frame):
            mark_stop_requested()
            for proc in list(getattr(pool, "_processes", {}).values()):
                try:
                    os.kill(proc.pid, signum)
                except OSError:
                    pass

        old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            futures = [pool.submit(_seed_worker, (out, spec, seed, k % jobs, show_progress))
                       for k, seed in enumerate(spec.seeds)]
            return [fut.result() for fut in futures]
        finally:
            for s, h in old.items():
                signal.signal(s, h)
