"""highway-env's own environments, unmodified: ``--scenario highway-env:highway-v0`` (and ``highway-fast-v0``,
``merge-v0``).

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

merge-v0 (``MergeEnv``): a main road of 2 lanes (highway-env lanes 0, 1 at ``y = 0, 4 m`` on the segments a-b,
b-c, c-d) and an on-ramp (j-k straight, k-b a ``SineLane``) that joins it as a third lane ("b", "c", 2) at
``y = 8 m`` between nodes b and c and ends at c, closed there by an ``Obstacle``. The same frame makes that lane
our lane 0 (``d = 0``), with its ``extents`` the ``s`` where it begins and ends; lanes 1, 2 are the main lanes,
whole (the main road begins behind every vehicle and ends 90 m past where the episode ends). Vehicles on the
ramp before it becomes that lane are traffic like any other, at ``d < -2 m`` right of the road's edge until they
join. The env's ego starts at 30 m/s in the main road's right lane and the episode ends once the ego is past
``x = 370 m`` (:data:`MERGE_END_X`): our route ends there, so that ending counts as completing it. merge-v0 has
no duration: the time limit is the scenario's ``duration_s``.

merge-v0's reward reads the meta-action: its ``lane_change_reward`` term is ``action in [0, 2]`` (LANE_LEFT,
LANE_RIGHT of ``DiscreteMetaAction``), which a continuous action cannot answer (numpy refuses the truth value
of the comparison). The adapter gives the env's own ``_rewards`` the meta-action a lane change is, in place of
the continuous action (:class:`MetaActionRewards`): LANE_LEFT / LANE_RIGHT on the policy steps of one stock
policy period (1 s, 10 steps) from the step in which the ego's lane index changed, IDLE otherwise; so a lane
change costs the stock return what one stock lane-change action does. Every other term is the env's own.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from functools import lru_cache
from typing import Any

import gymnasium
import highway_env  # noqa: F401 - registers highway-env's environments with gymnasium
import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from tendency.errors import ConfigError
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.simulator import uniform_lane_map
from tendency.scenarios.control import acceleration_for_speed, bicycle_steering_for_plant, plant_steering_for_bicycle

PREFIX = "highway-env:"  # --scenario highway-env:ENV_ID
SIMULATOR = "highway-env"
# Stock environments whose road the lane map describes: straight lanes, or straight lanes of which an outer one
# begins and ends (merge-v0). roundabout-v0, intersection-v0 etc. have roads that curve or cross.
STOCK_ENV_IDS = ("highway-v0", "highway-fast-v0", "merge-v0")
MERGE_ENV_IDS = ("merge-v0",)  # MergeEnv's road (module doc)
# highway-v0's road (HighwayEnv._create_road: straight_road_network(lanes_count, speed_limit=30), lanes of
# StraightLane.DEFAULT_WIDTH and length 10 km); checked against the built road at every reset.
ROAD_SPEED_LIMIT = 30.0  # [m/s]
ROAD_LENGTH = 10000.0  # [m]
EGO_START_SPEED = 25.0  # [m/s] HighwayEnv._create_vehicles places the ego at this speed
# merge-v0's road (MergeEnv._make_road), checked against the built road at every reset:
MERGE_MAIN_SEGMENTS = (("a", "b"), ("b", "c"), ("c", "d"))  # the main road, 2 lanes on each, end to end
MERGE_MAIN_LANES = 2
MERGE_LANE = ("b", "c", 2)  # the ramp's last segment, the lane beside the main road that ends at node c
MERGE_SPEED_LIMIT = 20.0  # [m/s] its lanes' (StraightLane's default; IDM traffic keeps below it)
MERGE_END_X = 370.0  # [m] MergeEnv._is_terminated: the episode ends once the ego is past this x
MERGE_EGO_START_SPEED = 30.0  # [m/s] MergeEnv._make_vehicles places the ego at this speed
MERGE_EGO_LANE = 1  # our lane of the ego's start: the main road's right lane, highway-env's ("a", "b", 1)
# DiscreteMetaAction's indices of the meta-actions merge-v0's reward reads (ACTIONS_ALL)
LANE_LEFT, IDLE, LANE_RIGHT = 0, 1, 2


def make_stock(env_id: str, **kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make(env_id, **kwargs)``, without gymnasium's note that a newer version of the id exists:
    merge-v0 is the env asked for (merge-v1, ``ConnectedLaneMergeEnv``, lets its vehicles see across connected
    lanes: another traffic)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        return gymnasium.make(env_id, **kwargs)


def stock_env_id(scenario: str) -> str:
    """``ENV_ID`` of ``highway-env:ENV_ID``; anything else raises ``ConfigError``."""
    env_id = scenario[len(PREFIX):] if scenario.startswith(PREFIX) else None
    if env_id not in STOCK_ENV_IDS:
        raise ConfigError(f"--scenario: unknown highway-env environment '{scenario}'; allowed: "
                          f"{', '.join(PREFIX + e for e in STOCK_ENV_IDS)}")
    return env_id


@lru_cache(maxsize=None)
def _stock_defaults(env_id: str) -> dict[str, Any]:
    env = make_stock(env_id)
    try:
        return dict(env.unwrapped.config)
    finally:
        env.close()


@dataclasses.dataclass(frozen=True)
class MergeRoad:
    """What the adapter reads of merge-v0's road (:func:`read_merge_road`), in highway-env's ``x`` [m]."""

    lane_width: float  # [m] every lane's
    merge_x: tuple[float, float]  # where the merge lane begins and ends
    ego_x: float  # the ego's start
    n_traffic: int  # vehicles other than the ego


def read_merge_road(base: Any, env_id: str = "merge-v0") -> MergeRoad:
    """merge-v0's road and ego start read from the env ``base`` (just reset); a road that is not MergeEnv's
    (straight main lanes end to end, the merge lane beside the right one) raises a one-line ConfigError."""
    from highway_env.road.lane import StraightLane

    net, width = base.road.network, float(StraightLane.DEFAULT_WIDTH)
    bad = ConfigError(f"--scenario {PREFIX}{env_id}: the env's road is not {MERGE_MAIN_LANES} straight lanes of "
                      f"{width:g} m at {MERGE_SPEED_LIMIT:g} m/s with a merge lane {MERGE_LANE} beside the right "
                      f"one (another highway-env version?)")
    try:
        main = [[net.get_lane((a, b, i)) for a, b in MERGE_MAIN_SEGMENTS] for i in range(MERGE_MAIN_LANES)]
        merge = net.get_lane(MERGE_LANE)
    except (KeyError, IndexError):
        raise bad from None

    def along_x(lane: Any, y: float) -> bool:  # a straight lane of the road's width along +x at this y
        return (isinstance(lane, StraightLane) and lane.start[1] == y and lane.end[1] == y
                and lane.end[0] > lane.start[0] and abs(lane.width_at(0.0) - width) <= 1e-9
                and abs(lane.speed_limit - MERGE_SPEED_LIMIT) <= 1e-9)

    for i, row in enumerate(main):
        if not (all(along_x(lane, i * width) for lane in row)
                and all(a.end[0] == b.start[0] for a, b in zip(row, row[1:]))):
            raise bad
    joins, ends = main[-1][1].start[0], main[-1][1].end[0]  # nodes b and c on the main road
    if not (along_x(merge, MERGE_MAIN_LANES * width) and merge.start[0] == joins and merge.end[0] == ends
            and main[-1][-1].end[0] > MERGE_END_X):
        raise bad
    return MergeRoad(lane_width=width, merge_x=(float(merge.start[0]), float(merge.end[0])),
                     ego_x=float(base.vehicle.position[0]), n_traffic=len(base.road.vehicles) - 1)


@lru_cache(maxsize=None)
def _stock_merge_road(env_id: str) -> MergeRoad:
    env = make_stock(env_id)  # its stock discrete actions: the constructor's reset runs its reward
    try:
        return read_merge_road(env.unwrapped, env_id)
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
    record = {"env_id": env_id,
              "changed": {k: {"stock": stock[k], "used": v, "why": why[k]} for k, v in changed.items()},
              "return": "sum of highway-env's reward over the 10 Hz steps times stock policy_frequency * dt "
                        "(the stock 1 Hz scale); reward_sum is the plain sum"}
    if env_id in MERGE_ENV_IDS:
        record["reward_action"] = ("the env's lane_change_reward reads the DiscreteMetaAction (action in [0, 2]); it "
                                   "is given LANE_LEFT / LANE_RIGHT for one stock policy period from each step in "
                                   "which the ego's lane index changed, IDLE otherwise")
    return record


def stock_config(config: ScenarioConfig, env_config: dict[str, Any] | None = None) -> ScenarioConfig:
    """``config`` with the road, ego limits and episode of the stock env ``config.name``: its lane count and
    4 m lanes, desired speed the top of ``reward_speed_range`` (where highway-env's speed reward saturates),
    ``v_max`` the road's speed limit (or that top, if higher), the plant's limits within ``ContinuousAction``'s
    ranges, the time limit capped at the env's ``duration``, its vehicle count; our traffic generator off.
    ``env_config``: read those from this config (a user's own env of that id) instead of the env's default.
    merge-v0 (module doc): its road read from the env (3 lanes, lane 0 the merge lane with its ``lane_starts`` and
    ``lane_ends``, the route ending where the env ends the episode), its ego start and vehicle count; it has no
    duration, so the time limit is ``config``'s."""
    from highway_env.envs.common.action import ContinuousAction
    from highway_env.road.lane import StraightLane

    env_id = stock_env_id(config.name)
    stock = dict(env_config) if env_config is not None else _stock_defaults(env_id)
    changed = changed_config(env_id, config.dt)
    desired = float(stock["reward_speed_range"][1])
    low, high = ContinuousAction.ACCELERATION_RANGE
    steer = ContinuousAction.STEERING_RANGE[1]
    if env_id in MERGE_ENV_IDS:  # the road of MergeEnv._make_road, which no config key changes
        merge = _stock_merge_road(env_id)
        b, e = (x - merge.ego_x for x in merge.merge_x)
        road = dict(n_lanes=MERGE_MAIN_LANES + 1, lane_width=merge.lane_width, route_length=MERGE_END_X - merge.ego_x,
                    lane_starts=((0, b),), lane_ends=((0, e),), ego_initial_speed=MERGE_EGO_START_SPEED,
                    ego_start_lane=MERGE_EGO_LANE, v_max=max(MERGE_SPEED_LIMIT, desired),
                    duration_s=config.duration_s, n_traffic=merge.n_traffic)
    else:
        road = dict(n_lanes=int(stock["lanes_count"]), lane_width=float(StraightLane.DEFAULT_WIDTH),
                    route_length=ROAD_LENGTH, lane_starts=(), lane_ends=(), ego_initial_speed=EGO_START_SPEED,
                    ego_start_lane=min(config.ego_start_lane, int(stock["lanes_count"]) - 1),
                    v_max=max(ROAD_SPEED_LIMIT, desired), duration_s=min(config.duration_s, float(stock["duration"])),
                    n_traffic=int(stock["vehicles_count"]))
    return dataclasses.replace(
        config, **road, lane_widths=None, sim_frequency=int(changed["simulation_frequency"]),
        ego_desired_speed=desired,
        max_accel=min(config.max_accel, float(high)), max_decel=min(config.max_decel, -float(low)),
        max_steer=min(config.max_steer, round(bicycle_steering_for_plant(steer, config.vehicle.wheelbase,
                                                                          config.vehicle.length), 6)),
        recycle=False)


class MetaActionRewards:
    """An env's ``_rewards`` that reads the ``DiscreteMetaAction`` index (merge-v0's ``lane_change_reward``),
    given ``action`` (the meta-action the adapter sets, :meth:`StockHighwaySimulator.meta_action`) in place of a
    continuous action; a scalar action (a discrete one, the env back on its stock actions) is passed on as is."""

    def __init__(self, rewards: Any, meta_action: Any) -> None:
        self.rewards, self.meta_action = rewards, meta_action

    def __call__(self, action: Any) -> dict[str, float]:
        return self.rewards(action if np.ndim(action) == 0 else self.meta_action())

    @classmethod
    def install(cls, base: Any, meta_action: Any) -> None:
        """On the env ``base`` (once: a second adapter on the same env takes the first one's place)."""
        own = base.__dict__.get("_rewards")
        if isinstance(own, cls):
            own.meta_action = meta_action
        else:
            base._rewards = cls(base._rewards, meta_action)


def _lmap(value: float, low: float, high: float) -> float:
    """``value`` in ``[low, high]`` mapped to ``[-1, 1]`` (the inverse of highway-env's ``utils.lmap``)."""
    return float(np.clip(-1.0 + 2.0 * (value - low) / (high - low), -1.0, 1.0))


class StockHighwaySimulator:
    """A stock highway-env environment seen in Frenet coordinates (the :class:`Simulator` seam).

    Traffic rows: ``road.vehicles`` other than the ego in highway-env's order, then ``road.objects``; ids are
    their index at reset (highway-v0 and merge-v0 neither add nor remove vehicles during an episode).
    """

    def __init__(self, config: ScenarioConfig, env: gymnasium.Env | None = None) -> None:
        """``env``: drive this existing highway-env env (its :func:`changed_config` keys are set on it) instead
        of a new ``gymnasium.make(config.name)``."""
        self.config = config
        self.env_id = stock_env_id(config.name)
        # the config's road (stock_config: the env's lanes, and merge-v0's merge lane with its extents), checked
        # against the env's road at every reset
        self.lane_map = uniform_lane_map(config)
        self.x_start, self.x_end = -ROAD_LENGTH, ROAD_LENGTH
        self.merge = self.env_id in MERGE_ENV_IDS
        if env is None and not self.merge:
            env = make_stock(self.env_id, config=changed_config(self.env_id, config.dt))
        else:
            if env is None:  # made with its stock actions: its reward (run by the constructor's reset) needs them
                env = make_stock(self.env_id)
            if self.merge:
                MetaActionRewards.install(env.unwrapped, self.meta_action)
            env.unwrapped.configure(changed_config(self.env_id, config.dt))
        self.env = env
        self.base = self.env.unwrapped
        self._lane_before = -1  # the ego's highway-env lane index before the step in progress
        self._lane_change: tuple[int, int] | None = None  # (step, meta-action) of the ego's last lane change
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
        self._lane_before, self._lane_change = -1, None  # the env's reset judges no lane change
        self.env.reset(seed=int(seed))
        base = self.base
        if self.merge:
            self._check_merge_road()
        else:
            lanes = base.road.network.lanes_list()
            c = self.config
            if (len(lanes) != c.n_lanes or any(abs(lane.width_at(0.0) - c.lane_width) > 1e-9 for lane in lanes)
                    or any(abs(lane.speed_limit - ROAD_SPEED_LIMIT) > 1e-9 for lane in lanes)):
                raise ConfigError(f"--scenario {PREFIX}{self.env_id}: the env's road is not {c.n_lanes} straight "
                                  f"lanes of {c.lane_width:g} m at {ROAD_SPEED_LIMIT:g} m/s (another highway-env "
                                  f"version?)")
        self._x0 = float(base.vehicle.position[0])
        self._traffic = [v for v in base.road.vehicles if v is not base.vehicle] + list(base.road.objects)
        self.traffic_ids = np.arange(len(self._traffic), dtype=int)
        self.traffic_static = np.array([not isinstance(o, Vehicle) for o in self._traffic], dtype=bool)
        self.traffic_crashes, self._crashed, self._steps = 0, set(), 0
        self._action = np.zeros(2, dtype=np.float32)
        self.last_reward = 0.0
        self.env_terminated = self.env_truncated = False

    def _check_merge_road(self) -> None:
        """merge-v0's road and ego start as the lane map has them (a ConfigError in one line otherwise)."""
        road, lanes = read_merge_road(self.base, self.env_id), self.lane_map
        extent = tuple(x - road.ego_x for x in road.merge_x)
        if (lanes.n_lanes != MERGE_MAIN_LANES + 1 or lanes.lane_width != road.lane_width
                or lanes.extents != (extent, *[(-math.inf, math.inf)] * MERGE_MAIN_LANES)
                or lanes.route_length != MERGE_END_X - road.ego_x):
            raise ConfigError(f"--scenario {PREFIX}{self.env_id}: the env's road (merge lane from x = "
                              f"{road.merge_x[0]:g} to {road.merge_x[1]:g} m, the ego starting at x = "
                              f"{road.ego_x:g} m) is not the scenario config's (lane_starts, lane_ends, "
                              f"route_length)")

    def meta_action(self) -> int:
        """The ``DiscreteMetaAction`` a reward that reads one is given for the policy step in progress
        (:class:`MetaActionRewards`): LANE_LEFT / LANE_RIGHT (highway-env's lane index down / up) for one stock
        policy period from the step in which the ego's lane index changed, IDLE otherwise."""
        lane = int(self.base.vehicle.lane_index[2])
        if self._lane_before >= 0 and lane != self._lane_before:
            self._lane_change = (self._steps, LANE_LEFT if lane < self._lane_before else LANE_RIGHT)
        period = int(round(1.0 / self.return_weight))
        if self._lane_change is not None and self._steps - self._lane_change[0] < period:
            return self._lane_change[1]
        return IDLE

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
        self._lane_before = int(self.base.vehicle.lane_index[2])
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
