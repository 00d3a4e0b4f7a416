"""SAC training through the planner (stable-baselines3), with resumable checkpoints: the names callers use.

Where things live (all under ``tendency.learning``):

- ``run``:              :class:`RunSpec`, resolve / start / load / resume-check a run, the run directory layout;
- ``learners``:         the learner registry by ``--agent`` and the interface a learner implements;
- ``tendency_learner``: the tendency learner: its env, SAC, and what it logs per step;
- ``loop``:             one seed's ``learn`` loop (shared); ``callback``: the SB3 callback; ``progress``: its state;
- ``seed_checkpoint``:  saving / restoring one seed (resume safety); ``sb3_logging``: resumable CSV/TensorBoard;
- ``signals``:          SIGINT/SIGTERM; ``summary``: episodes.csv, training_summary.json, the learning curve;
- ``parallel``:         every seed of a run, sequentially or as Ray tasks.
"""
from __future__ import annotations

from tendency.learning.learners import learner_for
from tendency.learning.loop import configure_torch, train_seed
from tendency.learning.parallel import run_seeds
from tendency.learning.run import RunSpec, load_run, resolve_run, start_run, with_steps
from tendency.learning.sac import make_sac
from tendency.learning.seed_checkpoint import checkpoint_meta, restore_rng, rng_state, validate_resume
from tendency.learning.signals import Interrupted, request_stop
from tendency.learning.summary import SUMMARY, training_summary, write_run_curve

__all__ = ["SUMMARY", "Interrupted", "RunSpec", "build_env", "checkpoint_meta", "configure_torch", "learner_for",
           "load_run", "make_sac", "request_stop", "resolve_run", "restore_rng", "rng_state", "run_seeds",
           "start_run", "train_seed", "training_summary", "validate_resume", "with_steps", "write_run_curve"]


def build_env(spec: RunSpec, *, record: bool = False, seed_schedule: list[int] | None = None):
    """The tendency env of a run (see :meth:`TendencyLearner.build_env`)."""
    from tendency.learning.tendency_learner import TendencyLearner

    return TendencyLearner().build_env(spec, record=record, seed_schedule=seed_schedule)
