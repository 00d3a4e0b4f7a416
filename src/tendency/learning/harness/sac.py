"""The stable-baselines3 SAC of a learner, built from the run's ``sac`` and ``training`` settings, and its
saved form without pickle.

A saved model is two parts (:mod:`tendency.learning.harness.checkpoint` puts them in a zip):

- a JSON description (:func:`describe_sac`): the SAC hyper-parameters, the observation and action spaces
  (``Box``: shape, dtype, bounds), the seed, and the counters and last observation that training continues
  from (``num_timesteps``, ``_n_updates``, ``_episode_num``, ``_current_progress_remaining``, the episode
  info buffers, ``_last_obs``, ``_last_original_obs``, ``_last_episode_starts``);
- a weights file (:func:`sac_weights`, ``torch.save`` of tensors and state dicts only): the policy (actor,
  twin critics, target critics), the actor's and critics' Adam states, the log temperature and its Adam state
  (or the fixed temperature).

:func:`load_sac` rebuilds the SAC from the description (never SB3's ``SAC.load``, which unpickles) and loads
the weights with ``torch.load(..., weights_only=True)``, which refuses any pickled object that is not a
tensor or plain container. The learning rate is a constant (``sac.learning_rate``); its schedule is rebuilt
from it, and the progress it would read is ``_current_progress_remaining``.

The replay buffer is saved as arrays (:func:`replay_buffer_arrays`, for ``np.savez``; read back with
``allow_pickle=False``) plus ``pos`` and ``full``.
"""
from __future__ import annotations

import io
from collections import deque
from typing import Any

import numpy as np

from tendency.errors import ConfigError
from tendency.learning.config import LearningConfig, sb3_ent_coef

# hyper-parameters a description may carry (SAC's keyword arguments)
_HYPER = ("learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma", "train_freq",
          "gradient_steps", "ent_coef", "target_entropy", "policy_kwargs", "stats_window_size")
_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num", "_current_progress_remaining")
_ARRAYS = ("_last_obs", "_last_original_obs", "_last_episode_starts")
BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def sac_hyper_parameters(learning: LearningConfig) -> dict[str, Any]:
    s, t = learning.sac, learning.training
    return dict(
        learning_rate=s.learning_rate, buffer_size=s.buffer_size, learning_starts=s.learning_starts,
        batch_size=s.batch_size, tau=s.tau, gamma=s.gamma, train_freq=s.train_freq, gradient_steps=s.gradient_steps,
        ent_coef=sb3_ent_coef(s.ent_coef), target_entropy="auto" if s.target_entropy is None else s.target_entropy,
        policy_kwargs=dict(net_arch=dict(pi=list(s.actor_layers), qf=list(s.critic_layers)), n_critics=2),
        stats_window_size=t.moving_average_episodes)


def make_sac(vec_env, learning: LearningConfig, seed: int):
    from stable_baselines3 import SAC

    return SAC("MlpPolicy", vec_env, **sac_hyper_parameters(learning), seed=seed, device="cpu", verbose=0)


# --- the description ---------------------------------------------------------------------------------
def describe_space(space) -> dict[str, Any]:
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        raise TypeError(f"only Box spaces are saved, not {type(space).__name__}")
    return {"type": "Box", "shape": list(space.shape), "dtype": np.dtype(space.dtype).name,
            "low": space.low.tolist(), "high": space.high.tolist()}


