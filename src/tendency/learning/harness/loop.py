"""Train (or resume) one seed of a run: the SB3 ``learn`` loop every learner shares."""
from __future__ import annotations

import json
import logging
import pathlib
from typing import Any

from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.config import LearningConfig
from tendency.learning.harness.protocols import Learner
from tendency.learning.harness.progress import TrainingProgress
from tendency.learning.harness.run import RunSpec
from tendency.learning.harness.signals import Interrupted, StopSignals
from tendency.learning.harness.summary import SUMMARY, training_summary, write_json_atomic
from tendency.learning.harness.callback import TrainingCallback
from tendency.learning.harness.sb3_logging import make_logger
from tendency.learning.harness.seed_checkpoint import restore_seed

log = logging.getLogger(__name__)


def train_seed(learner: Learner, spec: RunSpec, seed: int, seed_dir: pathlib.Path, *, show_progress: bool = True,
               position: int = 0, stop_after: int | None = None) -> dict[str, Any] | None:
    """Train (or resume) one seed of ``learner`` (the one ``spec.agent`` names) to ``spec.total_steps``. Returns
    its summary, or None if it was interrupted (a checkpoint is on disk). ``stop_after`` simulates a signal at
    that step (tests)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    configure_torch(spec.learning)
    seed_dir.mkdir(parents=True, exist_ok=True)
    env = learner.build_env(spec)
    vec = DummyVecEnv([lambda: env])
    path = seed_dir / ckpt.FILENAME
    fresh = not path.exists()
    if fresh:
        model = learner.make_model(vec, spec, seed)
        progress = TrainingProgress(totals=learner.totals_type())
    else:
        model, progress = restore_seed(path, learner=learner, spec=spec, seed=seed, env=env, vec_env=vec)
    if progress.step >= spec.total_steps and (seed_dir / SUMMARY).exists():
        return json.loads((seed_dir / SUMMARY).read_text())
    model.set_logger(make_logger(seed_dir, None if fresh else progress.step))
    accounting = learner.accounting(progress.totals)
    callback = TrainingCallback(spec=spec, seed=seed, seed_dir=seed_dir, env=env, progress=progress,
                                accounting=accounting, observation_names=learner.observation_names(spec),
                                show_progress=show_progress, position=position, stop_after=stop_after)
    remaining = spec.total_steps - model.num_timesteps
    try:
        with StopSignals():
            if remaining > 0:
                model.learn(total_timesteps=remaining, callback=callback, log_interval=None,
                            reset_num_timesteps=fresh, progress_bar=False)
    except Interrupted as exc:
        callback.close_bar()
        log.info("seed %d interrupted at step %d; checkpoint in %s", seed, exc.step, path)
        model.logger.close()
        return None
    except BaseException:
        callback.close_bar()
        raise
    if remaining > 0:  # otherwise the checkpoint already holds the last step, logged
        callback.finish()
    model.logger.close()
    summary = training_summary(spec, seed, progress, accounting)
    write_json_atomic(seed_dir / SUMMARY, summary)
    return summary


def configure_torch(learning: LearningConfig) -> None:
    import torch

    torch.set_num_threads(learning.training.torch_threads)
    if learning.training.deterministic:
        torch.use_deterministic_algorithms(True)
