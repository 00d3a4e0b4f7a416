"""Trained policies for evaluation: finding and loading a checkpoint or policy export, and the policy as
what an agent needs.

- :func:`resolve_checkpoint`: what ``--checkpoint`` means: a ``checkpoint.zip`` or ``policy.zip`` file, a
  directory holding one (``DIR/seed_K``, a shipped ``models/NAME``) as given; for a run ``DIR`` with several
  seeds, the seed with the best plateau return in its ``training_summary.json`` (ties: lowest seed), i.e.
  chosen on training data only, never on evaluation episodes.
- :func:`load_policy`: the SB3 SAC model, after checking the agent that trained it, the scenario, the lane
  count and the observation names against the run.
- :class:`LearnedTendency`: the deterministic tendency, ``tanh`` of the actor's Gaussian mean.
- :class:`OnlineTendencyLearner`: keeps learning while it drives (the paper's self-evolution during
  operation). Each step it stores the previous transition in the SAC replay buffer, takes SB3's gradient
  step(s), and acts with a *sampled* tendency, as during training; the planner keeps every control safe.
  From a training checkpoint it continues with the checkpoint's replay buffer; a policy export has none, so
  it starts with an empty buffer (SB3's, of ``sac.buffer_size``) and takes gradient steps only once the
  buffer holds ``max(sac.learning_starts, sac.batch_size)`` transitions (until then it only collects).
- :func:`learned_end_to_end`: the end-to-end baseline's policy as an :class:`~tendency.e2e.agent.E2EAgent`,
  with the :class:`~tendency.e2e.config.E2EConfig` it was trained with.
"""
from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tendency.e2e.config import E2EConfig
from tendency.errors import ConfigError
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.config import FeatureConfig, RewardConfig, learning_config_from
from tendency.learning.env import open_lane
from tendency.learning.hindsight import TrafficRecord, hindsight_steps, hindsight_tendency_rewards
from tendency.learning.features import feature_names, layout, network_tendency, scene_features
from tendency.names import END_TO_END, TENDENCY
from tendency.learning.reward import reward_terms
from tendency.learning.harness.summary import SUMMARY
from tendency.perception.scene import SPEED, Scene
from tendency.scenarios.registry import ROAD_SCENARIOS
from tendency.planning.config import SAFETY_ENVELOPE
from tendency.agents.lane_window import LaneWindowTendency
from tendency.e2e import E2EAgent, observation_names, sb3_policy
from tendency.learning.harness.run import RunSpec
from tendency.learning.harness.sac import load_sac, restore_replay_buffer
from tendency.learning.learners import learner_for
from tendency.resolve import SCENARIO_PLANNER_LIMITS

if TYPE_CHECKING:
    from tendency.e2e.agent import E2EAgent


@dataclass(frozen=True)
class ResolvedCheckpoint:
    path: pathlib.Path  # the checkpoint.zip or policy.zip
    seed: int | None
    selection: str  # how it was chosen
    meta: dict[str, Any]

    @property
    def is_export(self) -> bool:
        """A policy export (no replay buffer or training state), not a training checkpoint."""
        return ckpt.is_policy_export(self.meta)

    def record(self) -> dict[str, Any]:
        """Where the policy came from (the ``checkpoint`` entry of an evaluation's config.yaml and metrics)."""
        meta = self.meta
        return {"path": str(self.path), "kind": "policy export" if self.is_export else "training checkpoint",
                "agent": meta.get("agent", TENDENCY), "seed": self.seed, "selection": self.selection,
                "trained_steps": meta.get("step"), "scenario": meta.get("scenario"),
                "variant": meta.get("variant"), "feature_names": meta.get("feature_names")}


def resolve_checkpoint(path: pathlib.Path, *, flag: str = "--checkpoint") -> ResolvedCheckpoint:
    """Find the checkpoint meant by ``--checkpoint`` (a file, a seed or model directory, or a run directory);
    ``flag``: the argument the error messages name."""
    path = pathlib.Path(path)
    if path.is_file():
        return _as_given(path)
    if not path.exists():
        raise ConfigError(f"{flag}: '{path}' does not exist")
    for name in (ckpt.FILENAME, ckpt.POLICY_FILENAME):
        if (path / name).exists():
            return _as_given(path / name)
    seed_dirs = sorted((p for p in path.glob("seed_*") if (p / ckpt.FILENAME).exists()),
                       key=lambda p: _seed_of(p))
    if not seed_dirs:
        raise ConfigError(f"{flag}: no {ckpt.FILENAME} or {ckpt.POLICY_FILENAME} in '{path}' or its "
                          f"seed_K directories")
    scored = []
    for d in seed_dirs:
        summary = d / SUMMARY
        plateau = None
        if summary.exists():
            try:
                plateau = json.loads(summary.read_text()).get("plateau_return")
            except ValueError:
                plateau = None
        scored.append((plateau if plateau is not None else -np.inf, -_seed_of(d), d))
    best = max(scored, key=lambda t: (t[0], t[1]))
    chosen = best[2]
    selection = ("best plateau return of the seeds' training summaries" if np.isfinite(best[0])
                 else "lowest seed (no training summaries)")
    meta = ckpt.read_meta(chosen / ckpt.FILENAME)
    return ResolvedCheckpoint(chosen / ckpt.FILENAME, meta.get("seed"), selection, meta)


