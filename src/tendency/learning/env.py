"""The tendency environment: SAC's view of the world, with the planner inside it (DESIGN.md).

Observation ``s^eps`` (:mod:`tendency.learning.features`), action the tendency ``eps`` in ``[-1, 1]``
(``Box`` of shape ``(1,)``). One step: the wrapped :class:`~tendency.agents.TendencyAgent`, given ``eps`` and
the potential-impact set the observation was built from, rolls out the IDM lane targets, turns ``eps`` into
lane weights and solves the NMPC; its first control ``[v, delta_f]`` drives the scenario env. Every executed control therefore comes out of the
constrained planner, which is what makes exploration safe.

Episode seeds: ``reset(seed=k)`` restarts a schedule of episode seeds derived from ``k``
(``SeedSequence([k, 1, episode])``, a stream disjoint from the evaluation seeds of
:func:`tendency.episodes.episode_seeds`); ``reset()`` takes the next one. ``seed_schedule`` fixes
them explicitly instead.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tendency.errors import ConfigError
from tendency.training_env import EpisodeTotals, TrainingEnv
from tendency.env_state import decode_plain, encode_plain, read_state, restore_schedule, schedule_state
from tendency.planning.nmpc import Rung, interaction_progress
from tendency.learning.config import FeatureConfig, RewardConfig
from tendency.learning.features import (feature_bounds, feature_names, front_gaps, network_tendency,
                                        scene_features)
from tendency.learning.hindsight import TrafficRecord, hindsight_tendency_rewards
from tendency.learning.reward import preferred_lane, reward_terms
from tendency.perception.scene import SPEED
from tendency.prediction.lane_choice import most_open_lane
from tendency.planning.weights import lane_tendency

TRAINING_SEED_STREAM = 1  # second word of the training episodes' SeedSequence
STATE_KIND = "tendency-env-state-1"  # get_state's JSON


def open_lane(scene, impact, reward: RewardConfig, *, planner_config, max_distance: float,
              progress: np.ndarray | None = None) -> int:
    """The lane ``r_dt`` asks the tendency to point at in ``scene`` ("the more wide-open direction"), by the
    rule ``reward.open_lane_rule``: the interaction model's look-ahead progress (default) or the front gaps.
    ``progress``: that look-ahead progress over ``reward.lookahead_s`` if already computed. The ``hindsight``
    rule is only known once the episode has been driven (:mod:`tendency.learning.hindsight`): at the step
    itself its reference is the interaction model's lane, which the logs compare the tendency with."""
    if reward.open_lane_rule in ("progress", "hindsight"):
        if progress is None:
            progress = interaction_progress(planner_config, scene, impact, reward.lookahead_s)
        return most_open_lane(progress, scene.ego_lane, reward.progress_margin_m)
    gaps = front_gaps(scene, impact, planner_config.geometry.length)
    return preferred_lane(gaps, scene.ego_lane, max_distance=max_distance, margin=reward.lane_change_margin_m,
                          enter_gap=reward.enter_gap_m)


@dataclass
class _Episode(EpisodeTotals):
    """Running totals of the current episode: the shared ones and the tendency's."""

    tendency_sum: float = 0.0
    terms: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


