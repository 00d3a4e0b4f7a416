"""Saving and restoring one seed's training state (the file format itself: ``checkpoint.py``).

Resume safety. A checkpoint is taken at the start of a rollout, when step ``t`` is fully done (transition
stored, gradient step taken) and nothing of step ``t + 1`` has happened; it holds everything that evolves
(networks, optimisers, replay buffer, all RNG states, the env mid-episode with e.g. the planner's warm
start), so a resumed run repeats the uninterrupted one exactly (torch deterministic, one thread).
"""
from __future__ import annotations

import pathlib
import random
from typing import Any

import numpy as np

from tendency.config import to_dict
from tendency.errors import ConfigError
from tendency.learning import checkpoint as ckpt
from tendency.learning.learners import Learner
from tendency.learning.progress import TrainingProgress
from tendency.learning.run import RunSpec, versions


def checkpoint_meta(spec: RunSpec, seed: int, step: int, feature_names: tuple[str, ...]) -> dict[str, Any]:
    return {
        "agent": spec.agent,
        "scenario": spec.scenario,
        "variant": spec.variant,
        "seed": seed,
        "step": step,
        "total_steps": spec.total_steps,
        "n_lanes": spec.scenario_config.n_lanes,
        "feature_names": list(feature_names),
        "features": to_dict(spec.learning.features),
        "learning": to_dict(spec.learning),
        "scenario_config": spec.scenario_config.to_dict(),
        "planner_config": to_dict(spec.planner_config),
        "versions": versions(),
    }


def check_seed_checkpoint(meta: dict[str, Any], *, spec: RunSpec, seed: int, observation_names: tuple[str, ...],
                          path: pathlib.Path) -> None:
    """Refuse a checkpoint of another agent, scenario, feature set or seed than this run's (one line)."""
    ckpt.check_trained_by(meta, spec.agent, path)
    ckpt.check_compatible(meta, scenario=spec.scenario, n_lanes=spec.scenario_config.n_lanes,
                          feature_names=observation_names, path=path)
    if meta.get("seed") != seed:
        raise ConfigError(f"checkpoint '{path}' belongs to seed {meta.get('seed')}, not {seed}")


def save_seed(path: pathlib.Path, *, spec: RunSpec, seed: int, model, env, progress: TrainingProgress,
              observation_names: tuple[str, ...]) -> None:
    ckpt.write_checkpoint(
        path, meta=checkpoint_meta(spec, seed, progress.step, observation_names),
        model=ckpt.to_bytes(model.save), replay_buffer=ckpt.to_bytes(model.save_replay_buffer),
        env_state=env.get_state(), rng=rng_state(model), progress=progress.to_dict())


def restore_seed(path: pathlib.Path, *, learner: Learner, spec: RunSpec, seed: int, env, vec_env
                 ) -> tuple[Any, TrainingProgress]:
    """The model and progress saved in ``path``, with ``env`` and every RNG back where they were."""
    import io

    state = ckpt.read_checkpoint(path)
    check_seed_checkpoint(state.meta, spec=spec, seed=seed, observation_names=learner.observation_names(spec),
                          path=path)
    model = learner.load_model(state.model, vec_env)
    model.load_replay_buffer(io.BytesIO(state.replay_buffer))
    env.set_state(state.env_state)
    restore_rng(model, state.rng)
    vec_env._reset_seeds()  # loading re-seeded the vec env; the restored env continues its own schedule
    return model, TrainingProgress.from_dict(state.progress, learner.totals_type)


def rng_state(model) -> dict[str, Any]:
    import torch

    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "action_space": model.action_space.np_random.bit_generator.state}


def restore_rng(model, state: dict[str, Any]) -> None:
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    model.action_space.np_random.bit_generator.state = state["action_space"]
