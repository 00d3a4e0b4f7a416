"""highway-env's own environments, unmodified: ``--scenario highway-env:highway-v0`` (and ``highway-fast-v0``).

The ego drives inside ``gymnasium.make(ENV_ID)``: highway-env's own road, traffic (its ``IDMVehicle`` with
randomised behaviour), vehicle count, episode duration, reward, termination and seeding (``env.reset(seed=...)``
with the episode's seed). Only what a 10 Hz continuous controller needs is changed (:func:`changed_config`,
recorded in config.yaml):

- ``action.type``: ``DiscreteMetaAction`` -> ``ContinuousAction`` (acceleration and steering, with highway-env's
  own ranges ``[-5, 5] m/s^2`` and ``[-pi/4, pi/4] rad``): the planner's ``[v, delta_f]`` becomes the plant's
  acceleration and the steering angle with the same yaw rate (:mod:`tendency.scenarios.control`), normalised
  to ``[-1, 1]`` as ``ContinuousAction`` expects. The ego is then highway-env's plain ``Vehicle`` (kinematic
  bicycle with slip), the plant every other backend drives.
- ``policy_frequency``: 1 Hz -> 10 Hz, the planner's step ``dt = 0.1 s``.
- ``simulation_frequency``: the smallest multiple of 10 Hz that is at least the env's own (highway-v0:
  15 -> 20 Hz, highway-fast-v0: 5 -> 10 Hz), so that a policy step is a whole number of simulation frames and
  the traffic is never integrated more coarsely than highway-env's default.

Reward and return: highway-env computes its reward (in [0, 1] with ``normalize_reward``) after every policy
step, here every 0.1 s. The episode's ``return`` is reported on the stock scale: the sum of the 10 Hz rewards
times ``stock policy_frequency * dt`` (= 0.1), i.e. the reward averaged over each second; a 40 s highway-v0
episode driven perfectly returns 40 as with the stock 1 Hz policy. ``reward_sum`` is the plain 10 Hz sum.

Frames: highway-env's lane ``i`` lies at ``y = i * 4 m`` and ``y`` grows to the right of the driving direction
(its right-lane reward favours the largest index), so our lane ``j`` (0 = rightmost) is highway-env's lane
``n - 1 - j``, ``d = (n - 1) * w - y``, headings negated; ``s = x - x0`` with ``x0`` the ego's start, so the ego
starts at ``s = 0`` as on every backend.
"""
from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from typing import Any

import gymnasium
import highway_env  # noqa: F401 - registers highway-env's environments with gymnasium
import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from tendency.errors import ConfigError
from tendency.perception.scene import LaneMap
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.control import acceleration_for_speed, bicycle_steering_for_plant, plant_steering_for_bicycle

PREFIX = "highway-env:"  # --scenario highway-env:ENV_ID
SIMULATOR = "highway-env"
# Stock environments on a straight road. merge-v0, roundabout-v0, intersection-v0 etc. have curved or joining
# roads that the straight-road lane map cannot describe.
STOCK_ENV_IDS = ("highway-v0", "highway-fast-v0")
# highway-v0's road (HighwayEnv._create_road: straight_road_network(lanes_count, speed_limit=30), lanes of
# StraightLane.DEFAULT_WIDTH and length 10 km); checked against the built road at every reset.
ROAD_SPEED_LIMIT = 30.0  # [m/s]
ROAD_LENGTH = 10000.0  # [m]
EGO_START_SPEED = 25.0  # [m/s] HighwayEnv._create_vehicles places the ego at this speed


def stock_env_id(scenario: str) -> str:
    """``ENV_ID`` of ``highway-env:ENV_ID``; anything else raises ``ConfigError``."""
    env_id = scenario[len(PREFIX):] if scenario.startswith(PREFIX) else None
    if env_id not in STOCK_ENV_IDS:
        raise ConfigError(f"--scenario: unknown highway-env environment '{scenario}'; allowed: "
                          f"{', '.join(PREFIX + e for e in STOCK_ENV_IDS)}")
    return env_id


@lru_cache(maxsize=None)
def _stock_defaults(env_id: str) -> dict[str, Any]:
    env = gymnasium.make(env_id)
    try:
        return dict(env.unwrapped.config)
    finally:
        env.close()


def stock_defaults(env_id: str) -> dict[str, Any]:
    """The env's own default config (a copy)."""
    return dict(_stock_defaults(env_id))


def simulation_frequency(stock_hz: int, policy_hz: int) -> int:
    """The smallest multiple of ``policy_hz`` that is at least ``stock_hz``."""
    return policy_hz * max(1, math.ceil(stock_hz / policy_hz))


def changed_config(env_id: str, dt: float) -> dict[str, Any]:
    """The config keys the adapter sets on the stock env (everything else is the env's default)."""
    stock = _stock_defaults(env_id)
    policy_hz = int(round(1.0 / dt))
    return {"action": {"type": "ContinuousAction"}, "policy_frequency": policy_hz,
            "simulation_frequency": simulation_frequency(int(stock["simulation_frequency"]), policy_hz)}


