"""The learned tendency as a :class:`~tendency.agents.TendencyAgent` tendency source.

- :class:`LearnedTendency`: the deterministic tendency, ``tanh`` of the actor's Gaussian mean.
- :class:`OnlineTendencyLearner`: keeps learning while it drives (the paper's self-evolution during
  operation). Each step it stores the previous transition in the SAC replay buffer, takes SB3's gradient
  step(s), and acts with a *sampled* tendency, as during training; the planner keeps every control safe.
- :func:`resolve_checkpoint`: ``DIR/seed_K`` or a checkpoint file as given; for a run ``DIR`` with several
  seeds, the seed with the best plateau return in its ``training_summary.json`` (ties: lowest seed), i.e.
  chosen on training data only, never on evaluation episodes.
"""
from __future__ import annotations

import io
import json
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency.errors import ConfigError
from tendency.learning import checkpoint as ckpt
from tendency.learning.config import FeatureConfig, RewardConfig, learning_config_from
from tendency.learning.features import feature_names, tendency_features
from tendency.learning.env import open_lane
from tendency.learning.reward import reward_terms
from tendency.perception.scene import SPEED, Scene


@dataclass(frozen=True)
class ResolvedCheckpoint:
    path: pathlib.Path  # the checkpoint.zip
    seed: int | None
    selection: str  # how it was chosen
    meta: dict[str, Any]


def resolve_checkpoint(path: pathlib.Path) -> ResolvedCheckpoint:
    """Find the checkpoint meant by ``--checkpoint`` (a file, a seed directory or a run directory)."""
    path = pathlib.Path(path)
    if path.is_file():
        meta = ckpt.read_meta(path)
        return ResolvedCheckpoint(path, meta.get("seed"), "as given", meta)
    if not path.exists():
        raise ConfigError(f"--checkpoint: '{path}' does not exist")
    direct = path / ckpt.FILENAME
    if direct.exists():
        meta = ckpt.read_meta(direct)
        return ResolvedCheckpoint(direct, meta.get("seed"), "as given", meta)
    seed_dirs = sorted((p for p in path.glob("seed_*") if (p / ckpt.FILENAME).exists()),
                       key=lambda p: _seed_of(p))
    if not seed_dirs:
        raise ConfigError(f"--checkpoint: no {ckpt.FILENAME} in '{path}' or its seed_K directories")
    scored = []
    for d in seed_dirs:
        summary = d / "training_summary.json"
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


def _seed_of(p: pathlib.Path) -> int:
    try:
        return int(p.name.split("_", 1)[1])
    except (IndexError, ValueError):
        return 1 << 30


def load_model(resolved: ResolvedCheckpoint, *, scenario: str, n_lanes: int, with_replay_buffer: bool = False):
    """The SB3 SAC model of a checkpoint, after checking scenario and feature set. Returns (model, features)."""
    from stable_baselines3 import SAC

    meta = resolved.meta
    try:
        features = learning_config_from({"features": meta["features"]}).features
    except (KeyError, ConfigError) as exc:
        raise ConfigError(f"checkpoint '{resolved.path}' has an unknown feature set ({exc})") from None
    ckpt.check_compatible(meta, scenario=scenario, feature_names=feature_names(n_lanes, features),
                          path=resolved.path)
    if with_replay_buffer:
        state = ckpt.read_checkpoint(resolved.path)
        model_bytes, buffer = state.model, state.replay_buffer
    else:
        model_bytes, buffer = ckpt.read_model_bytes(resolved.path), None
    try:
        model = SAC.load(io.BytesIO(model_bytes), device="cpu")
    except Exception as exc:  # noqa: BLE001 - any failure to unpickle the policy is a bad checkpoint
        raise ConfigError(f"checkpoint '{resolved.path}': cannot load the policy ({type(exc).__name__})") from None
    n_obs = model.observation_space.shape[0]
    if n_obs != len(feature_names(n_lanes, features)):
        raise ConfigError(f"checkpoint '{resolved.path}': policy takes {n_obs} inputs, features give "
                          f"{len(feature_names(n_lanes, features))}")
    if buffer is not None:
        model.load_replay_buffer(io.BytesIO(buffer))
    return model, features


class LearnedTendency:
    """Tendency source: the deterministic output (actor mean) of a trained SAC policy."""

    def __init__(self, model, features: FeatureConfig, *, vehicle_length: float, v_max: float) -> None:
        self.model, self.features = model, features
        self.vehicle_length, self.v_max = vehicle_length, v_max

    def observe(self, scene: Scene, impact) -> np.ndarray:
        return tendency_features(scene, impact, self.features, vehicle_length=self.vehicle_length, v_max=self.v_max)

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        action, _ = self.model.predict(self.observe(scene, impact), deterministic=True)
        return float(np.asarray(action).reshape(-1)[0])


