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
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.harness.protocols import Learner
from tendency.learning.harness.progress import TrainingProgress
from tendency.learning.harness.run import RunSpec, versions
from tendency.learning.harness.sac import describe_sac, replay_buffer_arrays, restore_replay_buffer, sac_weights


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
        model=ckpt.SavedModel(describe_sac(model), sac_weights(model)), replay_buffer=replay_buffer_arrays(model),
        env_state=env.get_state(), rng=rng_state(model), progress=progress.to_dict())


def restore_seed(path: pathlib.Path, *, learner: Learner, spec: RunSpec, seed: int, env, vec_env
                 ) -> tuple[Any, TrainingProgress]:
    """The model and progress saved in ``path``, with ``env`` and every RNG back where they were."""
    state = ckpt.read_checkpoint(path)
    check_seed_checkpoint(state.meta, spec=spec, seed=seed, observation_names=learner.observation_names(spec),
                          path=path)
    model = learner.load_model(state.model, vec_env, where=f"checkpoint '{path}'")
    restore_replay_buffer(model, state.replay_buffer, state.replay_buffer_info, f"checkpoint '{path}'")
    try:
        env.set_state(state.env_state)
    except ConfigError as exc:
        raise ConfigError(f"checkpoint '{path}' env_state.json: {exc}") from None
    restore_rng(model, state.rng, where=f"checkpoint '{path}' rng.json")
    vec_env._reset_seeds()  # loading re-seeded the vec env; the restored env continues its own schedule
    return model, TrainingProgress.from_dict(state.progress, learner.totals_type)


def rng_state(model) -> dict[str, Any]:
    """Every RNG training draws from, as JSON: Python's ``random``, NumPy's global and torch's CPU generator
    (their state words as integer lists) and the action space's generator (its bit generator's state)."""
    import torch

    version, words, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"python": [version, list(words), gauss],
            "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
            "torch": torch.get_rng_state().tolist(),
            "action_space": model.action_space.np_random.bit_generator.state}


def restore_rng(model, state: dict[str, Any], where: str = "rng state") -> None:
    import torch

    try:
        version, words, gauss = state["python"]
        name, keys, pos, has_gauss, cached = state["numpy"]
        python = (int(version), tuple(int(w) for w in words), None if gauss is None else float(gauss))
        numpy = (str(name), np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss), float(cached))
        torch_state = torch.tensor(state["torch"], dtype=torch.uint8)
        action_space = state["action_space"]
        random.setstate(python)
        np.random.set_state(numpy)
        torch.set_rng_state(torch_state)
        model.action_space.np_random.bit_generator.state = action_space
    except (KeyError, TypeError, ValueError, RuntimeError, OverflowError) as exc:
        raise ConfigError(f"{where}: unusable RNG state ({type(exc).__name__}: {exc})") from None
