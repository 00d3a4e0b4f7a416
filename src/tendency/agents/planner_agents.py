"""The two planner-based agents: the paper's MPC baseline and the tendency-steered NMPC."""
from __future__ import annotations

import math

import numpy as np

from tendency.agents.base import Decision, TendencySource
from tendency.perception.scene import S, SPEED, Scene
from tendency.planning.config import PlannerConfig
from tendency.planning.nmpc import Objective, TendencyPlanner
from tendency.planning.weights import tendency_lane_weights


class TendencyAgent:
    """The proposed policy: interaction model -> tendency -> lane weights -> NMPC."""

    name = "tendency"

    def __init__(self, tendency: TendencySource = 0.0, config: PlannerConfig | None = None,
                 planner: TendencyPlanner | None = None, n_lanes: int = 3):
        self.planner = planner or TendencyPlanner(config, n_lanes)
        self.tendency_source = tendency

    def reset(self) -> None:
        self.planner.reset()
        if hasattr(self.tendency_source, "reset"):
            self.tendency_source.reset()

    def tendency_for(self, scene: Scene, impact, lane_targets) -> float:
        src = self.tendency_source
        value = float(src(scene, impact, lane_targets)) if callable(src) else float(src)
        # A learned source could emit a NaN: fall back to "keep the middle" rather than feed it to the planner.
        return float(np.clip(value, -1.0, 1.0)) if math.isfinite(value) else 0.0

    def act(self, scene: Scene) -> Decision:
        planner = self.planner
        impact = planner.select(scene)
        cfg = planner.config
        lane_targets = planner.lane_targets(scene, impact)
        tendency = self.tendency_for(scene, impact, lane_targets)
        weights = tendency_lane_weights(tendency, scene.lane_map.n_lanes, cfg.weights.tendency_sigma)
        plan = planner.plan(scene, Objective(lane_targets.target, weights), impact, lane_targets)
        return Decision(plan.control, plan, tendency)


class MpcAgent:
    """The paper's MPC baseline: same NMPC and constraints, objective "maximise forward speed along the
    middle lane" -- a terminal target in the middle lane as far ahead as the desired speed allows, no
    interaction model, no tendency."""

    name = "mpc"

    def __init__(self, config: PlannerConfig | None = None, planner: TendencyPlanner | None = None,
                 n_lanes: int = 3):
        self.planner = planner or TendencyPlanner(config, n_lanes)

    def reset(self) -> None:
        self.planner.reset()

    def act(self, scene: Scene) -> Decision:
        planner, cfg = self.planner, self.planner.config
        impact = planner.select(scene)
        m = scene.lane_map.n_lanes
        middle = (m - 1) // 2
        # free-road progress: accelerate at the rate limit up to the desired speed, then hold it
        v = max(scene.ego[SPEED], 0.0)
        progress = 0.0
        for _ in range(cfg.horizon):
            v = min(v + cfg.accel_rate * cfg.dt, cfg.desired_speed)
            progress += v * cfg.dt
        targets = np.zeros((m, 3))
        targets[:, 0] = scene.ego[S] + progress
        targets[:, 1] = scene.lane_map.centres
        weights = np.zeros(m)
        weights[middle] = 1.0
        plan = planner.plan(scene, Objective(targets, weights), impact, None)
        return Decision(plan.control, plan, float("nan"))



def lane_tendency(lane: int, n_lanes: int) -> float:
    """The tendency whose weights peak on ``lane`` (inverse of ``lane_coordinate``)."""
    return 2.0 * lane / max(n_lanes - 1, 1) - 1.0


class GreedyTendency:
    """A rule-based tendency: the lane whose interaction-model target lies furthest ahead.

    Only the ego's lane and its neighbours compete (one lane change at a time), and another lane must
    beat the current choice by ``switch_gain_m`` to be taken (hysteresis against dithering). This is the
    interaction model's own best guess: a reference the learned tendency should at least match.
    """

    def __init__(self, switch_gain_m: float = 5.0):
        self.switch_gain_m = switch_gain_m
        self._lane: int | None = None

    def reset(self) -> None:
        self._lane = None

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        m = scene.lane_map.n_lanes
        ego_lane = scene.ego_lane
        progress = lane_targets.target[:, 0]
        candidates = [j for j in (ego_lane - 1, ego_lane, ego_lane + 1) if 0 <= j < m]
        best = max(candidates, key=lambda j: progress[j])
        current = self._lane if self._lane in candidates else ego_lane
        if progress[best] > progress[current] + self.switch_gain_m:
            current = best
        self._lane = current
        return lane_tendency(current, m)