def _as_given(path: pathlib.Path) -> ResolvedCheckpoint:
    meta = ckpt.read_meta(path)
    return ResolvedCheckpoint(path, meta.get("seed"), "as given", meta)


def _seed_of(p: pathlib.Path) -> int:
    try:
        return int(p.name.split("_", 1)[1])
    except (IndexError, ValueError):
        return 1 << 30


def load_policy(resolved: ResolvedCheckpoint, *, agent: str, scenario: str, n_lanes: int,
                observation_names: tuple[str, ...], with_replay_buffer: bool = False):
    """The SB3 SAC model of a checkpoint or policy export, after checking that ``agent`` trained it on
    ``scenario`` with ``n_lanes`` lanes and ``observation_names``. ``with_replay_buffer``: a training
    checkpoint's buffer is loaded; an export's model keeps SB3's empty one."""
    meta, where = resolved.meta, resolved.path
    ckpt.check_trained_by(meta, agent, where)
    ckpt.check_compatible(meta, scenario=scenario, n_lanes=n_lanes, feature_names=observation_names, path=where)
    state = None
    if with_replay_buffer and not resolved.is_export:
        state = ckpt.read_checkpoint(where)
        saved = state.model
    else:
        saved = ckpt.read_model(where)
    model = load_sac(saved.description, saved.weights, where=f"checkpoint '{where}'")
    n_obs = model.observation_space.shape[0]
    if n_obs != len(observation_names):
        raise ConfigError(f"checkpoint '{where}': policy takes {n_obs} inputs, the observation has "
                          f"{len(observation_names)}")
    if state is not None:
        restore_replay_buffer(model, state.replay_buffer, state.replay_buffer_info, f"checkpoint '{where}'")
    return model


def check_policy_loads(resolved: ResolvedCheckpoint) -> None:
    """Load the policy against the scenario and settings it records, with the observation names its learner
    produces in this code: refuses an unknown agent, a changed observation and an unreadable model."""
    meta = resolved.meta
    try:
        spec = RunSpec.from_yaml_dict({**meta, "seeds": [meta.get("seed", 0)]}, where="meta.json")
    except ConfigError as exc:
        raise ConfigError(f"checkpoint '{resolved.path}' does not record its training settings ({exc})") from None
    load_policy(resolved, agent=spec.agent, scenario=spec.scenario, n_lanes=spec.scenario_config.n_lanes,
                observation_names=learner_for(spec.agent).observation_names(spec))


def load_model(resolved: ResolvedCheckpoint, *, scenario: str, n_lanes: int, with_replay_buffer: bool = False):
    """The tendency network of a checkpoint (:func:`load_policy` with its feature set). Returns (model, features)."""
    features = checkpoint_features(resolved)
    model = load_policy(resolved, agent=TENDENCY, scenario=scenario, n_lanes=n_lanes,
                        observation_names=feature_names(n_lanes, features), with_replay_buffer=with_replay_buffer)
    return model, features


def checkpoint_features(resolved: ResolvedCheckpoint) -> FeatureConfig:
    """The tendency network's feature settings recorded in a checkpoint."""
    try:
        return learning_config_from({"features": resolved.meta["features"]}).features
    except (KeyError, ConfigError) as exc:
        raise ConfigError(f"checkpoint '{resolved.path}' has an unknown feature set ({exc})") from None


def checkpoint_e2e_config(resolved: ResolvedCheckpoint) -> E2EConfig:
    """The end-to-end baseline's settings recorded in a checkpoint (``learning.e2e``)."""
    try:
        return E2EConfig.from_dict(resolved.meta["learning"]["e2e"])
    except (KeyError, TypeError, ConfigError) as exc:
        raise ConfigError(f"checkpoint '{resolved.path}' has no usable e2e settings ({exc})") from None


