"""``EndToEndEnv``: the SAC end-to-end baseline's environment (``sac-e2e``): no planner, no safety layer.

Action ``[u_d, u_a]`` in ``[-1, 1]^2`` -> ``[d_s, a_x]`` (:class:`~tendency.e2e.config.E2EConfig`) -> a
quintic local trajectory from the current state -> PID plant inputs -> one step of the scenario env through
:meth:`~tendency.scenarios.env.DrivingEnv.step_plant`. The trajectory is re-planned every step (receding).
Observation: :mod:`tendency.e2e.controller`. Collisions and road departures are not prevented: they end the
episode with a penalty and are part of the baseline's result.

Reward per step (weights in :class:`~tendency.e2e.config.E2EConfig`), ``r = r_speed + r_comfort + r_lane +
r_collision + r_off_road``:

- ``r_speed = speed_weight * v / v_max`` (``v`` after the step);
- ``r_comfort = -jerk_weight * min((jerk / jerk_scale)^2, 1) - steer_rate_weight * min((steer_rate /
  steer_rate_scale)^2, 1)``, ``jerk = (a_k - a_{k-1}) / dt`` of the plant acceleration [m/s^3] and
  ``steer_rate = (delta_k - delta_{k-1}) / dt`` of the plant steering angle [rad/s] (both 0 before the
  first step of an episode); each term lies in ``[-weight, 0]``;
- ``r_lane = -lane_centre_weight * min((distance to the nearest lane centre / (lane_width / 2))^2, 1)``
  (default weight 0: off);
- ``r_collision = -collision_penalty`` on a step that ends in contact (the episode then ends unless the
  scenario keeps going through collisions);
- ``r_off_road = -off_road_penalty`` on the step that leaves the road (the episode ends).

Episode seeds as in :class:`~tendency.learning.env.TendencyEnv`: ``reset(seed=k)`` restarts a schedule
``SeedSequence([k, 2, episode])`` (stream 2: disjoint from the tendency learner's stream 1 and from the
evaluation seeds); ``reset()`` takes the next one; ``seed_schedule`` fixes them explicitly.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from tendency.e2e.config import E2EConfig
from tendency.e2e.controller import E2EController
from tendency.env_state import decode_plain, encode_plain, read_state, restore_schedule, schedule_state
from tendency.errors import ConfigError
from tendency.training_env import EpisodeTotals, TrainingEnv
from tendency.perception.scene import D, SPEED

E2E_SEED_STREAM = 2  # second word of the end-to-end baseline's training episodes' SeedSequence
STATE_KIND = "e2e-env-state-1"  # get_state's JSON
REWARD_TERMS = ("speed", "comfort", "lane", "collision", "off_road")


@dataclass
class _Episode(EpisodeTotals):
    """Running totals of the current episode: the shared ones and the reward's terms."""

    terms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(REWARD_TERMS, 0.0))


