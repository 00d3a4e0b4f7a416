"""The end-to-end baseline's shared pipeline: observation of a scene and action -> trajectory -> PID inputs.

:class:`E2EController` is used by both the training env (:class:`~tendency.e2e.env.EndToEndEnv`) and the
evaluation agent (:class:`~tendency.e2e.agent.E2EAgent`), so the policy sees the same observation and its
action has the same effect in training and in evaluation.

Observation (float32, ``5 + 8 m`` values for ``m`` lanes, names in :attr:`E2EController.observation_names`):

- ego: ``d_norm = (d - d_mid) / (road width / 2)``, ``heading`` [rad], ``v / v_max``, the last plant
  acceleration divided by ``max_accel`` (>= 0) or ``max_decel`` (< 0), the last plant steering angle
  divided by its bound (the comfort terms of the reward penalise their changes, so they are state);
- for each lane ``j`` (0 = rightmost), its nearest vehicle ahead, then behind, within ``max_distance_m``
  (:func:`~tendency.perception.selection.select_potential_impact`: a car straddling two lanes is seen in
  both): ``present`` (1/0), ``(s - s_ego) / max_distance_m`` clipped to [-1, 1], ``(d - d_ego) / road
  width``, ``(v - v_ego) / v_max``; an absent vehicle reads ``present = 0``, ``+1`` (ahead) or ``-1``
  (behind), the offset of the lane's centre line, and 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from tendency.agents.base import Decision
from tendency.e2e.config import E2EConfig
from tendency.e2e.trajectory import LocalTrajectory, lateral_motion, plan_local_trajectory
from tendency.e2e.tracking import TrajectoryTracker
from tendency.errors import ConfigError
from tendency.perception.scene import D, HEADING, S, SPEED, LaneMap, Scene
from tendency.perception.selection import select_potential_impact
from tendency.planning.nmpc import PlanResult, Rung
from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.control import bicycle_steering_for_plant

EGO_FEATURES = ("d", "heading", "speed", "accel", "steering")
VEHICLE_FEATURES = ("present", "ds", "dd", "dv")
_CLIP_DD, _CLIP_DV, _CLIP_SPEED, _CLIP_D = 2.0, 2.0, 1.5, 1.5  # observation bounds (normalised units)


def observation_names(n_lanes: int) -> list[str]:
    """Names of the observation's entries, in order."""
    names = [f"ego_{f}" for f in EGO_FEATURES]
    for j in range(n_lanes):
        for side in ("front", "rear"):
            names += [f"lane{j}_{side}_{f}" for f in VEHICLE_FEATURES]
    return names


@dataclass(frozen=True)
class ControlStep:
    """One application of the pipeline."""

    trajectory: LocalTrajectory
    target_d: float  # d_s [m]
    accel_command: float  # a_x [m/s^2]
    accel: float  # plant acceleration [m/s^2]
    steering: float  # plant steering angle [rad], positive left