class LearnedTendency:
    """Tendency source: the deterministic output (actor mean) of a trained SAC policy."""

    def __init__(self, model, features: FeatureConfig, *, vehicle_length: float, v_max: float) -> None:
        self.model, self.features = model, features
        self.vehicle_length, self.v_max = vehicle_length, v_max
        self.planner = None  # set by TendencyAgent: the progress features use its interaction model

    @property
    def feature_layout(self) -> list:
        """The blocks of the state after its ``D_j, L_j`` core (a lane window pads them)."""
        return layout(self.features)

    def observe(self, scene: Scene, impact) -> np.ndarray:
        obs, _ = scene_features(self.planner.config, scene, impact, self.features,
                                vehicle_length=self.vehicle_length, v_max=self.v_max)
        return obs

    def decide(self, obs: np.ndarray) -> float:
        """The tendency for the features ``obs`` (deterministic: the actor's mean; with ``features.residual``
        added to the rule's tendency the state carries)."""
        action, _ = self.model.predict(obs, deterministic=True)
        return network_tendency(obs, float(np.asarray(action).reshape(-1)[0]), self.features)

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        return self.decide(self.observe(scene, impact))


ONLINE_LEARNING_RATE = 1e-4  # [-] Adam's rate for the online updates (actor, critics, temperature)
ONLINE_ACTIONS = ("mean", "sample")


class OnlineTendencyLearner(LearnedTendency):
    """Tendency source that keeps training the SAC model from the transitions it drives.

    Rewards are those of training (:func:`tendency.learning.reward.reward_terms`). An episode's last
    transition is not stored (the source never sees the state after it); a new episode is recognised by
    the scene clock going back. Gradient steps start once the replay buffer holds ``max(learning_starts,
    batch_size)`` transitions: at once from a training checkpoint's buffer, after that many steps from a
    policy export's empty one.

    Deployed, not in training: it drives with the network's mean tendency (``actions="mean"``, what the frozen
    network drives with) and learns at ``learning_rate`` (:data:`ONLINE_LEARNING_RATE`, a tenth of training's).
    Training's settings — sampled tendencies, 1e-3 — fine-tune a network on the first few hundred transitions of
    traffic it has not seen: on SUMO traffic its last 10 episodes were 1.2 m/s slower than the frozen network's,
    with losses of 3-4.5 m/s in single episodes (docs/learning.md, "Self-evolution").
    ``actions="sample"`` and another ``learning_rate`` restore training's way.

    With the hindsight rule of ``r_dt`` (``reward.open_lane_rule: hindsight``) a transition waits until
    ``reward.hindsight_s`` of the episode after it have been driven, is then judged on the traffic recorded
    since (:mod:`tendency.learning.hindsight`) and stored; :meth:`end_episode` (or the next :meth:`reset`)
    stores the episode's waiting ones with what followed them.
    """

    def __init__(self, model, features: FeatureConfig, reward: RewardConfig, *, vehicle_length: float,
                 v_max: float, learning_rate: float | None = ONLINE_LEARNING_RATE, actions: str = "mean") -> None:
        from stable_baselines3.common.logger import Logger
        from stable_baselines3.common.utils import ConstantSchedule

        if actions not in ONLINE_ACTIONS:
            raise ValueError(f"actions {actions!r}; allowed: {', '.join(ONLINE_ACTIONS)}")
        super().__init__(model, features, vehicle_length=vehicle_length, v_max=v_max)
        if learning_rate is not None:  # SB3 sets every optimiser's rate from the schedule before each update
            model.learning_rate = learning_rate
            model.lr_schedule = ConstantSchedule(learning_rate)
        self.learning_rate = float(model.lr_schedule(1.0))
        self.actions = actions
        self.reward = reward
        self._prev: tuple[np.ndarray, float, float, int, float] | None = None  # obs, output, tendency, target, time
        self.updates = 0
        self.transitions = 0
        self.initial_buffer = model.replay_buffer.size()  # 0 from a policy export
        self.first_update_at = max(model.learning_starts, model.batch_size)  # [transitions in the buffer]
        self.planner = None  # set by TendencyAgent: the reward's most open lane uses its interaction model
        self.hindsight = reward.open_lane_rule == "hindsight"
        self._record: TrafficRecord | None = None  # this episode's scenes (hindsight rule)
        self._waiting: list[tuple[np.ndarray, np.ndarray, float, float, float]] = []  # obs, next obs, output, eps, r
        self._first_waiting = 0  # the step (snapshot index) of _waiting[0]
        self._lane_map = None
        model.set_logger(Logger(folder=None, output_formats=[]))

    def reset(self) -> None:
        """New episode (``TendencyAgent.reset`` calls this): the last transition has no successor."""
        self.end_episode()
        self._prev = None

    def end_episode(self) -> None:
        """Store the transitions still waiting for their hindsight judgement (hindsight rule; else nothing)."""
        while self._waiting:
            self._store_oldest_waiting()
        self._record = None

    def _store(self, obs: np.ndarray, next_obs: np.ndarray, output: float, reward: float) -> None:
        model = self.model
        model.replay_buffer.add(obs[None], next_obs[None], np.array([[output]], dtype=np.float32),
                                np.array([reward]), np.array([False]), [{}])
        model.num_timesteps += 1
        self.transitions += 1
        if (model.num_timesteps % model.train_freq.frequency == 0
                and model.replay_buffer.size() >= self.first_update_at):
            model.train(gradient_steps=model.gradient_steps, batch_size=model.batch_size)
            self.updates += model.gradient_steps

    def _store_oldest_waiting(self) -> None:
        obs, next_obs, output, eps, reward = self._waiting.pop(0)
        start = self._first_waiting
        self._first_waiting += 1
        reward += hindsight_tendency_rewards(self._record.window(start, len(self._record)), [eps], self.reward,
                                             self.planner.config, self._lane_map, first_only=True)[0]
        self._store(obs, next_obs, output, reward)

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        model = self.model
        obs = self.observe(scene, impact)
        n_lanes = scene.lane_map.n_lanes
        if self._prev is not None and scene.time > self._prev[4]:
            prev_obs, prev_output, prev_eps, prev_target, _ = self._prev
            terms = reward_terms(speed=float(scene.ego[SPEED]), v_max=self.v_max, ego=scene.ego,
                                 neighbours=scene.traffic[impact.unique_indices], tendency=prev_eps,
                                 target_lane=prev_target, n_lanes=n_lanes, config=self.reward)
            if self.hindsight:  # judged once hindsight_s of the episode has followed it
                self._waiting.append((prev_obs, obs, prev_output, prev_eps, terms.speed + terms.proximity))
            else:
                self._store(prev_obs, obs, prev_output, terms.total)
        if self.hindsight:
            if self._prev is None or scene.time <= self._prev[4]:  # a new episode
                self.end_episode()
                self._record, self._first_waiting, self._lane_map = TrafficRecord(), 0, scene.lane_map
            self._record.add(scene, self.vehicle_length)
            horizon = hindsight_steps(self.reward, self.planner.config.dt)
            while self._waiting and len(self._record) - 1 - self._first_waiting >= horizon:
                self._store_oldest_waiting()
        action, _ = model.predict(obs, deterministic=self.actions == "mean")
        output = float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))  # what the buffer stores
        eps = network_tendency(obs, output, self.features)  # what the planner drives
        # the lane r_dt of training points at (the hindsight rule's is judged later: _store_oldest_waiting)
        target = 0 if self.hindsight else open_lane(scene, impact, self.reward, planner_config=self.planner.config,
                                                    max_distance=self.features.max_distance_m)
        self._prev = (obs, output, eps, target, float(scene.time))
        return eps


