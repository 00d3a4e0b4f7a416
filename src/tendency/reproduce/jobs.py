"""Running one job of a plan with the functions behind ``tendency train`` and ``tendency evaluate``.

Every evaluation runs with one torch thread, whichever process it is in, so that the learned policies'
actions (and therefore every number) do not depend on whether a job ran after a training run (which sets
one thread) or in a fresh process after a resume.
"""
from __future__ import annotations

import pathlib
import shutil
from typing import Callable

from tendency.errors import TendencyError
from tendency.reproduce.plan import AGENTS, Job
from tendency.reproduce.workdir import job_dir

OnUnit = Callable[[Job, int], None]  # (job, units done so far in it): an episode or a training seed


class TrainingInterrupted(TendencyError):
    """A training job stopped on a signal; its checkpoints are on disk and a rerun resumes it."""


def run_job(root: pathlib.Path, job: Job, *, checkpoint: pathlib.Path | None = None, on_unit: OnUnit | None = None,
            jobs: int = 1) -> None:
    """Run ``job`` into ``root/jobs/NAME`` (the caller checked it is not finished); an evaluation of a trained
    model drives with ``checkpoint`` (:func:`~tendency.reproduce.plan.model_path`, resolved by the caller, so
    that a worker process needs nothing but its arguments)."""
    out = job_dir(root, job)
    if job.kind == "train":
        _train(job, out, jobs=jobs)
        if on_unit:
            on_unit(job, job.units)
        return
    if out.exists():  # half-written: its episodes are redone from the first
        shutil.rmtree(out)
    _evaluate(job, out, checkpoint, on_unit)


def _evaluate(job: Job, out: pathlib.Path, checkpoint: pathlib.Path | None, on_unit: OnUnit | None) -> dict:
    import torch

    from tendency.evaluation.agents import AgentFlags, evaluation_agent
    from tendency.evaluation.runner import evaluate
    from tendency.scenarios import make_scenario

    torch.set_num_threads(1)
    kind = AGENTS[job.agent]
    flags = AgentFlags(agent=kind.agent, tendency=kind.tendency, checkpoint=checkpoint, seed=job.seed)
    sections = {"scenario": {"n_traffic": job.n_traffic}} if job.n_traffic is not None else {}
    setup = evaluation_agent(flags, scenario=job.scenario, variant=job.variant, duration_s=job.duration_s,
                             sections=sections)
    config = setup.scenario_config
    return evaluate(agent=setup.agent, env=make_scenario(job.scenario, config.variant, config=config),
                    scenario_config=config, planner_config=setup.planner_config, episodes=job.episodes,
                    seed=job.seed, out=out, extra_config={**setup.config_entries(), "reproduce_job": job.name},
                    on_episode=(lambda k, _ep: on_unit(job, k + 1)) if on_unit else None,
                    final_entries=setup.metrics_entries)


def _train(job: Job, out: pathlib.Path, *, jobs: int) -> None:
    from tendency.learning import train as training

    if (out / "config.yaml").is_file():  # started before: continue from its checkpoints
        spec = training.load_run(out)
        training.validate_resume(out, spec)
    else:
        if out.exists():
            shutil.rmtree(out)
        spec = training.resolve_run(scenario=job.scenario, variant=job.variant, steps=job.steps, seeds=job.seeds,
                                    overrides=job.overrides, agent=job.agent)
        training.start_run(out, spec)
    result = training.run_seeds(out, spec, jobs=jobs)
    if result["interrupted"]:
        raise TrainingInterrupted(f"training job '{job.name}' interrupted; its checkpoints are saved")