class OnlineTendencyLearner(LearnedTendency):
    """Tendency source that keeps training the SAC model from the transitions it drives.

    Rewards are those of training (:func:`tendency.learning.reward.reward_terms`). An episode's last
    transition is not stored (the source never sees the state after it); a new episode is recognised by
    the scene clock going back.
    """

    def __init__(self, model, features: FeatureConfig, reward: RewardConfig, *, vehicle_length: float,
                 v_max: float) -> None:
        from stable_baselines3.common.logger import Logger

        super().__init__(model, features, vehicle_length=vehicle_length, v_max=v_max)
        self.reward = reward
        self._prev: tuple[np.ndarray, float, int, float] | None = None  # obs, tendency, target lane, time
        self.updates = 0
        self.transitions = 0
        self.planner = None  # set by TendencyAgent: the reward's most open lane uses its interaction model
        model.set_logger(Logger(folder=None, output_formats=[]))

    def reset(self) -> None:
        """New episode (``TendencyAgent.reset`` calls this): the last transition has no successor."""
        self._prev = None

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        model = self.model
        obs = self.observe(scene, impact)
        n_lanes = scene.lane_map.n_lanes
        if self._prev is not None and scene.time > self._prev[3]:
            prev_obs, prev_eps, prev_target, _ = self._prev
            terms = reward_terms(speed=float(scene.ego[SPEED]), v_max=self.v_max, ego=scene.ego,
                                 neighbours=scene.traffic[impact.unique_indices], tendency=prev_eps,
                                 target_lane=prev_target, n_lanes=n_lanes, config=self.reward)
            model.replay_buffer.add(prev_obs[None], obs[None], np.array([[prev_eps]], dtype=np.float32),
                                    np.array([terms.total]), np.array([False]), [{}])
            model.num_timesteps += 1
            self.transitions += 1
            if model.num_timesteps % model.train_freq.frequency == 0 and model.replay_buffer.size() >= model.batch_size:
                model.train(gradient_steps=model.gradient_steps, batch_size=model.batch_size)
                self.updates += model.gradient_steps
        action, _ = model.predict(obs, deterministic=False)
        eps = float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        target = open_lane(scene, impact, self.reward, planner_config=self.planner.config,
                           max_distance=self.features.max_distance_m)  # the lane r_dt of training points at
        self._prev = (obs, eps, target, float(scene.time))
        return eps


@dataclass
class LearnedSource:
    """What ``tendency evaluate --checkpoint`` needs: the tendency source and where it came from."""

    source: LearnedTendency
    resolved: ResolvedCheckpoint
    planner_config: dict[str, Any]  # the planner settings the policy was trained through
    online: bool

    def record(self) -> dict[str, Any]:
        meta = self.resolved.meta
        rec = {"path": str(self.resolved.path), "seed": self.resolved.seed, "selection": self.resolved.selection,
               "trained_steps": meta.get("step"), "scenario": meta.get("scenario"),
               "feature_names": meta.get("feature_names"), "online": self.online}
        if isinstance(self.source, OnlineTendencyLearner):
            rec.update(online_transitions=self.source.transitions, online_updates=self.source.updates)
        return rec


def learned_tendency(path: pathlib.Path, scenario_config, *, online: bool = False, seed: int = 0) -> LearnedSource:
    """Resolve and load ``--checkpoint`` for ``scenario_config``; refuse other scenarios and feature sets."""
    resolved = resolve_checkpoint(path)
    model, features = load_model(resolved, scenario=scenario_config.name, n_lanes=scenario_config.n_lanes,
                                 with_replay_buffer=online)
    geometry = dict(vehicle_length=scenario_config.vehicle.length, v_max=scenario_config.v_max)
    if online:
        import torch

        learning = learning_config_from(resolved.meta.get("learning"))
        torch.set_num_threads(learning.training.torch_threads)
        torch.manual_seed(seed)
        model.set_random_seed(seed)
        source: LearnedTendency = OnlineTendencyLearner(model, features, learning.reward, **geometry)
    else:
        source = LearnedTendency(model, features, **geometry)
    return LearnedSource(source=source, resolved=resolved, planner_config=resolved.meta.get("planner_config", {}),
                         online=online)