@dataclass
class LearnedSource:
    """What ``tendency evaluate`` needs of a learned tendency: the tendency source and where it came from."""

    source: LearnedTendency  # or a LaneWindowTendency around one (a road of another lane count)
    resolved: ResolvedCheckpoint
    planner_config: dict[str, Any]  # the planner settings the policy was trained through
    online: bool

    @property
    def learner(self) -> OnlineTendencyLearner | None:
        """The online learner driving (directly, or inside a lane window); None when the network is frozen."""
        source = getattr(self.source, "inner", self.source)
        return source if isinstance(source, OnlineTendencyLearner) else None

    @property
    def windowed(self) -> bool:
        return isinstance(self.source, LaneWindowTendency)

    def record(self) -> dict[str, Any]:
        rec = {**self.resolved.record(), "online": self.online}
        learner = self.learner
        if learner is not None:
            rec.update(online_initial_buffer=learner.initial_buffer, online_transitions=learner.transitions,
                       online_updates=learner.updates, online_learning_rate=learner.learning_rate,
                       online_actions=learner.actions)
        return rec


def learned_tendency(resolved: ResolvedCheckpoint, scenario_config, *, online: bool = False,
                     seed: int = 0) -> LearnedSource:
    """Load ``resolved`` for ``scenario_config``; refuse other agents, scenarios and feature sets.

    On a road of another lane count than the network was trained on (2 to 6 lanes for a 3-lane network) it
    drives through a window of its own lane count around the ego
    (:class:`~tendency.agents.lane_window.LaneWindowTendency`: lanes of a wider road, "no lane" entries on a
    narrower one). A replay of recorded traffic, or a stock highway-env environment, is driven by a network
    trained on generated traffic, through that window where the road has another lane count; neither is trained
    further (``online`` is refused). ``online`` on a wider road learns through the window (its scene is a road of
    the network's own lane count); on a narrower one it is refused (the window's "no lane" entries are states the
    network was never trained on).
    """
    # recorded traffic, highway-env's own environments and the interactive benchmark are driven by a network
    # trained on generated traffic
    transfer = scenario_config.simulator in ("replay", "highway-env", "interactive")
    # a road that curves, merges or drops a lane, driven by a network trained on the straight road's traffic
    borrowed = resolved.meta.get("scenario") != scenario_config.name and scenario_config.name in ROAD_SCENARIOS
    if (transfer or borrowed) and online:
        if scenario_config.simulator == "replay":
            raise ConfigError("--online: not on a replay (recorded traffic does not react; nothing to learn from)")
        raise ConfigError(f"--online: not on {scenario_config.name} (the network drives it frozen, trained on "
                          f"generated traffic)")
    trained_lanes = int(resolved.meta.get("n_lanes") or scenario_config.n_lanes)
    windowed = trained_lanes != scenario_config.n_lanes
    if windowed and online and scenario_config.n_lanes < trained_lanes:
        raise ConfigError(f"--online: checkpoint '{resolved.path}' was trained on {trained_lanes} lanes and this "
                          f"scenario has {scenario_config.n_lanes}; it drives there with \"no lane\" entries in its "
                          f"window, states it was never trained on, and is not trained further on them (drop "
                          f"--online, or use a road of {trained_lanes} or more lanes)")
    model, features = load_model(resolved, scenario=resolved.meta.get("scenario") if transfer or borrowed
                                 else scenario_config.name,
                                 n_lanes=trained_lanes, with_replay_buffer=online)
    geometry = dict(vehicle_length=scenario_config.vehicle.length, v_max=scenario_config.v_max)
    trained = trained_planner_settings(resolved.meta)
    if transfer:  # the planner as trained, within the recording's limits (its desired speed, not the training road's)
        trained = {k: v for k, v in trained.items() if k not in SCENARIO_PLANNER_LIMITS}
    if online:
        import torch

        learning = learning_config_from(resolved.meta.get("learning"))
        torch.set_num_threads(learning.training.torch_threads)
        torch.manual_seed(seed)
        model.set_random_seed(seed)
        source: LearnedTendency = OnlineTendencyLearner(model, features, learning.reward, **geometry)
    else:
        source = LearnedTendency(model, features, **geometry)
    if transfer or windowed:
        # a wider road: the window's scene is a road of the network's own lane count (its lanes, its traffic), so
        # an online learner's transitions there are transitions of the road it was trained on
        return LearnedSource(source=LaneWindowTendency(source, window=trained_lanes), resolved=resolved,
                             planner_config=trained, online=online)
    return LearnedSource(source=source, resolved=resolved, planner_config=trained, online=online)