class EndToEndEnv(TrainingEnv):
    """Gymnasium env of the end-to-end baseline (module doc): the policy drives the plant through PID loops.

    Parameters
    ----------
    driving_env : a scenario env (:func:`tendency.scenarios.make_scenario`); ``.unwrapped`` must be a
        :class:`~tendency.scenarios.env.DrivingEnv` (it provides ``scene``, ``config`` and ``step_plant``).
    config : the baseline's settings (default :class:`E2EConfig`).
    seed_schedule : explicit episode seeds (episode ``k`` uses ``seed_schedule[k]``, cycling).
    record : keep an :class:`~tendency.episodes.EpisodeLog` of every finished episode in
        :attr:`episode_logs` (the same content :func:`~tendency.evaluation.rollout.run_episode` writes for
        :class:`~tendency.e2e.agent.E2EAgent`).
    """

    metadata = {"render_modes": []}
    seed_stream = E2E_SEED_STREAM

    def __init__(self, driving_env: gym.Env, config: E2EConfig | None = None, *,
                 seed_schedule: list[int] | None = None, record: bool = False, keep_traffic: bool = True) -> None:
        super().__init__(driving_env, seed_schedule=seed_schedule, record=record, keep_traffic=keep_traffic)
        self.config = config if config is not None else E2EConfig()
        self.scenario = driving_env.unwrapped.config
        self.controller = E2EController(self.config, self.scenario)
        self.n_lanes = self.scenario.n_lanes
        self.feature_names = self.controller.observation_names
        self.observation_space = self.controller.observation_space
        self.action_space = self.controller.action_space
        self._actions: list[np.ndarray] = []

    # --- gymnasium API -----------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ep is None:
            raise RuntimeError("call reset() before step()")
        base = self.driving_env.unwrapped
        scene = base.scene
        self._actions.append(np.array(action))  # a copy, with its dtype
        tracker = self.controller.tracker
        prev_accel, prev_steering = tracker.accel, tracker.steering
        started = time.perf_counter()
        ctl = self.controller.step(scene, action)
        solve_ms = 1e3 * (time.perf_counter() - started)
        _, _, terminated, truncated, env_info = base.step_plant(ctl.accel, ctl.steering)
        new = base.scene
        terms = self._reward_terms(new, env_info, ctl.accel - prev_accel, ctl.steering - prev_steering)
        reward = float(sum(terms.values()))
        self._obs = self.controller.observe(new)

        ep = self._account(scene, reward, env_info)
        for k, v in terms.items():
            ep.terms[k] += v
        if self._log is not None:
            decision = self.controller.decision(scene, ctl, solve_ms)
            self._log.record(scene, decision, decision.control, env_info, keep_traffic=self.keep_traffic)
        dt = self.scenario.dt
        info: dict[str, Any] = {
            **env_info,
            **{f"reward_{k}": v for k, v in terms.items()},
            "ego_speed": float(new.ego[SPEED]),
            "target_d": ctl.target_d,
            "accel_command": ctl.accel_command,
            "accel": ctl.accel,
            "steering": ctl.steering,
            "jerk": (ctl.accel - prev_accel) / dt,
            "steer_rate": (ctl.steering - prev_steering) / dt,
            "lane": int(new.ego_lane),
            # the planner-based learner's flags, for tools that read them (never a fallback). No wall times in
            # info: same seed and actions must give the same info (gymnasium's check_env); the pipeline's time
            # is in the recorded logs' solve_ms.
            "fallback": False,
            "emergency": False,
        }
        if terminated or truncated:
            self._episode_end(info, env_info, truncated)
        return self._obs.copy(), reward, bool(terminated), bool(truncated), info

    # --- seeds and state ---------------------------------------------------------------------------
    def get_state(self) -> bytes:
        """Everything that evolves during an episode, as JSON (never a pickle): the episode's seed, the actions
        taken since its reset and this wrapper's seed schedule. :meth:`set_state` resets with that seed and
        takes the actions again: the simulator, the trajectory and the PID loops are deterministic (no time
        budget anywhere), so this reproduces the tracker and the traffic bit-exactly. Episode logs
        (``record``) are not part of the state."""
        ep = self._ep
        return json.dumps({
            "kind": STATE_KIND,
            "schedule": schedule_state(self),
            "episode": None if ep is None else {"seed": ep.seed, "actions": [encode_plain(a) for a in self._actions],
                                                "observation": self._obs.tolist()},
        }).encode()

    def set_state(self, blob: bytes) -> None:
        """Restore :meth:`get_state`'s output; a state that does not reproduce is a ConfigError."""
        state = read_state(blob, STATE_KIND)
        try:
            restore_schedule(self, state["schedule"])
            episode = state["episode"]
            if episode is None:
                self._ep, self._obs, self._actions = None, None, []
                return
            actions = [np.asarray(decode_plain(a)) for a in episode["actions"]]
            saved_obs = np.asarray(episode["observation"], dtype=np.float32)
            self._start_episode(int(episode["seed"]))
            for k, action in enumerate(actions):
                _, _, terminated, truncated, _ = self.step(action)
                if (terminated or truncated) and k + 1 < len(actions):
                    raise ValueError(f"the episode ended at step {k + 1} of {len(actions)}")
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"unusable env state ({type(exc).__name__}: {exc})") from None
        if not np.array_equal(saved_obs, self._obs):
            raise ConfigError("env state does not reproduce: replaying the episode's actions gives another "
                              "observation (other scenario settings or simulator version?)")

    # --- internals ---------------------------------------------------------------------------------
    def _new_totals(self, ep_seed: int) -> _Episode:
        return _Episode(seed=ep_seed)

    def _on_reset(self) -> None:
        self.controller.reset()
        self._actions: list[np.ndarray] = []  # since the reset, as given to step (get_state)
        self._obs = self.controller.observe(self.driving_env.unwrapped.scene)

    def _reward_terms(self, scene, info: dict[str, Any], d_accel: float, d_steering: float) -> dict[str, float]:
        """The reward's terms after a step (module doc), from the new scene, the env's flags and the inputs'
        changes over the step."""
        c, sc = self.config, self.scenario
        jerk, steer_rate = d_accel / sc.dt, d_steering / sc.dt
        comfort = -(c.jerk_weight * min((jerk / c.jerk_scale) ** 2, 1.0)
                    + c.steer_rate_weight * min((steer_rate / c.steer_rate_scale) ** 2, 1.0))
        lane = 0.0
        if c.lane_centre_weight > 0:
            off = float(np.min(np.abs(scene.lane_map.centres - scene.ego[D])))
            lane = -c.lane_centre_weight * min((off / (0.5 * sc.lane_width)) ** 2, 1.0)
        return {
            "speed": c.speed_weight * float(scene.ego[SPEED]) / sc.v_max,
            "comfort": comfort,
            "lane": lane,
            "collision": -c.collision_penalty if info.get("collided") else 0.0,
            "off_road": -c.off_road_penalty if info.get("off_road") else 0.0,
        }

    def _reward_summary(self, ep: _Episode) -> dict[str, float]:
        return {f"reward_{k}": v for k, v in ep.terms.items()}
