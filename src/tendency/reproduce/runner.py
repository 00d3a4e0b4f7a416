"""``tendency reproduce``: resolve the plan, check the directory, run the unfinished jobs under one progress
bar, then write the outputs (:func:`redraw`).

With ``jobs > 1`` the training runs train their seeds as that many Ray tasks and the evaluations run as Ray
tasks on a local Ray of that size (each evaluation one task, reporting its episodes through a Ray queue), as
everything else that fans out does (:mod:`tendency.fanout`).
"""
from __future__ import annotations

import datetime
import pathlib
import platform
import sys
from importlib import metadata
from typing import Any

from tendency.errors import ConfigError
from tendency.reproduce.jobs import run_job
from tendency.reproduce.plan import Job, Plan, Preset, Request, build_plan, model_path
from tendency.reproduce.workdir import is_finished, keep_model_summaries, load_plan, open_dir

PACKAGES = ("numpy", "torch", "stable-baselines3", "gymnasium", "highway-env", "casadi", "matplotlib", "pillow")


class StopForTest(KeyboardInterrupt):
    """``stop_after_jobs``: an interrupt in the middle of a job, simulated."""


def reproduce(request: Request, out: pathlib.Path, *, jobs: int = 1, preset: Preset | None = None,
              show_progress: bool = True, stop_after_jobs: int | None = None) -> dict[str, Any]:
    """Run (or continue) the reproduction ``request`` in ``out``; returns :func:`redraw`'s summary.

    ``preset`` replaces the named preset's budgets (tests). ``stop_after_jobs=k`` simulates an interrupt:
    after ``k`` jobs of this call the next one is stopped after its first episode (KeyboardInterrupt)."""
    if jobs < 1:
        raise ConfigError(f"--jobs: must be >= 1, got {jobs}")
    out = pathlib.Path(out)
    plan = build_plan(request, preset)
    header = {"command": request.command(out, jobs), "started": datetime.datetime.now().isoformat(timespec="seconds"),
              "versions": versions()}
    open_dir(out, plan, header)
    keep_model_summaries(out, plan)
    todo = [j for j in plan.jobs if not is_finished(out, j)]
    with _Progress(plan, todo, enabled=show_progress) as bar:
        if jobs == 1 or stop_after_jobs is not None:
            for k, job in enumerate(todo):
                stop = stop_after_jobs is not None and k >= stop_after_jobs
                bar.start(job)
                run_job(out, job, checkpoint=_checkpoint(plan, out, job),
                        on_unit=_stopping(bar.unit) if stop else bar.unit)
                bar.job_done(job)
        else:
            _run_parallel(plan, out, todo, jobs, bar)
    return redraw(out)


def redraw(out: pathlib.Path) -> dict[str, Any]:
    """Every output of a finished reproduction from its job directories: comparison.json / .md, figures,
    videos, report.html (``tendency plot DIR``)."""
    from tendency.reproduce import figures, report, results, video

    out = pathlib.Path(out)
    plan, header = load_plan(out)
    missing = [j.name for j in plan.jobs if not is_finished(out, j)]
    if missing:
        raise ConfigError(f"the reproduction in '{out}' is not finished ({len(missing)} of {len(plan.jobs)} jobs "
                          f"left, e.g. {missing[0]}); rerun its command: {header.get('command')}")
    comparison = results.write(out, plan)
    drawn = figures.draw_all(out, plan, comparison)
    clips = video.write_all(out, plan)
    page = report.write(out, plan, header, comparison, clips)
    return {"comparison": comparison, "figures": drawn, "videos": clips, "report": page}


def versions() -> dict[str, Any]:
    """Package versions, Python and the git revision of the source tree."""
    from tendency import __version__
    from tendency.learning.harness.run import versions as run_versions

    packages = {}
    for name in PACKAGES:
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    return {"tendency": __version__, "python": platform.python_version(), "git": run_versions().get("git"),
            "packages": packages}


def _stopping(on_unit):
    def stop(job: Job, done: int) -> None:
        on_unit(job, done)
        raise StopForTest(f"simulated interrupt in '{job.name}' after {done} of {job.units}")

    return stop