def config_record(env_id: str, dt: float) -> dict[str, Any]:
    """What config.yaml records: the env, each changed key with the env's own value, and why."""
    stock = _stock_defaults(env_id)
    changed = changed_config(env_id, dt)
    why = {
        "action": "continuous acceleration and steering (highway-env's own ranges) to drive the planner's "
                  "[v, delta_f]; the stock discrete meta-actions cannot",
        "policy_frequency": f"the planner steps every dt = {dt:g} s",
        "simulation_frequency": "a policy step must be a whole number of simulation frames; the smallest "
                                "multiple of the policy frequency not coarser than the env's own",
    }
    return {"env_id": env_id,
            "changed": {k: {"stock": stock[k], "used": v, "why": why[k]} for k, v in changed.items()},
            "return": "sum of highway-env's reward over the 10 Hz steps times stock policy_frequency * dt "
                      "(the stock 1 Hz scale); reward_sum is the plain sum"}


def stock_config(config: ScenarioConfig, env_config: dict[str, Any] | None = None) -> ScenarioConfig:
    """``config`` with the road, ego limits and episode of the stock env ``config.name``: its lane count and
    4 m lanes, desired speed the top of ``reward_speed_range`` (where highway-env's speed reward saturates),
    ``v_max`` the road's speed limit (or that top, if higher), the plant's limits within ``ContinuousAction``'s
    ranges, the time limit capped at the env's ``duration``, its vehicle count; our traffic generator off.
    ``env_config``: read those from this config (a user's own env of that id) instead of the env's default."""
    from highway_env.envs.common.action import ContinuousAction
    from highway_env.road.lane import StraightLane

    env_id = stock_env_id(config.name)
    stock = dict(env_config) if env_config is not None else _stock_defaults(env_id)
    changed = changed_config(env_id, config.dt)
    desired = float(stock["reward_speed_range"][1])
    v_max = max(ROAD_SPEED_LIMIT, desired)
    low, high = ContinuousAction.ACCELERATION_RANGE
    steer = ContinuousAction.STEERING_RANGE[1]
    return dataclasses.replace(
        config, n_lanes=int(stock["lanes_count"]), lane_width=float(StraightLane.DEFAULT_WIDTH), lane_widths=None,
        route_length=ROAD_LENGTH, sim_frequency=int(changed["simulation_frequency"]),
        ego_desired_speed=desired, v_max=v_max, ego_initial_speed=EGO_START_SPEED,
        ego_start_lane=min(config.ego_start_lane, int(stock["lanes_count"]) - 1),
        max_accel=min(config.max_accel, float(high)), max_decel=min(config.max_decel, -float(low)),
        max_steer=min(config.max_steer, round(bicycle_steering_for_plant(steer, config.vehicle.wheelbase,
                                                                          config.vehicle.length), 6)),
        duration_s=min(config.duration_s, float(stock["duration"])),
        n_traffic=int(stock["vehicles_count"]), recycle=False)


def _lmap(value: float, low: float, high: float) -> float:
    """``value`` in ``[low, high]`` mapped to ``[-1, 1]`` (the inverse of highway-env's ``utils.lmap``)."""
    return float(np.clip(-1.0 + 2.0 * (value - low) / (high - low), -1.0, 1.0))


