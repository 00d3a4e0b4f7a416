"""A training env's state as JSON (``get_state`` / ``set_state`` of the learners' envs): no pickle.

The envs do not serialise their simulator. They keep the episode's seed and the inputs applied since its
reset, and restore by resetting with that seed and applying them again (the simulators are deterministic
given the seed and the inputs). This module holds what both envs share: the seed schedule of
:class:`~tendency.training_env.TrainingEnv`, plain values (numbers, NumPy scalars and arrays)
written with their dtype so that they come back bit-identical, and reading a state.
"""
from __future__ import annotations

import json
from typing import Any

import numpy as np

from tendency.errors import ConfigError

_DTYPES = ("float64", "float32", "int64", "int32", "bool")
_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


def encode_plain(value: Any) -> Any:
    """``None``, a Python number, a NumPy scalar or array, as JSON that :func:`decode_plain` reads back exactly."""
    if value is None or isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, (np.ndarray, np.generic)):
        a = np.asarray(value)
        if a.dtype.name not in _DTYPES:
            raise TypeError(f"dtype {a.dtype} is not saved")
        return {"dtype": a.dtype.name, "shape": list(a.shape), "data": a.reshape(-1).tolist(),
                "scalar": isinstance(value, np.generic)}
    raise TypeError(f"{type(value).__name__} is not plain data")


def decode_plain(value: Any) -> Any:
    if value is None or isinstance(value, (bool, int, float)):
        return value
    if not isinstance(value, dict) or value.get("dtype") not in _DTYPES:
        raise ValueError(f"not a plain value: {str(value)[:80]}")
    a = np.asarray(value["data"], dtype=value["dtype"]).reshape([int(n) for n in value["shape"]])
    return a[()] if value.get("scalar") else a


def schedule_state(env) -> dict[str, Any]:
    """The episode-seed schedule of a :class:`~tendency.training_env.TrainingEnv` env, and the state
    of gymnasium's ``np_random`` (drawn from for the base seed when ``reset()`` had no seed)."""
    rng = env._np_random
    return {"base_seed": env._base_seed, "episode_index": env._episode_index,
            "np_random": None if rng is None else rng.bit_generator.state}


def restore_schedule(env, state: dict[str, Any]) -> None:
    base = state["base_seed"]
    env._base_seed = None if base is None else int(base)
    env._episode_index = int(state["episode_index"])
    if state["np_random"] is None:
        env._np_random = None
    else:
        name = state["np_random"]["bit_generator"]
        if name not in _BIT_GENERATORS:
            raise ValueError(f"bit generator {name!r}")
        rng = np.random.Generator(getattr(np.random, name)())
        rng.bit_generator.state = state["np_random"]
        env._np_random = rng


def read_state(blob: bytes, kind: str) -> dict[str, Any]:
    """The JSON object of a saved env state of ``kind``; anything else is a one-line ConfigError."""
    try:
        state = json.loads(blob)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"env state is not JSON ({exc})") from None
    if not isinstance(state, dict) or state.get("kind") != kind:
        got = state.get("kind") if isinstance(state, dict) else type(state).__name__
        raise ConfigError(f"env state of kind {got!r}, expected {kind!r}")
    return state