def _run_parallel(plan: Plan, out: pathlib.Path, todo: list[Job], jobs: int, bar: _Progress) -> None:
    """Training runs first, each with its seeds as Ray tasks; then every evaluation as one Ray task of a local
    Ray with ``jobs`` CPUs (:func:`tendency.fanout.ray_session`), its episodes reported through a Ray queue."""
    from tendency.fanout import ray_session

    for job in [j for j in todo if j.kind == "train"]:  # first, each with its seeds in parallel
        bar.start(job)
        run_job(out, job, on_unit=bar.unit, jobs=jobs)
        bar.job_done(job)
    evaluations = [j for j in todo if j.kind != "train"]
    if not evaluations:
        return
    with ray_session(jobs) as ray:
        from ray.util.queue import Empty, Queue

        events = Queue()
        remote = ray.remote(num_cpus=1, max_retries=0)(_worker)
        refs = {remote.remote(out, job, _checkpoint(plan, out, job), events): job for job in evaluations}
        pending = list(refs)
        try:
            while pending:
                # a timeout, so that progress shows and this process's signal handlers run while it waits
                done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
                while True:
                    try:
                        name, units = events.get_nowait()
                    except Empty:
                        break
                    bar.unit(plan.job(name), units)
                for ref in done:
                    ray.get(ref)  # a failed job fails the reproduction (finished jobs stay finished)
                    bar.job_done(refs[ref])
        except BaseException:  # Ctrl-C, SIGTERM or a failed job: the other jobs are not left running
            for ref in pending:
                ray.cancel(ref, force=True)
            raise


def _worker(out: pathlib.Path, job: Job, checkpoint: pathlib.Path | None, events) -> str:
    run_job(out, job, checkpoint=checkpoint, on_unit=lambda j, units: events.put((j.name, units)))
    return job.name


def _checkpoint(plan: Plan, out: pathlib.Path, job: Job) -> pathlib.Path | None:
    return model_path(plan, job.model, out) if job.model else None


class _Progress:
    """One bar over the whole reproduction, weighted by each job's estimated cost: the current job, its
    episodes (or seeds), all episodes done, elapsed and estimated time left."""

    def __init__(self, plan: Plan, todo: list[Job], *, enabled: bool) -> None:
        self.plan, self.todo = plan, todo
        self.done_units: dict[str, int] = {}
        self.total_units = sum(j.units for j in plan.jobs)
        self.finished_units = sum(j.units for j in plan.jobs if j not in todo)
        self.jobs_done = len(plan.jobs) - len(todo)
        self.enabled = enabled
        self.bar = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            from tqdm import tqdm

            total = sum(j.cost_s() for j in self.plan.jobs)
            initial = total - sum(j.cost_s() for j in self.todo)
            self.bar = tqdm(total=total, initial=initial, file=sys.stderr, dynamic_ncols=True, desc="reproduce",
                            bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed} elapsed, ~{remaining} left{postfix}")
            self._postfix()
        return self

    def __exit__(self, *exc) -> bool:
        if self.bar is not None:
            self.bar.close()
        return False

    def start(self, job: Job) -> None:
        if self.bar is not None:
            self.bar.set_description_str(f"{job.name} 0/{job.units}")

    def unit(self, job: Job, done: int) -> None:
        before = self.done_units.get(job.name, 0)
        self.done_units[job.name] = done
        if self.bar is not None:
            self.bar.set_description_str(f"{job.name} {done}/{job.units}", refresh=False)
            # clamped: a job's estimated cost is not its measured one, and tqdm warns when the bar runs past its total
            step = job.cost_s() * (done - before) / max(job.units, 1)
            self.bar.update(max(min(step, self.bar.total - self.bar.n), -self.bar.n))
            self._postfix()

    def job_done(self, job: Job) -> None:
        self.unit(job, job.units)
        self.jobs_done += 1
        if self.bar is not None:
            self._postfix()

    def _postfix(self) -> None:
        done = self.finished_units + sum(self.done_units.values())
        self.bar.set_postfix_str(f"jobs {self.jobs_done}/{len(self.plan.jobs)}, episodes/seeds "
                                 f"{done}/{self.total_units}")
