"""The base of the training environments (the tendency's :class:`~tendency.learning.env.TendencyEnv`, the
end-to-end baseline's :class:`~tendency.e2e.env.EndToEndEnv`), as highway-env's ``AbstractEnv`` is of its
environments: the episode-seed schedule, the episode's running totals and summary, and the episode logs live
here; a subclass supplies its observation, action and reward through hooks.

Seeds: ``reset(seed=k)`` restarts the schedule ``SeedSequence([k, seed_stream, episode])``, ``reset()`` takes
the next one; an explicit ``seed_schedule`` (cycled) replaces it. Streams differ per learner and from the
evaluation seeds of :func:`tendency.episodes.episode_seeds`, so training never drives the evaluation traffic.
``seed_schedule``, ``_base_seed`` and ``_episode_index`` are part of an env's saved state
(:mod:`tendency.env_state`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from tendency.episodes import EpisodeLog, end_reason
from tendency.perception.scene import SPEED


@dataclass
class EpisodeTotals:
    """Running totals of the current episode; a subclass adds its learner's own."""

    seed: int
    started: float = field(default_factory=time.perf_counter)
    steps: int = 0
    ret: float = 0.0
    speed_sum: float = 0.0
    fallbacks: int = 0
    emergency_steps: int = 0
    min_gap_m: float = math.inf
    collided: bool = False


class TrainingEnv(gym.Env):
    """A gymnasium env around a scenario env (``driving_env``) that a learner trains on.

    Hooks: :meth:`_new_totals` (the episode's totals object), :meth:`_on_reset` (after the scenario's reset:
    reset the agent or controller, observe), :meth:`_reset_info`, :meth:`_reward_summary` and
    :meth:`_extra_summary` (the learner's entries of the episode summary). A subclass's ``step`` calls
    :meth:`_account` with each step's scene, reward and the scenario's ``info``, and :meth:`_episode_end` on
    the last step.
    """

    metadata = {"render_modes": []}
    seed_stream: int  # second word of the SeedSequence

    def __init__(self, driving_env: gym.Env, *, seed_schedule: list[int] | None = None, record: bool = False,
                 keep_traffic: bool = True) -> None:
        """:param driving_env: a scenario env (:func:`tendency.scenarios.make_scenario`)
        :param seed_schedule: explicit episode seeds (episode ``k`` uses ``seed_schedule[k]``, cycling)
        :param record: keep an :class:`~tendency.episodes.EpisodeLog` of every finished episode in
            :attr:`episode_logs` (the content :func:`~tendency.evaluation.rollout.run_episode` writes)
        :param keep_traffic: whether those logs hold the traffic's states too
        """
        self.driving_env = driving_env
        self.seed_schedule = list(seed_schedule) if seed_schedule is not None else None
        self.record, self.keep_traffic = record, keep_traffic
        self.episode_logs: list[EpisodeLog] = []
        self._base_seed: int | None = None
        self._episode_index = 0
        self._ep: EpisodeTotals | None = None
        self._log: EpisodeLog | None = None
        self._obs: np.ndarray | None = None

    # --- gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        ep_seed = self.next_episode_seed(seed)
        self._start_episode(ep_seed)
        return self._obs.copy(), {"episode_seed": ep_seed, **self._reset_info()}

    # --- hooks -------------------------------------------------------------------------------------
    def _new_totals(self, ep_seed: int) -> EpisodeTotals:
        return EpisodeTotals(seed=ep_seed)

    def _on_reset(self) -> None:
        """After the scenario's reset and the new totals: reset what drives, observe (sets ``_obs``)."""
        raise NotImplementedError

    def _reset_info(self) -> dict[str, Any]:
        return {}

    def _reward_summary(self, ep: EpisodeTotals) -> dict[str, float]:
        """The episode's reward terms, summed (``reward_*`` entries of the summary)."""
        return {}

    def _extra_summary(self, ep: EpisodeTotals, n: int) -> dict[str, float]:
        """The learner's own means over the episode's ``n`` steps, after ``mean_speed_mps``."""
        return {}

    # --- shared bookkeeping ------------------------------------------------------------------------
    def _start_episode(self, ep_seed: int) -> None:
        self.driving_env.reset(seed=ep_seed)
        self._ep = self._new_totals(ep_seed)
        self._log = self.new_episode_log(ep_seed)
        self._on_reset()

    def _account(self, scene, reward: float, env_info: dict[str, Any]) -> EpisodeTotals:
        """Add one step (``scene``: the one the step acted on) to the episode's totals; returns them."""
        ep = self._ep
        ep.steps += 1
        ep.ret += reward
        ep.speed_sum += float(scene.ego[SPEED])
        ep.min_gap_m = min(ep.min_gap_m, float(env_info.get("min_gap_m", math.inf)))
        ep.collided |= bool(env_info.get("collided", False))
        return ep

    def _episode_end(self, info: dict[str, Any], env_info: dict[str, Any], truncated: bool) -> None:
        """On the episode's last step: close its log and put SB3's ``episode`` and our summary in ``info``."""
        ep = self._ep
        info["episode"] = {"r": ep.ret, "l": ep.steps, "t": round(time.perf_counter() - ep.started, 6)}
        info["episode_summary"] = self._summary(env_info, truncated)

    def _summary(self, info: dict[str, Any], truncated: bool) -> dict[str, Any]:
        """One row of ``episodes.csv``."""
        ep = self._ep
        reason = end_reason(info, truncated)
        self.close_episode_log(info, truncated, ep.collided)
        n = max(ep.steps, 1)
        return {
            "seed": ep.seed,
            "steps": ep.steps,
            "return": ep.ret,
            **self._reward_summary(ep),
            "mean_speed_mps": ep.speed_sum / n,
            **self._extra_summary(ep, n),
            "collided": ep.collided,
            "off_road": bool(info.get("off_road", False)),
            "completed": bool(info.get("completed", False)),
            "end_reason": reason,
            "fallbacks": ep.fallbacks,
            "emergency_steps": ep.emergency_steps,
            "min_gap_m": ep.min_gap_m,
        }

    # --- seeds and logs ----------------------------------------------------------------------------
    def next_episode_seed(self, seed: int | None) -> int:
        """The seed of the episode that starts now (``seed``: the one ``reset`` was given)."""
        if seed is not None:
            self._base_seed, self._episode_index = int(seed), 0
        elif self._base_seed is None:
            self._base_seed = int(self.np_random.integers(2**31 - 1))
        ep_seed = self.episode_seed(self._episode_index)
        self._episode_index += 1
        return ep_seed

    def episode_seed(self, index: int) -> int:
        if self.seed_schedule:
            return int(self.seed_schedule[index % len(self.seed_schedule)])
        seq = np.random.SeedSequence([self._base_seed or 0, self.seed_stream, index])
        return int(seq.generate_state(1, dtype=np.uint32)[0])

    def new_episode_log(self, ep_seed: int) -> EpisodeLog | None:
        """The log of the episode that starts now, if the env records (``record``), else None."""
        if not self.record:
            return None
        lanes = self.driving_env.unwrapped.lane_map
        return EpisodeLog(seed=ep_seed, n_lanes=lanes.n_lanes, lane_width=lanes.lane_width)

    def close_episode_log(self, info: dict, truncated: bool, collided: bool) -> None:
        """Finish the current episode's log (if recording) and keep it in :attr:`episode_logs`."""
        if self._log is not None:
            self._log.finish(info, truncated)
            self._log.collided = collided  # any contact during the episode, not only on its last step
            self.episode_logs.append(self._log)
