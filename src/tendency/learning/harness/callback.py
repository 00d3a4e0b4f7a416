"""The SB3 callback of a training seed: bookkeeping, log rows, progress bar, checkpoints and stops.

What is counted per step is the learner's (:class:`~tendency.learning.harness.protocols.StepAccounting`); the
episodes, safety counters, the timing and everything at the step boundaries are shared.
"""
from __future__ import annotations

import math
import pathlib
import sys
import time

from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.harness.protocols import StepAccounting
from tendency.learning.harness.progress import TrainingProgress
from tendency.learning.harness.run import RunSpec
from tendency.learning.harness.seed_checkpoint import save_seed
from tendency.learning.harness.signals import Interrupted, stop_requested
from tendency.learning.harness.summary import write_episodes_csv


def relabel_last_transitions(buffer, corrections) -> None:
    """Add ``corrections[k]`` to the reward of the ``k``-th of the buffer's last ``len(corrections)``
    transitions (one env): rewards an env can only compute once its episode has ended (the hindsight rule of
    ``r_dt``, ``tendency.learning.hindsight``), delivered in ``info["reward_relabel"]`` on the episode's last
    step. A checkpoint is taken at rollout starts, after this, so it never holds an episode half relabelled."""
    import numpy as np

    corrections = np.asarray(corrections, dtype=np.float32).reshape(-1)
    n = corrections.shape[0]
    if n == 0:
        return
    if n > buffer.size():
        raise RuntimeError(f"{n} reward corrections for a buffer of {buffer.size()} transitions")
    rows = (buffer.pos - n + np.arange(n)) % buffer.buffer_size
    buffer.rewards[rows, 0] += corrections


class TrainingCallback(BaseCallback):
    """Log every ``log_every`` and checkpoint every ``checkpoint_every`` steps, at rollout starts (step
    boundaries, see ``seed_checkpoint``); on a stop request (or at ``stop_after``, tests) checkpoint and raise
    :class:`Interrupted`."""

    def __init__(self, *, spec: RunSpec, seed: int, seed_dir: pathlib.Path, env, progress: TrainingProgress,
                 accounting: StepAccounting, observation_names: tuple[str, ...], show_progress: bool = True,
                 position: int = 0, stop_after: int | None = None) -> None:
        super().__init__(verbose=0)
        self.spec, self.seed, self.seed_dir, self.env = spec, seed, seed_dir, env
        self.progress, self.accounting, self.observation_names = progress, accounting, observation_names
        self.show_progress, self.position, self.stop_after = show_progress, position, stop_after
        self.bar: tqdm | None = None
        self._relabel = None  # an ended episode's reward corrections, for its transitions once stored
        self._session_start = time.perf_counter()
        self._wall_at_start = progress.wall_time_s
        self._start_interval()

    def _start_interval(self) -> None:
        self.interval_steps = 0
        self.interval_min_gap = math.inf
        self.interval_start = time.perf_counter()

    def wall(self) -> float:
        """Training time over every session of this seed [s]."""
        return self._wall_at_start + time.perf_counter() - self._session_start

    # --- SB3 hooks ---------------------------------------------------------------------------------
    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.spec.total_steps, initial=self.num_timesteps, desc=f"seed {self.seed}",
                        unit="step", file=sys.stderr, disable=not self.show_progress, position=self.position,
                        leave=True, dynamic_ncols=True, mininterval=0.5)

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        self.accounting.on_step(info)
        gap = float(info.get("min_gap_m", math.inf))
        self.progress.note_gap(gap)
        self.interval_min_gap = min(self.interval_min_gap, gap)
        self.interval_steps += 1
        if info.get("reward_relabel") is not None:
            self._relabel = info["reward_relabel"]
        summary = info.get("episode_summary")
        if summary is not None:
            self.progress.add_episode(int(self.num_timesteps), summary)
        if self.bar is not None:
            self.bar.update(1)
            if self.num_timesteps % 10 == 0 or summary is not None:
                self.bar.set_postfix_str(self._postfix(), refresh=False)
        return True

    def _on_rollout_start(self) -> None:
        step = self.model.num_timesteps
        p, t = self.progress, self.spec.learning.training
        if step > p.last_logged and step % t.log_every == 0:
            self.log_now()
        if step > p.last_saved and step % t.checkpoint_every == 0:
            self.save()
        if stop_requested() or (self.stop_after is not None and step >= self.stop_after):
            if step > p.last_saved:
                self.save()
            raise Interrupted(step)

    def _on_rollout_end(self) -> None:
        # SB3 stores a step's transition after _on_step: the episode's last one is in the buffer only now
        if self._relabel is not None:
            relabel_last_transitions(self.model.replay_buffer, self._relabel)
            self._relabel = None

    def _on_training_end(self) -> None:
        self.close_bar()

    # --- log rows, checkpoints ---------------------------------------------------------------------
    def _postfix(self) -> str:
        shared = f"ret {self.progress.last_return:.1f} | coll {self.progress.collisions}"
        own = self.accounting.postfix()
        return f"{shared} | {own}" if own else shared

    def log_now(self) -> None:
        """One progress.csv row / TensorBoard point: the learner's interval metrics and the shared ones."""
        p, lg = self.progress, self.logger
        self.accounting.record(lg)
        if p.episodes:
            lg.record("rollout/ep_return_last", p.last_return)
        lg.record("safety/collisions", p.collisions)
        if math.isfinite(self.interval_min_gap):
            lg.record("safety/min_gap_m", self.interval_min_gap)
        lg.record("time/steps_per_s", self.interval_steps / max(time.perf_counter() - self.interval_start, 1e-9))
        lg.record("time/wall_time_s", self.wall())
        self.model.dump_logs()
        p.last_logged = int(self.model.num_timesteps)
        self._start_interval()

    def save(self) -> None:
        p = self.progress
        p.step = p.last_saved = int(self.model.num_timesteps)
        p.wall_time_s = self.wall()
        save_seed(self.seed_dir / ckpt.FILENAME, spec=self.spec, seed=self.seed, model=self.model, env=self.env,
                  progress=p, observation_names=self.observation_names)
        write_episodes_csv(self.seed_dir, p.episodes)

    def finish(self) -> None:
        """After ``learn`` reached the step budget: the last log row and checkpoint, if not written yet."""
        if self.model.num_timesteps > self.progress.last_logged:
            self.log_now()
        if self.model.num_timesteps > self.progress.last_saved:
            self.save()

    def close_bar(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