class TendencyEnv(TrainingEnv):
    """Gymnasium env whose action is the driving tendency; the planner is part of the environment.

    Parameters
    ----------
    driving_env : a scenario env (:func:`tendency.scenarios.make_scenario`); ``.unwrapped.scene`` is read.
    agent : a :class:`~tendency.agents.TendencyAgent`; this env hands it the commanded tendency each step.
    features, reward : settings of ``s^eps`` and of ``r``.
    seed_schedule : explicit episode seeds (episode ``k`` uses ``seed_schedule[k]``, cycling).
    record : keep an :class:`~tendency.episodes.EpisodeLog` of every finished episode in
        :attr:`episode_logs` (same content as :func:`~tendency.evaluation.rollout.run_episode` writes).
    """

    metadata = {"render_modes": []}
    seed_stream = TRAINING_SEED_STREAM

    def __init__(self, driving_env: gym.Env, agent, *, features: FeatureConfig | None = None,
                 reward: RewardConfig | None = None, seed_schedule: list[int] | None = None,
                 record: bool = False, keep_traffic: bool = True) -> None:
        super().__init__(driving_env, seed_schedule=seed_schedule, record=record, keep_traffic=keep_traffic)
        self.agent = agent
        self.features = features or FeatureConfig()
        self.reward_config = reward or RewardConfig()
        scenario = driving_env.unwrapped.config
        self.n_lanes = scenario.n_lanes
        self.v_max = scenario.v_max
        self.vehicle_length = scenario.vehicle.length
        self.feature_names = feature_names(self.n_lanes, self.features)
        low, high = feature_bounds(self.n_lanes, self.features)
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)
        self._target_lane = 0
        self._command = 0.0
        self._observed: tuple[Any, Any] | None = None  # (scene, its potential-impact set) of the last _observe
        self._controls: list[np.ndarray] = []
        self.hindsight = self.reward_config.open_lane_rule == "hindsight"
        self._record: TrafficRecord | None = None  # the episode's traffic (hindsight rule)
        self._tendencies: list[float] = []  # the tendency of every step of the episode (hindsight rule)

    # --- gymnasium API -----------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ep is None:
            raise RuntimeError("call reset() before step()")
        base = self.driving_env.unwrapped
        scene = base.scene
        target = self._target_lane
        # the network's output is the tendency, or (features.residual) what it adds to the rule's
        self._command = network_tendency(self._obs, float(np.asarray(action, dtype=float).reshape(-1)[0]),
                                         self.features)
        # the agent clips the command and maps NaN to 0; the scene's impact set is the one _observe selected
        observed = self._observed
        impact = observed[1] if observed is not None and observed[0] is scene else None
        decision = self.agent.act(scene, self._command, impact=impact)
        plan = decision.plan
        control = np.asarray(decision.control, dtype=np.float32)
        _, _, terminated, truncated, env_info = self.driving_env.step(control)
        self._controls.append(control.copy())
        impact = self._observe()
        new = base.scene
        terms = reward_terms(speed=float(new.ego[SPEED]), v_max=self.v_max, ego=new.ego,
                             neighbours=new.traffic[impact.unique_indices], tendency=decision.tendency,
                             target_lane=target, n_lanes=self.n_lanes, config=self.reward_config)
        if self.hindsight:  # r_dt is known at the episode's end (_hindsight_relabel)
            terms = terms._replace(tendency=0.0)
            self._tendencies.append(float(decision.tendency))
            self._record.add(new, self.vehicle_length)
        reward = terms.total
        ep = self._account(scene, reward, env_info)
        ep.tendency_sum += decision.tendency
        ep.terms = [a + b for a, b in zip(ep.terms, terms)]
        ep.fallbacks += int(plan.fallback)
        ep.emergency_steps += int(plan.rung == Rung.EMERGENCY)
        if self._log is not None:
            self._log.record(scene, decision, control, env_info, keep_traffic=self.keep_traffic)
        info: dict[str, Any] = {
            **env_info,
            "tendency": decision.tendency,
            "target_lane": target,
            "target_tendency": lane_tendency(target, self.n_lanes),
            "reward_speed": terms.speed,
            "reward_proximity": terms.proximity,
            "reward_tendency": terms.tendency,
            "planner_rung": int(plan.rung),
            "planner_status": plan.status,
            "planner_solve_ms": float(plan.solve_ms),
            "planner_iterations": int(plan.iterations),
            "fallback": bool(plan.fallback),
            "emergency": bool(plan.rung == Rung.EMERGENCY),
            "lane": int(new.ego_lane),
        }
        if terminated or truncated:
            if self.hindsight:
                info["reward_relabel"] = self._hindsight_relabel(ep)
            self._episode_end(info, env_info, truncated)
        return self._obs.copy(), float(reward), bool(terminated), bool(truncated), info

    # --- seeds and state ---------------------------------------------------------------------------
    def get_state(self) -> bytes:
        """Everything that evolves during an episode, as JSON (never a pickle): the episode's seed and the
        plant inputs applied since its reset, the planner's warm start, the agent's committed lane, the
        episode's running totals and this wrapper's seed schedule. :meth:`set_state` re-runs the simulator from
        the reset with those inputs (it is deterministic given its seed), which reproduces its state
        bit-exactly without solving the planner again, so a planner time budget does not matter. Episode
        logs (``record``) are not part of the state."""
        planner = self.agent.planner
        ep = self._ep
        return json.dumps({
            "kind": STATE_KIND,
            "schedule": schedule_state(self),
            "episode": None if ep is None else {
                "seed": ep.seed, "controls": [c.tolist() for c in self._controls],
                "totals": {k: v for k, v in vars(ep).items() if k not in ("seed", "started")},
                "observation": self._obs.tolist(), "command": self._command,
                "tendencies": list(self._tendencies)},
            "planner": {k: encode_plain(v) for k, v in vars(planner).items() if _plain_data(v)},
            "commitment": list(self.agent.commitment_state()),
        }).encode()

    def set_state(self, blob: bytes) -> None:
        """Restore :meth:`get_state`'s output; a state that does not reproduce (another scenario, other
        settings) is a ConfigError."""
        state = read_state(blob, STATE_KIND)
        try:
            restore_schedule(self, state["schedule"])
            episode = state["episode"]
            if episode is None:
                self._ep, self._obs, self._controls = None, None, []
                return
            self._start_episode(int(episode["seed"]))
            controls = [np.asarray(c, dtype=np.float32) for c in episode["controls"]]
            for k, control in enumerate(controls):
                _, _, terminated, truncated, _ = self.driving_env.step(control)
                if (terminated or truncated) and k + 1 < len(controls):
                    raise ValueError(f"the episode ended at step {k + 1} of {len(controls)}")
                if self._record is not None:
                    self._record.add(self.driving_env.unwrapped.scene, self.vehicle_length)
            self._controls = controls
            self._tendencies = [float(x) for x in episode.get("tendencies", [])]
            if self.hindsight and len(self._tendencies) != len(controls):
                raise ValueError(f"{len(self._tendencies)} tendencies for {len(controls)} steps")
            planner = self.agent.planner
            for k, v in state["planner"].items():
                if not hasattr(planner, k) or not _plain_data(getattr(planner, k)):
                    raise ValueError(f"planner has no warm-start field {k!r}")
                setattr(planner, k, decode_plain(v))
            committed, committed_at = state["commitment"]
            self.agent.restore_commitment((None if committed is None else int(committed), float(committed_at)))
            totals = dict(episode["totals"])
            self._ep = _Episode(seed=int(episode["seed"]), **totals)
            self._command = float(episode["command"])
            self._observe()
            saved_obs = np.asarray(episode["observation"], dtype=np.float32)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"unusable env state ({type(exc).__name__}: {exc})") from None
        if not np.array_equal(saved_obs, self._obs):
            raise ConfigError("env state does not reproduce: replaying the episode's inputs gives another "
                              "observation (other scenario settings or simulator version?)")

    # --- internals ---------------------------------------------------------------------------------
    def _new_totals(self, ep_seed: int) -> _Episode:
        return _Episode(seed=ep_seed)

    def _on_reset(self) -> None:
        self.agent.reset()
        self._controls: list[np.ndarray] = []  # plant inputs since the reset (get_state)
        self._tendencies = []
        self._record = TrafficRecord() if self.hindsight else None
        if self._record is not None:
            self._record.add(self.driving_env.unwrapped.scene, self.vehicle_length)
        self._observe()

    def _hindsight_relabel(self, ep: _Episode) -> np.ndarray:
        """The ``r_dt`` of every step of the episode just ended, against its hindsight open lane (0 where the
        episode ended too soon after the step to judge); added to the episode's totals. The training callback
        adds them to the episode's transitions in the replay buffer, which held ``r_s + r_n`` until now."""
        relabel = hindsight_tendency_rewards(self._record, self._tendencies, self.reward_config,
                                             self.agent.planner.config, self.driving_env.unwrapped.lane_map)
        total = float(relabel.sum())
        ep.ret += total
        ep.terms[2] += total
        return relabel

    def _reset_info(self) -> dict[str, Any]:
        return {"target_lane": self._target_lane}

    def _observe(self):
        """Features of the current scene (and the lane ``r_dt`` will ask the next tendency to point at)."""
        scene = self.driving_env.unwrapped.scene
        impact = self.agent.planner.select(scene)
        self._observed = (scene, impact)
        planner_config = self.agent.planner.config
        self._obs, progress = scene_features(planner_config, scene, impact, self.features,
                                             vehicle_length=self.vehicle_length, v_max=self.v_max)
        same_lookahead = self.features.progress_lookahead_s == self.reward_config.lookahead_s
        self._target_lane = open_lane(scene, impact, self.reward_config, planner_config=planner_config,
                                      max_distance=self.features.max_distance_m,
                                      progress=progress if same_lookahead else None)
        return impact

    def _reward_summary(self, ep: _Episode) -> dict[str, float]:
        return {"reward_speed": ep.terms[0], "reward_proximity": ep.terms[1], "reward_tendency": ep.terms[2]}

    def _extra_summary(self, ep: _Episode, n: int) -> dict[str, float]:
        return {"mean_tendency": ep.tendency_sum / n}


def _plain_data(value: Any) -> bool:
    """Warm-start data of the planner (arrays and numbers), as opposed to its compiled problems and config."""
    return value is None or isinstance(value, (np.ndarray, float, int, bool, np.floating, np.integer))
