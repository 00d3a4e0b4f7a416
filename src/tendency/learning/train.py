"""SAC training through the planner (stable-baselines3), with resumable checkpoints: the names callers use.

Where things live (under ``tendency.learning``):

- the method: ``config`` (settings), ``features`` (``s^eps``), ``reward``, ``env`` (the tendency env), ``policy``
  (a trained network as a tendency source), ``analysis``;
- ``harness/``: what every learner shares, as stable-baselines3's ``common/`` — ``run`` (:class:`RunSpec`, the run
  directory), ``loop`` (one seed's ``learn``) and its ``callback`` and ``progress``, ``checkpoint`` and
  ``seed_checkpoint`` (resume safety), ``sb3_logging``, ``signals``, ``summary`` (episodes.csv, the learning
  curve), ``sac`` (SAC helpers), ``protocols`` (what a learner provides);
- ``learners/``: the registry by ``--agent`` and each learner: ``tendency`` (this method), ``e2e`` (the baseline);
- ``parallel``: every seed of a run, sequentially or as Ray tasks; this module: the entry points.
"""
from __future__ import annotations

import pathlib
from typing import Any

from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.harness import loop
from tendency.learning.harness.loop import configure_torch
from tendency.learning.harness.run import RunSpec, load_run, resolve_run, seed_dir, start_run, with_steps
from tendency.learning.harness.sac import make_sac, read_weights
from tendency.learning.harness.seed_checkpoint import check_seed_checkpoint, checkpoint_meta, restore_rng, rng_state
from tendency.learning.harness.signals import Interrupted, request_stop
from tendency.learning.harness.summary import SUMMARY, training_summary, write_run_curve
from tendency.learning.learners import learner_for
from tendency.learning.parallel import run_seeds
from tendency.learning.learners.tendency import TendencyLearner

__all__ = ["SUMMARY", "Interrupted", "RunSpec", "build_env", "checkpoint_meta", "configure_torch", "learner_for",
           "load_run", "make_sac", "request_stop", "resolve_run", "restore_rng", "rng_state", "run_seeds",
           "start_run", "train_seed", "training_summary", "validate_resume", "with_steps", "write_run_curve"]


def build_env(spec: RunSpec, *, record: bool = False, seed_schedule: list[int] | None = None):
    """The tendency env of a run (see :meth:`TendencyLearner.build_env`)."""
    return TendencyLearner().build_env(spec, record=record, seed_schedule=seed_schedule)


def train_seed(spec: RunSpec, seed: int, out: pathlib.Path, **options: Any) -> dict[str, Any] | None:
    """Train (or resume) one seed of ``spec`` in ``out`` (its seed directory) with the learner ``spec.agent``
    names; options as :func:`tendency.learning.harness.loop.train_seed`'s."""
    return loop.train_seed(learner_for(spec.agent), spec, seed, out, **options)


def validate_resume(out: pathlib.Path, spec: RunSpec) -> None:
    """Before resuming anything: every existing checkpoint must be readable and match the run."""
    names = learner_for(spec.agent).observation_names(spec)
    for seed in spec.seeds:
        path = seed_dir(out, seed) / ckpt.FILENAME
        if path.exists():  # every member read (nothing unpickled), so a bad one stops the run before it starts
            state = ckpt.read_checkpoint(path)
            read_weights(state.model.weights, f"checkpoint '{path}'")
            check_seed_checkpoint(state.meta, spec=spec, seed=seed, observation_names=names, path=path)