def trained_planner_settings(meta: dict[str, Any]) -> dict[str, Any]:
    """The planner settings a checkpoint's policy drives with: those it was trained through, less the safety
    envelope (``planning.config.SAFETY_ENVELOPE``), which is the deployment's choice — a model file never
    loosens the stopping rule or the checks of a plan the run would otherwise use."""
    return {k: v for k, v in meta.get("planner_config", {}).items() if k not in SAFETY_ENVELOPE}


@dataclass
class LearnedEndToEnd:
    """What ``tendency evaluate --agent sac-e2e`` needs: the agent and where its policy came from."""

    agent: E2EAgent
    resolved: ResolvedCheckpoint

    def record(self) -> dict[str, Any]:
        return self.resolved.record()


def learned_end_to_end(resolved: ResolvedCheckpoint, scenario_config) -> LearnedEndToEnd:
    """The end-to-end policy of ``resolved`` driving ``scenario_config`` with the settings it was trained with;
    refuse other agents, scenarios, lane counts and observations."""
    n_lanes = scenario_config.n_lanes
    model = load_policy(resolved, agent=END_TO_END, scenario=scenario_config.name, n_lanes=n_lanes,
                        observation_names=tuple(observation_names(n_lanes)))
    agent = E2EAgent(sb3_policy(model), scenario_config, checkpoint_e2e_config(resolved))
    return LearnedEndToEnd(agent=agent, resolved=resolved)
