"""``DrivingEnv``: the raw gymnasium environment of every scenario (action = the planner's ``[v, delta_f]``).

The env owns what is backend-independent: action/observation spaces, the structured
:class:`~tendency.perception.scene.Scene`, exact collision and road-departure checks, episode ends and
``info``. The simulated world itself is a :class:`~tendency.scenarios.simulator.Simulator`, the backend
``config.simulator`` names (highway-env, SUMO or a CommonRoad replay).
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tendency.errors import ConfigError
from tendency.perception.scene import D, HEADING, S, SPEED, LaneMap, Scene, local_road
from tendency.collision import box_corners, boxes_overlap, min_box_distance
from tendency.scenarios.control import bicycle_steering_for_plant
from tendency.scenarios.config import SIMULATORS, ScenarioConfig
from tendency.scenarios.simulator import Simulator

OBS_FEATURES = ("present", "s", "d", "heading", "speed")  # columns of each observation row
_OBS_SPEED_BOUND = 50.0  # [m/s]
_OBS_LATERAL_MARGIN = 50.0  # [m] beyond the road edges
# A contact is not the ego's fault when it is rear-ended in its own lane after holding that lane this long
# (it did not cut in in front of the other car): see DrivingEnv.at_fault.
REAR_END_LANE_HOLD_S = 2.0
# [m/s] lateral speed toward the ego above which a vehicle behind it counts as changing into its lane
MERGING_LATERAL_SPEED = 0.2
# nuPlan's at-fault rule (DrivingEnv.at_fault_nuplan), with nuPlan's thresholds:
NUPLAN_STOPPED_SPEED = 0.05  # [m/s] at or below this a vehicle counts as stopped
NUPLAN_BEHIND_ANGLE_DEG = 150.0  # [deg] a track whose centre is this far off the ego's heading, seen from its rear
# axle, is behind the ego


def make_simulator(config: ScenarioConfig) -> Simulator:
    """The backend ``config.simulator`` names, built for ``config``. Imported on use: SUMO, CommonRoad and
    highway-env are optional or heavy, and a run needs only its own."""
    if config.simulator == "highway":
        from tendency.scenarios.highway import HighwaySimulator

        return HighwaySimulator(config)
    if config.simulator == "sumo":
        from tendency.scenarios.sumo import SumoSimulator

        return SumoSimulator(config)
    if config.simulator == "replay":
        from tendency.scenarios.replay import ReplaySimulator

        return ReplaySimulator(config)
    if config.simulator == "highway-env":
        from tendency.scenarios.stock_highway import StockHighwaySimulator

        return StockHighwaySimulator(config)
    if config.simulator == "interactive":
        from tendency.scenarios.interactive import InteractiveSimulator

        return InteractiveSimulator(config)
    raise ConfigError(f"scenario setting 'simulator' = {config.simulator!r}; allowed: {', '.join(SIMULATORS)}")


class DrivingEnv(gym.Env):
    """A straight multi-lane road driving scenario (any simulator backend, Frenet interface).

    Action ``[v, delta_f]`` (float32): the speed [m/s] the ego should have at the end of the step and
    the front-wheel angle [rad] of the planner's kinematic bicycle (wheelbase ``config.vehicle.wheelbase``).
    The plant gets ``a = clip((v - v_now) / dt, -max_decel, max_accel)`` and the steering angle with the
    same yaw rate (:func:`~tendency.scenarios.control.plant_steering_for_bicycle`).

    Observation (float32, shape ``(1 + max_observed, 5)``): row 0 the ego ``[1, s, d, heading, speed]``,
    then the ``max_observed`` traffic vehicles nearest to the ego in the same layout, zero rows padded;
    absolute Frenet coordinates. The full structured scene is :attr:`scene`.

    :meth:`step_plant` is the second way in: raw plant inputs ``(accel, steering)`` with no planner command
    (the end-to-end baseline, :mod:`tendency.e2e`); both end a step the same way.

    Reward (placeholder): ego speed / ``v_max``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: ScenarioConfig | None = None, render_mode: str | None = None,
                 simulator: Simulator | None = None) -> None:
        self.config = config = config if config is not None else ScenarioConfig()
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"unknown render_mode {render_mode!r}; allowed: None, rgb_array")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / config.dt)}
        # ``simulator``: an adapter built by the caller (e.g. around a user's own highway-env env)
        self._sim: Simulator = simulator if simulator is not None else make_simulator(config)
        self.lane_map: LaneMap = self._sim.lane_map
        # a curved road's world frame: the boxes are rectangles there, so the contact checks are exact there
        self._frame = None
        if self.lane_map.curved:
            from tendency.curvilinear import CurvilinearFrame

            self._frame = CurvilinearFrame(self.lane_map, self._sim.x_start, self._sim.x_end)
        self._world_boxes: tuple[Scene, np.ndarray, np.ndarray] | None = None  # the last scene's, in that frame
        self.action_space = spaces.Box(low=np.array([0.0, -config.max_steer], dtype=np.float32),
                                       high=np.array([config.v_max, config.max_steer], dtype=np.float32),
                                       dtype=np.float32)
        row_low = np.array([0.0, self._sim.x_start, self.lane_map.right_edge - _OBS_LATERAL_MARGIN,
                            -np.pi, -_OBS_SPEED_BOUND], dtype=np.float32)
        row_high = np.array([1.0, self._sim.x_end, self.lane_map.left_edge + _OBS_LATERAL_MARGIN,
                             np.pi, _OBS_SPEED_BOUND], dtype=np.float32)
        rows = 1 + config.max_observed
        self._obs_low, self._obs_high = np.tile(row_low, (rows, 1)), np.tile(row_high, (rows, 1))
        self.observation_space = spaces.Box(low=self._obs_low, high=self._obs_high, dtype=np.float32)
        self._scene: Scene | None = None
        self._steps = 0
        self._stopped_s: float | None = None
        self._collided_ever = False
        self._lane, self._lane_since = -1, 0.0  # the ego's lane and the scene time it entered it
        self._in_contact: set[int] = set()  # traffic ids the ego's box overlapped in the previous scene
        self._merge_lane: int | None = None  # the lane that ends which the ego started in, until it left it
        self._merged: bool | None = None  # whether it left that lane before its end (None: it started in none)

    # --- gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._sim.reset(self.np_random, options)
        self._steps, self._stopped_s, self._collided_ever = 0, None, False
        control = np.array([float(self._sim.ego_state()[SPEED]), 0.0])
        self._scene = self._build_scene(control)
        # The ego is placed in its start lane, it did not change into it: that lane counts as held (a replay's
        # ego starts where the recorded driver was; a recorded follower close behind is not one it cut in on).
        self._lane, self._lane_since = self._scene.ego_lane, float(self._scene.time) - REAR_END_LANE_HOLD_S
        self._in_contact = set()
        start_lane = self._scene.ego_lane
        ends = math.isfinite(self.lane_map.lane_extent(start_lane)[1])
        self._merge_lane, self._merged = (start_lane, False) if ends else (None, None)
        collided, min_gap = self._contact(self._scene)
        info = self._info(collided=collided, off_road=self._off_road(self._scene), route_end=False,
                          standstill=False, completed=False, min_gap=min_gap)
        return self._observe(self._scene), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._scene is None:
            raise RuntimeError("call reset() before step()")
        command = np.asarray(action, dtype=float).reshape(2)
        if not np.all(np.isfinite(command)):
            raise ValueError(f"non-finite action {command!r}")
        command = np.clip(command, self.action_space.low, self.action_space.high)
        self._sim.apply_control(float(command[0]), float(command[1]))
        return self._advance(command)

    def step_plant(self, accel: float, steering: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step with raw plant inputs: acceleration [m/s^2] and the plant's steering angle [rad], positive
        = turn left (see :meth:`HighwaySimulator.apply_plant_input` for the clipping). Same 5-tuple as
        :meth:`step`; the scene's ``ego_control`` holds the equivalent ``[v, delta_f]`` (speed at the end of
        the step, kinematic-bicycle angle with the same yaw rate)."""
        if self._scene is None:
            raise RuntimeError("call reset() before step_plant()")
        if not (math.isfinite(accel) and math.isfinite(steering)):
            raise ValueError(f"non-finite plant input accel={accel!r}, steering={steering!r}")
        speed = float(self._scene.ego[SPEED])
        accel, steering = self._sim.apply_plant_input(float(accel), float(steering))
        c = self.config
        command = np.array([speed + accel * c.dt,
                            bicycle_steering_for_plant(steering, c.vehicle.wheelbase, c.vehicle.length)])
        return self._advance(command)

    def _advance(self, command: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance the simulator one policy step (plant inputs already set) and judge the new scene."""
        self._sim.advance()
        self._steps += 1
        c = self.config
        scene = self._scene = self._build_scene(command)

        collided, min_gap = self._contact(scene)
        self._collided_ever |= collided
        at_fault = collided and self.at_fault(scene)
        # nuPlan judges each track once, at the first scene of its contact with the ego
        touching = self._touching(scene)
        new = touching & ~np.isin(scene.traffic_ids, list(self._in_contact))
        at_fault_nuplan = bool(new.any()) and self.at_fault_nuplan(scene, new, static=self._sim.traffic_static)
        self._in_contact = set(scene.traffic_ids[touching].tolist())
        if scene.ego_lane != self._lane:
            self._lane, self._lane_since = scene.ego_lane, float(scene.time)
        off_road = self._off_road(scene)
        if self._merged is False and scene.ego_lane != self._merge_lane and not off_road:
            self._merged = True  # in a lane that goes on before the one it left ended (off_road: past its end)
        route_end = bool(scene.ego[0] >= c.route_length)
        # Time since the ego came to a stop (None while moving).
        if scene.ego[SPEED] < c.standstill_speed:
            self._stopped_s = 0.0 if self._stopped_s is None else self._stopped_s + c.dt
        else:
            self._stopped_s = None
        standstill = bool(self._stopped_s is not None and self._stopped_s >= c.standstill_time_s - 1e-9
                          and self._road_blocked_ahead(scene))
        # a scenario with a goal region (the interactive benchmark) ends when the ego reaches it
        goal_time = getattr(self._sim, "goal_time_s", None)
        goal = goal_time is not None
        terminated = bool((collided and c.end_on_collision) or off_road or route_end or standstill or goal)
        truncated = bool(not terminated and self._steps >= c.max_steps)
        completed = bool((truncated or route_end or standstill or goal) and not self._collided_ever and not off_road)
        info = self._info(collided=collided, off_road=off_road, route_end=route_end, standstill=standstill,
                          completed=completed, min_gap=min_gap)
        info["at_fault_collision"] = bool(at_fault)
        if hasattr(self._sim, "goal_time_s"):
            info["goal_reached"] = goal
            info["time_to_goal_s"] = float(goal_time) if goal else None
        info["at_fault_nuplan_collision"] = bool(at_fault_nuplan)
        if self._merged is not None:
            info["merged"] = bool(self._merged)
        reward = float(scene.ego[SPEED] / c.v_max)
        return self._observe(scene), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._scene is None:
            return None
        from tendency.scenarios.render import render_top_down

        return render_top_down(self._scene, self.config, self._sim.traffic_static)

    # --- structured access -------------------------------------------------------------------------
    @property
    def scene(self) -> Scene:
        """The current scene ``s^f`` (all traffic, stable ids, lane map, last applied control)."""
        if self._scene is None:
            raise RuntimeError("call reset() before reading the scene")
        return self._scene

    @property
    def simulator(self) -> Simulator:
        """The backend that moves the world."""
        return self._sim

    def cut_in_event(self) -> dict[str, float] | None:
        """What the scripted cut-in realised (:meth:`Simulator.cut_in_event`); None without one."""
        return self._sim.cut_in_event()

    def human_reference(self) -> dict[str, np.ndarray] | None:
        """A replay's recorded drive of the human the ego replaces (``ReplaySimulator.human_reference``);
        None for the generated scenarios."""
        reference = getattr(self._sim, "human_reference", None)
        return reference() if reference is not None else None

    def handovers(self) -> dict[str, np.ndarray] | None:
        """A reactive replay's handovers of recorded vehicles to IDM (``ReplaySimulator.handovers``); None
        elsewhere (no reactive replay)."""
        if not getattr(self._sim, "reactive", False):
            return None
        return self._sim.handovers()

    def close(self) -> None:
        self._sim.close()
        super().close()

    @property
    def traffic_static(self) -> np.ndarray:
        """(n,) bool, aligned with ``scene.traffic``: which rows are stationary obstacles."""
        return self._sim.traffic_static

    # --- internals ---------------------------------------------------------------------------------
    def _build_scene(self, control: np.ndarray) -> Scene:
        ego = self._sim.ego_state()
        lanes = self.lane_map
        if lanes.varying_width:  # lanes that change width along the road: the scene's map is the road around the ego
            lanes = local_road(lanes, float(ego[S]), self.config.vehicle.length)
        return Scene(time=self._sim.time, ego=ego, traffic=self._sim.traffic_states(),
                     lane_map=lanes, traffic_ids=self._sim.traffic_ids.copy(),
                     ego_control=np.asarray(control, dtype=float).copy(), traffic_size=self._sim.traffic_sizes())

    def _boxes(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """The ego's box ``[x, y, heading]`` and the traffic's (n, 3) where the contact checks run: road coordinates
        on a straight road, the world on a curved one (:mod:`tendency.curvilinear`)."""
        if self._frame is None:
            return scene.ego[:3], scene.traffic[:, :3]
        cached = self._world_boxes
        if cached is not None and cached[0] is scene:  # the contact and touching checks of one step share them
            return cached[1], cached[2]
        world = self._frame.boxes_to_world(np.vstack([scene.ego[None, :3], scene.traffic[:, :3]]))
        self._world_boxes = (scene, world[0], world[1:])
        return world[0], world[1:]

    def _contact(self, scene: Scene) -> tuple[bool, float]:
        """(ego overlaps any traffic box, exact bumper-to-bumper distance to the nearest box [m])."""
        geo = self.config.vehicle
        if scene.traffic.shape[0] == 0:
            return False, float("inf")
        ego_box, boxes = self._boxes(scene)
        sizes = scene.traffic_sizes(geo.length, geo.width)
        collided = bool(boxes_overlap(ego_box, boxes, geo.length, geo.width, sizes[:, 0], sizes[:, 1]).any())
        gap = 0.0 if collided else min_box_distance(ego_box, boxes, geo.length, geo.width, sizes[:, 0], sizes[:, 1])
        return collided, gap

    def at_fault(self, scene: Scene) -> bool:
        """Whether the ego's contact in ``scene`` counts against it.

        Rule: every contact is the ego's fault except being hit from behind in its own lane after the ego has
        held that lane for ``REAR_END_LANE_HOLD_S`` (so it did not just cut in in front of the other car; the
        lane it starts in counts as held from the start). Hit from behind: each vehicle its box overlaps has its
        centre behind the ego's and is either within half a lane of the ego's lateral position (a follower in
        its lane) or moving sideways toward the ego by more than ``MERGING_LATERAL_SPEED`` (a car behind it
        changing into its lane: its front meets the ego's rear or rear side).
        A vehicle ahead of the ego's centre — the ego's front or front side involved — is always the ego's
        fault, a car cutting in ahead included."""
        geo = self.config.vehicle
        if scene.traffic.shape[0] == 0:
            return False
        sizes = scene.traffic_sizes(geo.length, geo.width)
        hit = boxes_overlap(*self._boxes(scene), geo.length, geo.width, sizes[:, 0], sizes[:, 1])
        others = scene.traffic[hit]
        if others.shape[0] == 0:
            return False
        half_lane = 0.5 * scene.lane_map.widths[scene.ego_lane]
        offset = others[:, D] - scene.ego[D]
        in_lane = np.abs(offset) < half_lane
        toward = -np.sign(offset) * others[:, SPEED] * np.sin(others[:, HEADING]) > MERGING_LATERAL_SPEED
        behind = (others[:, 0] < scene.ego[0]) & (in_lane | toward)
        held = scene.ego_lane == self._lane and scene.time - self._lane_since >= REAR_END_LANE_HOLD_S - 1e-9
        return not (bool(behind.all()) and held)

    def at_fault_nuplan(self, scene: Scene, judged: np.ndarray | None = None, *,
                        static: np.ndarray | None = None) -> bool:
        """Whether a contact in ``scene`` is the ego's fault under nuPlan's rule (its ``no_ego_at_fault_collisions``
        metric), judged for the traffic rows ``judged`` (bool mask; default: every row the ego's box overlaps).

        Each contact is classified in nuPlan's order: the ego stopped (speed <= ``NUPLAN_STOPPED_SPEED``): not at
        fault; the other stopped: at fault; the other's centre behind the ego (more than
        ``NUPLAN_BEHIND_ANGLE_DEG`` off the ego's heading, seen from its rear axle, ``wheelbase / 2`` behind the
        box centre): an active rear collision, not at fault; the ego's front bumper (the segment between its front
        corners) touching the other's box: an active front collision, at fault; else a lateral collision, at
        fault only while the ego straddles lanes (its corners in more than one lane) or is off the road.
        ``static`` (bool per traffic row): stationary obstacles, stopped tracks whatever their speed."""
        geo = self.config.vehicle
        touching = self._touching(scene)
        judged = touching if judged is None else np.asarray(judged, dtype=bool) & touching
        if not judged.any():
            return False
        if scene.ego[SPEED] <= NUPLAN_STOPPED_SPEED:
            return False
        sizes = scene.traffic_sizes(geo.length, geo.width)[judged]
        others = scene.traffic[judged]
        stopped = others[:, SPEED] <= NUPLAN_STOPPED_SPEED
        if static is not None:
            stopped |= np.asarray(static, dtype=bool)[judged]
        heading = float(scene.ego[HEADING])
        forward = np.array([math.cos(heading), math.sin(heading)])
        rear_axle = scene.ego[:2] - 0.5 * geo.wheelbase * forward
        to_other = others[:, :2] - rear_axle
        cos_angle = (to_other @ forward) / np.maximum(np.linalg.norm(to_other, axis=1), 1e-9)
        behind = cos_angle < math.cos(math.radians(NUPLAN_BEHIND_ANGLE_DEG))
        bumper = np.array([*(scene.ego[:2] + 0.5 * geo.length * forward), heading])
        front = boxes_overlap(bumper, others[:, :3], 1e-6, geo.width, sizes[:, 0], sizes[:, 1])
        corners = box_corners(scene.ego[:2], heading, geo.length, geo.width)
        straddles = len(set(np.atleast_1d(scene.lane_map.lane_of(corners[:, 1])).tolist())) > 1
        lateral_fault = straddles or self._off_road(scene)
        fault = np.where(stopped, True, np.where(behind, False, front | lateral_fault))
        return bool(fault.any())

    def _touching(self, scene: Scene) -> np.ndarray:
        """(n,) bool: the traffic rows whose boxes the ego's box overlaps."""
        geo = self.config.vehicle
        if scene.traffic.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        sizes = scene.traffic_sizes(geo.length, geo.width)
        return boxes_overlap(*self._boxes(scene), geo.length, geo.width, sizes[:, 0], sizes[:, 1])

    def _off_road(self, scene: Scene) -> bool:
        geo, lanes = self.config.vehicle, self.lane_map
        corners = box_corners(scene.ego[:2], scene.ego[HEADING], geo.length, geo.width)
        d = corners[:, 1]
        # the road's edges where each corner is (one pair where lanes keep their width)
        right, left = lanes.edges_at(corners[:, 0]) if lanes.varying_width else (lanes.right_edge, lanes.left_edge)
        if np.any(d < right) or np.any(d > left):
            return True
        # a corner in a lane before it begins or past its end
        return bool(lanes.has_extents and not np.all(lanes.lane_exists(lanes.lane_of(d), corners[:, 0])))

    def _road_blocked_ahead(self, scene: Scene) -> bool:
        """Whether stationary obstacles close every lane within ``standstill_block_range_m`` ahead."""
        static = self._sim.traffic_static
        if not static.any():
            return False
        obstacles = scene.traffic[static]
        gap = obstacles[:, 0] - scene.ego[0] - self.config.vehicle.length
        ahead = obstacles[(gap >= -self.config.vehicle.length / 2.0) & (gap <= self.config.standstill_block_range_m)]
        closed = set(np.atleast_1d(self.lane_map.lane_of(ahead[:, D])).tolist()) if len(ahead) else set()
        return len(closed) == self.lane_map.n_lanes

    def _observe(self, scene: Scene) -> np.ndarray:
        n_obs = self.config.max_observed
        obs = np.zeros((1 + n_obs, 5), dtype=np.float32)
        obs[0, 0], obs[0, 1:] = 1.0, scene.ego
        if n_obs and scene.traffic.shape[0]:
            rel = scene.traffic[:, :2] - scene.ego[:2]
            nearest = np.argsort(np.einsum("ij,ij->i", rel, rel), kind="stable")[:n_obs]
            obs[1:1 + len(nearest), 0] = 1.0
            obs[1:1 + len(nearest), 1:] = scene.traffic[nearest]
        return np.clip(obs, self._obs_low, self._obs_high)

    def _info(self, *, collided: bool, off_road: bool, route_end: bool, standstill: bool, completed: bool,
              min_gap: float) -> dict[str, Any]:
        scene = self._scene
        return {
            "time": float(scene.time),
            "collided": bool(collided),
            "off_road": bool(off_road),
            "route_end": bool(route_end),
            "standstill": bool(standstill),
            "completed": bool(completed),
            "min_gap_m": float(min_gap),
            "ego_speed": float(scene.ego[SPEED]),
            "ego_lane": int(scene.ego_lane),
            "traffic_crashes": int(self._sim.traffic_crashes),
        }