class StockHighwaySimulator:
    """A stock highway-env environment seen in Frenet coordinates (the :class:`Simulator` seam).

    Traffic rows: ``road.vehicles`` other than the ego in highway-env's order, then ``road.objects``; ids are
    their index at reset (highway-v0 neither adds nor removes vehicles during an episode).
    """

    def __init__(self, config: ScenarioConfig, env: gymnasium.Env | None = None) -> None:
        """``env``: drive this existing highway-env env (its :func:`changed_config` keys are set on it) instead
        of a new ``gymnasium.make(config.name)``."""
        self.config = config
        self.env_id = stock_env_id(config.name)
        self.lane_map = LaneMap(n_lanes=config.n_lanes, lane_width=config.lane_width,
                                right_edge=-config.lane_width / 2.0, route_length=config.route_length)
        self.x_start, self.x_end = -ROAD_LENGTH, ROAD_LENGTH
        if env is None:
            env = gymnasium.make(self.env_id, config=changed_config(self.env_id, config.dt))
        else:
            env.unwrapped.configure(changed_config(self.env_id, config.dt))
        self.env = env
        self.base = self.env.unwrapped
        self.stock_policy_frequency = int(_stock_defaults(self.env_id)["policy_frequency"])
        self.traffic_ids = np.zeros(0, dtype=int)
        self.traffic_static = np.zeros(0, dtype=bool)
        self.traffic_crashes = 0
        self.pending_seed: int | None = None  # the seed DrivingEnv.reset was given, for the env's own reset
        self._traffic: list = []
        self._x0 = 0.0
        self._steps = 0
        self._action = np.zeros(2, dtype=np.float32)
        self._crashed: set[int] = set()
        self.last_reward = 0.0
        self.env_terminated = self.env_truncated = False

    # --- episode -----------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, options: dict | None = None) -> None:
        """The env's own reset, seeded with the episode's seed (or one drawn from ``rng`` without one)."""
        seed = self.pending_seed if self.pending_seed is not None else int(rng.integers(2**31 - 1))
        self.pending_seed = None
        self.env.reset(seed=int(seed))
        base = self.base
        lanes = base.road.network.lanes_list()
        c = self.config
        if (len(lanes) != c.n_lanes or any(abs(lane.width_at(0.0) - c.lane_width) > 1e-9 for lane in lanes)
                or any(abs(lane.speed_limit - ROAD_SPEED_LIMIT) > 1e-9 for lane in lanes)):
            raise ConfigError(f"--scenario {PREFIX}{self.env_id}: the env's road is not {c.n_lanes} straight lanes "
                              f"of {c.lane_width:g} m at {ROAD_SPEED_LIMIT:g} m/s (another highway-env version?)")
        self._x0 = float(base.vehicle.position[0])
        self._traffic = [v for v in base.road.vehicles if v is not base.vehicle] + list(base.road.objects)
        self.traffic_ids = np.arange(len(self._traffic), dtype=int)
        self.traffic_static = np.array([not isinstance(o, Vehicle) for o in self._traffic], dtype=bool)
        self.traffic_crashes, self._crashed, self._steps = 0, set(), 0
        self._action = np.zeros(2, dtype=np.float32)
        self.last_reward = 0.0
        self.env_terminated = self.env_truncated = False

    @property
    def time(self) -> float:
        return self._steps * self.config.dt

    @property
    def crashed(self) -> bool:
        """highway-env's own judgement: the ego's ``vehicle.crashed``."""
        return bool(self.base.vehicle.crashed)

    @property
    def return_weight(self) -> float:
        """Factor from the sum of the per-step rewards to the stock-scale return."""
        return self.stock_policy_frequency * self.config.dt

    def cut_in_event(self) -> None:
        return None

    def close(self) -> None:
        self.env.close()

    # --- control -----------------------------------------------------------------------------------
    def _set_action(self, accel: float, steering: float) -> None:
        """``ContinuousAction``'s normalised ``[accel, steering]`` for plant inputs in highway-env's frame."""
        action_type = self.base.action_type
        self._action = np.array([_lmap(accel, *action_type.acceleration_range),
                                 _lmap(steering, *action_type.steering_range)], dtype=np.float32)

    def apply_control(self, v_command: float, delta_f: float) -> None:
        c, ego = self.config, self.base.vehicle
        accel = acceleration_for_speed(v_command, ego.speed, c.dt, c.max_accel, c.max_decel)
        # our heading is highway-env's negated, so is the steering angle
        self._set_action(accel, -plant_steering_for_bicycle(delta_f, c.vehicle.wheelbase, ego.LENGTH))

    def apply_plant_input(self, accel: float, steering: float) -> tuple[float, float]:
        c, ego = self.config, self.base.vehicle
        accel = float(np.clip(accel, max(-c.max_decel, -max(ego.speed, 0.0) / c.dt), c.max_accel))
        bound = plant_steering_for_bicycle(c.max_steer, c.vehicle.wheelbase, ego.LENGTH)
        steering = float(np.clip(steering, -bound, bound))
        self._set_action(accel, -steering)
        return accel, steering

    def advance(self) -> None:
        """One policy step of the stock env (``env.step`` with the pending action)."""
        _, reward, terminated, truncated, _ = self.env.step(self._action)
        self._steps += 1
        self.last_reward = float(reward)
        self.env_terminated, self.env_truncated = bool(terminated), bool(truncated)
        for uid, o in enumerate(self._traffic):
            if getattr(o, "crashed", False) and uid not in self._crashed:
                self._crashed.add(uid)
                self.traffic_crashes += 1

    # --- states ------------------------------------------------------------------------------------
    def _frenet(self, objects: list) -> np.ndarray:
        y_left = (self.config.n_lanes - 1) * self.config.lane_width
        out = np.empty((len(objects), 4))
        out[:, :2] = [o.position for o in objects]
        out[:, 0] -= self._x0
        out[:, 1] = y_left - out[:, 1]
        heading = -np.array([o.heading for o in objects], dtype=float)
        out[:, 2] = (heading + np.pi) % (2.0 * np.pi) - np.pi
        out[:, 3] = [o.speed for o in objects]
        return out

    def ego_state(self) -> np.ndarray:
        return self._frenet([self.base.vehicle])[0]

    def traffic_states(self) -> np.ndarray:
        return self._frenet(self._traffic) if self._traffic else np.zeros((0, 4))

    def traffic_sizes(self) -> np.ndarray:
        if not self._traffic:
            return np.zeros((0, 2))
        return np.array([[o.LENGTH, o.WIDTH] for o in self._traffic], dtype=float)