class E2EController:
    """Observation and action -> quintic trajectory -> PID plant inputs, for one scenario (module doc).

    Its only state is the :class:`~tendency.e2e.tracking.TrajectoryTracker` (PID memories, last inputs);
    :meth:`EndToEndEnv.set_state` rebuilds it by taking the episode's actions again.
    """

    def __init__(self, config: E2EConfig | None, scenario: ScenarioConfig) -> None:
        self.config = config = config if config is not None else E2EConfig()
        self.scenario = scenario
        self.lane_map = LaneMap(n_lanes=scenario.n_lanes, lane_width=scenario.lane_width,
                                right_edge=-scenario.lane_width / 2.0, route_length=scenario.route_length)
        lanes = self.lane_map
        self.road_width = lanes.n_lanes * lanes.lane_width
        self.d_mid = 0.5 * (lanes.right_edge + lanes.left_edge)
        self.half_span = 0.5 * (self.road_width - scenario.vehicle.width) - config.edge_margin_m
        if not self.half_span > 0:
            raise ConfigError(f"e2e.edge_margin_m = {config.edge_margin_m!r}: leaves no lateral room on a "
                              f"{self.road_width:g} m road for a {scenario.vehicle.width:g} m wide car")
        self.a_min, self.a_max = config.accel_range or (-scenario.max_decel, scenario.max_accel)
        self.tracker = TrajectoryTracker(config, scenario)
        self.observation_names = observation_names(lanes.n_lanes)
        low, high = self._bounds()
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)

    def reset(self) -> None:
        self.tracker.reset()

    # --- observation -------------------------------------------------------------------------------
    def observe(self, scene: Scene) -> np.ndarray:
        """The policy's observation of ``scene`` (module doc), float32, within :attr:`observation_space`."""
        c, sc, tr = self.config, self.scenario, self.tracker
        ego = scene.ego
        accel_scale = sc.max_accel if tr.accel >= 0 else sc.max_decel
        head = [(ego[D] - self.d_mid) / (0.5 * self.road_width), ego[HEADING], ego[SPEED] / sc.v_max,
                tr.accel / accel_scale, tr.steering / tr.max_steering]
        impact = select_potential_impact(scene, vehicle_width=sc.vehicle.width, ahead_range=c.max_distance_m,
                                         behind_range=c.max_distance_m)
        m = self.lane_map.n_lanes
        rows = np.zeros((m, 2, 4))
        centres = self.lane_map.centres
        for side, (index, states, fill) in enumerate(((impact.front_index, impact.front_states, 1.0),
                                                      (impact.rear_index, impact.rear_states, -1.0))):
            present = index >= 0
            rows[:, side, 0] = present
            rows[:, side, 1] = np.where(present, (states[:, S] - ego[S]) / c.max_distance_m, fill)
            rows[:, side, 2] = (np.where(present, states[:, D], centres) - ego[D]) / self.road_width
            rows[:, side, 3] = np.where(present, (states[:, SPEED] - ego[SPEED]) / sc.v_max, 0.0)
        obs = np.concatenate([np.asarray(head, dtype=float), rows.reshape(-1)]).astype(np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        head_low = [-_CLIP_D, -np.pi / 2, 0.0, -1.0, -1.0]
        head_high = [_CLIP_D, np.pi / 2, _CLIP_SPEED, 1.0, 1.0]
        m = self.lane_map.n_lanes
        low = np.array(head_low + [0.0, -1.0, -_CLIP_DD, -_CLIP_DV] * 2 * m, dtype=np.float32)
        high = np.array(head_high + [1.0, 1.0, _CLIP_DD, _CLIP_DV] * 2 * m, dtype=np.float32)
        return low, high

    # --- action ------------------------------------------------------------------------------------
    def targets(self, scene: Scene, action: np.ndarray) -> tuple[float, float]:
        """``(d_s [m], a_x [m/s^2])`` of an action in ``[-1, 1]^2`` (clipped; see :class:`E2EConfig`)."""
        u = np.asarray(action, dtype=float).reshape(2)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"non-finite action {u!r}")
        u_d, u_a = np.clip(u, -1.0, 1.0)
        lo, hi = self.d_mid - self.half_span, self.d_mid + self.half_span
        if self.config.lateral_reference == "road":
            target_d = self.d_mid + u_d * self.half_span
        else:
            target_d = min(max(float(scene.ego[D]) + u_d * self.config.lateral_range_m, lo), hi)
        a_x = u_a * (self.a_max if u_a >= 0 else -self.a_min)
        return float(target_d), float(a_x)

    def action_for(self, target_d: float, a_x: float = 0.0, ego_d: float = 0.0) -> np.ndarray:
        """Inverse of :meth:`targets` (clipped to ``[-1, 1]``): the action that asks for ``d_s``, ``a_x``."""
        if self.config.lateral_reference == "road":
            u_d = (target_d - self.d_mid) / self.half_span
        else:
            u_d = (target_d - ego_d) / self.config.lateral_range_m
        u_a = a_x / self.a_max if a_x >= 0 else a_x / -self.a_min
        return np.clip(np.array([u_d, u_a], dtype=np.float32), -1.0, 1.0)

    def step(self, scene: Scene, action: np.ndarray) -> ControlStep:
        """Plan the local trajectory of ``action`` from the current state and track it for one step."""
        c, sc, tr = self.config, self.scenario, self.tracker
        target_d, a_x = self.targets(scene, action)
        lat_v, lat_a = lateral_motion(scene.ego, tr.accel, tr.steering, sc.vehicle.length)
        trajectory = plan_local_trajectory(scene.ego, lat_v, lat_a, target_d, a_x, preview_time=c.preview_time_s,
                                           v_max=sc.v_max, heading_speed_floor=c.heading_speed_floor)
        accel, steering = tr.command(trajectory, scene.ego)
        return ControlStep(trajectory, target_d, a_x, accel, steering)

    # --- logging -----------------------------------------------------------------------------------
    def equivalent_control(self, scene: Scene, step: ControlStep) -> np.ndarray:
        """The ``[v, delta_f]`` with the same effect on the plant (what :meth:`DrivingEnv.step_plant` logs)."""
        sc = self.scenario
        return np.array([float(scene.ego[SPEED]) + step.accel * sc.dt,
                         bicycle_steering_for_plant(step.steering, sc.vehicle.wheelbase, sc.vehicle.length)])

    def decision(self, scene: Scene, step: ControlStep, solve_ms: float) -> Decision:
        """A :class:`~tendency.agents.base.Decision` carrying the plant inputs, with a ``PlanResult`` record.

        The record: rung NOMINAL, ``solve_ms`` as given (policy + pipeline), no iterations and no failures,
        zero lane weights, ``states`` = the reference ``[s, d, heading]`` at ``plan_horizon + 1`` points
        ``dt`` apart, ``controls`` = its speed and the bicycle angle of its yaw rate, ``targets`` = the lane
        centres at the reference's ``s(T)``.
        """
        c, sc = self.config, self.scenario
        traj = step.trajectory
        times = np.arange(c.plan_horizon + 1) * sc.dt
        states = traj.states(times)
        v_ref = np.asarray(traj.speed.speed(times[1:]))
        yaw = np.asarray(traj.yaw_rate(times[:-1]))
        delta = np.arctan(sc.vehicle.wheelbase * yaw / np.maximum(v_ref, c.heading_speed_floor))
        m = self.lane_map.n_lanes
        s_end = float(traj.s(c.preview_time_s))
        targets = np.column_stack([np.full(m, s_end), self.lane_map.centres, np.zeros(m)])
        control = self.equivalent_control(scene, step)
        plan = PlanResult(control=control, states=states, controls=np.column_stack([v_ref, delta]),
                          rung=Rung.NOMINAL, status="e2e", solve_ms=float(solve_ms), iterations=0,
                          cost=math.nan, lane_weights=np.zeros(m), targets=targets, failures=())
        return Decision(control=control, plan=plan, tendency=math.nan,
                        plant_input=np.array([step.accel, step.steering]))