def space_from(desc: Any, where: str):
    from gymnasium import spaces

    try:
        if desc["type"] != "Box" or desc["dtype"] not in ("float32", "float64"):
            raise ValueError(f"{desc['type']} of {desc['dtype']}")
        shape = tuple(int(n) for n in desc["shape"])
        low = np.asarray(desc["low"], dtype=desc["dtype"]).reshape(shape)
        high = np.asarray(desc["high"], dtype=desc["dtype"]).reshape(shape)
        return spaces.Box(low=low, high=high, shape=shape, dtype=np.dtype(desc["dtype"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: unusable space description ({exc})") from None


def _array_json(a: np.ndarray | None) -> dict[str, Any] | None:
    if a is None:
        return None
    a = np.asarray(a)
    return {"dtype": a.dtype.name, "shape": list(a.shape), "data": a.reshape(-1).tolist()}


def _array_from(desc: Any, where: str) -> np.ndarray | None:
    if desc is None:
        return None
    try:
        if desc["dtype"] not in ("float32", "float64", "bool", "int64", "int32"):
            raise ValueError(f"dtype {desc['dtype']}")
        return np.asarray(desc["data"], dtype=desc["dtype"]).reshape([int(n) for n in desc["shape"]])
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: unusable array ({exc})") from None


def _number(v: Any) -> bool | int | float:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    return int(v) if isinstance(v, (int, np.integer)) else float(v)


def describe_sac(model) -> dict[str, Any]:
    """The JSON description of ``model`` (module doc)."""
    hyper = {k: getattr(model, k) for k in ("learning_rate", "buffer_size", "learning_starts", "batch_size", "tau",
                                            "gamma", "gradient_steps", "ent_coef", "target_entropy")}
    hyper["train_freq"] = int(model.train_freq.frequency)
    hyper["policy_kwargs"] = {"net_arch": {k: list(v) for k, v in model.policy_kwargs["net_arch"].items()},
                              "n_critics": int(model.policy_kwargs.get("n_critics", 2))}
    hyper["stats_window_size"] = int(model._stats_window_size)
    return {
        "algorithm": "SAC", "policy": "MlpPolicy", "seed": model.seed, "hyper_parameters": hyper,
        "observation_space": describe_space(model.observation_space),
        "action_space": describe_space(model.action_space),
        "counters": {k: _number(getattr(model, k)) for k in _COUNTERS},
        "arrays": {k: _array_json(getattr(model, k, None)) for k in _ARRAYS},
        "ep_info_buffer": [{k: _number(v) for k, v in info.items()} for info in (model.ep_info_buffer or [])],
        "ep_success_buffer": [_number(v) for v in (model.ep_success_buffer or [])],
    }


def sac_weights(model) -> bytes:
    """The weights file of ``model`` (module doc): ``torch.save`` of tensors and state dicts only."""
    import torch

    state: dict[str, Any] = {"policy": model.policy.state_dict(), "actor_optimizer": model.actor.optimizer.state_dict(),
                             "critic_optimizer": model.critic.optimizer.state_dict()}
    if model.ent_coef_optimizer is not None:
        state["log_ent_coef"] = model.log_ent_coef.detach().clone()
        state["ent_coef_optimizer"] = model.ent_coef_optimizer.state_dict()
    else:
        state["ent_coef_tensor"] = model.ent_coef_tensor.detach().clone()
    buf = io.BytesIO()
    torch.save(state, buf)
    return buf.getvalue()


def read_weights(data: bytes, where: str) -> dict[str, Any]:
    """The tensors of a weights file, through ``torch.load(weights_only=True)``: a file that holds any other
    pickled object is refused, nothing in it is run."""
    import torch

    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises UnpicklingError, RuntimeError, EOFError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ConfigError(f"{where}: weights refused or unreadable ({type(exc).__name__}: {first[:160]})") from None
    if not isinstance(state, dict) or "policy" not in state:
        raise ConfigError(f"{where}: weights file has no policy")
    return state


def load_sac(description: dict[str, Any], weights: bytes, vec_env=None, *, where: str = "model"):
    """The SAC of a description and weights file (module doc). ``vec_env``: the env training continues on (its
    spaces must be the described ones; the env keeps its episode, restored separately); None for a model
    that only acts."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.utils import check_for_correct_spaces

    try:
        if description.get("algorithm") != "SAC" or description.get("policy") != "MlpPolicy":
            raise ValueError(f"{description.get('algorithm')}/{description.get('policy')}, not SAC/MlpPolicy")
        hyper = dict(description["hyper_parameters"])
        unknown = sorted(set(hyper) - set(_HYPER))
        if unknown:
            raise ValueError(f"unknown hyper-parameter {unknown[0]!r}")
        net_arch = hyper["policy_kwargs"]["net_arch"]
        hyper["policy_kwargs"] = {"net_arch": {"pi": [int(n) for n in net_arch["pi"]],
                                               "qf": [int(n) for n in net_arch["qf"]]},
                                  "n_critics": int(hyper["policy_kwargs"]["n_critics"])}
        seed = description["seed"]
        counters = {k: description["counters"][k] for k in _COUNTERS}
        if not (all(type(counters[k]) is int for k in _COUNTERS[:3])
                and isinstance(counters["_current_progress_remaining"], (int, float))
                and (seed is None or type(seed) is int)):
            raise ValueError(f"counters {counters}, seed {seed!r}")
        arrays = dict(description["arrays"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{where}: unusable model description ({exc})") from None
    obs_space = space_from(description.get("observation_space"), where)
    act_space = space_from(description.get("action_space"), where)
    state = read_weights(weights, where)
    if vec_env is not None:
        try:
            check_for_correct_spaces(vec_env, obs_space, act_space)
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    try:
        model = SAC("MlpPolicy", vec_env, **hyper, seed=seed, device="cpu", verbose=0, _init_setup_model=False)
        if vec_env is None:
            model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1
            if model.target_entropy == "auto":  # SB3 reads it off the env's action space
                model.target_entropy = float(-np.prod(act_space.shape).astype(np.float32))
        model._setup_model()
        model.policy.load_state_dict(state["policy"])
        model.actor.optimizer.load_state_dict(state["actor_optimizer"])
        model.critic.optimizer.load_state_dict(state["critic_optimizer"])
        with torch.no_grad():
            if model.ent_coef_optimizer is not None:
                model.log_ent_coef.copy_(state["log_ent_coef"])
                model.ent_coef_optimizer.load_state_dict(state["ent_coef_optimizer"])
            else:
                model.ent_coef_tensor.copy_(state["ent_coef_tensor"])
    except Exception as exc:  # noqa: BLE001 - whatever a file's description or tensors make SB3/torch raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ConfigError(f"{where}: weights do not fit the described model ({type(exc).__name__}: "
                          f"{first[:160]})") from None
    for k, v in counters.items():
        setattr(model, k, v)
    for k in _ARRAYS:
        value = _array_from(arrays.get(k), where)
        if value is not None:
            setattr(model, k, value)
    window = model._stats_window_size
    model.ep_info_buffer = deque(description.get("ep_info_buffer", []), maxlen=window)
    model.ep_success_buffer = deque(description.get("ep_success_buffer", []), maxlen=window)
    return model


# --- the replay buffer -------------------------------------------------------------------------------
def replay_buffer_arrays(model) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The filled rows of SB3's replay buffer (``observations``, ``next_observations``, ``actions``,
    ``rewards``, ``dones``, ``timeouts``) and its JSON part (``pos``, ``full``, ``buffer_size``)."""
    rb = model.replay_buffer
    if rb.optimize_memory_usage:
        raise TypeError("a replay buffer with optimize_memory_usage is not saved")
    n = rb.buffer_size if rb.full else rb.pos
    arrays = {k: np.ascontiguousarray(getattr(rb, k)[:n]) for k in BUFFER_ARRAYS}
    return arrays, {"pos": int(rb.pos), "full": bool(rb.full), "buffer_size": int(rb.buffer_size),
                    "n_envs": int(rb.n_envs)}


def restore_replay_buffer(model, arrays: dict[str, np.ndarray], info: dict[str, Any], where: str) -> None:
    """Fill ``model``'s (fresh, empty) replay buffer from :func:`replay_buffer_arrays`' output, after checking
    every array's shape and dtype against the buffer the model built."""
    rb = model.replay_buffer
    try:
        pos, full = info["pos"], info["full"]
        if not (isinstance(pos, int) and isinstance(full, bool) and 0 <= pos < rb.buffer_size
                and info["buffer_size"] == rb.buffer_size and info["n_envs"] == rb.n_envs):
            raise ValueError(f"pos {pos!r}, full {full!r}, size {info['buffer_size']!r} for a buffer of "
                             f"{rb.buffer_size}")
        n = rb.buffer_size if full else pos
        for k in BUFFER_ARRAYS:
            target, value = getattr(rb, k), arrays[k]
            if value.dtype != target.dtype or value.shape != (n, *target.shape[1:]):
                raise ValueError(f"{k}: {value.dtype}{list(value.shape)}, expected {target.dtype}"
                                 f"{[n, *target.shape[1:]]}")
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: replay buffer does not fit the model ({exc})") from None
    for k in BUFFER_ARRAYS:
        getattr(rb, k)[:n] = arrays[k]
    rb.pos, rb.full = pos, full


class SacModels:
    """The SB3 SAC model of a learner (:class:`~tendency.learning.harness.protocols.Learner`'s ``make_model`` and
    ``load_model``): a new one from the run's ``sac`` settings, or the one a checkpoint saved."""

    def make_model(self, vec_env: Any, spec: Any, seed: int) -> Any:
        return make_sac(vec_env, spec.learning, seed)

    def load_model(self, saved: Any, vec_env: Any, *, where: str = "model") -> Any:
        return load_sac(saved.description, saved.weights, vec_env, where=where)
