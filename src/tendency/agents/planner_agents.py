"""The two planner-based agents: the paper's MPC baseline and the tendency-steered NMPC."""
from __future__ import annotations

import math

import numpy as np

from tendency.agents.base import Decision, TendencySource
from tendency.perception.scene import S, SPEED, Scene
from tendency.planning.config import PlannerConfig
from tendency.planning.nmpc import Objective, TendencyPlanner, interaction_progress
from tendency.planning.weights import lane_tendency, tendency_lane_weights
from tendency.prediction.lane_choice import most_open_lane


class TendencyAgent:
    """The proposed policy: interaction model -> tendency -> lane weights -> NMPC."""

    name = "tendency"

    def __init__(self, tendency: TendencySource = 0.0, config: PlannerConfig | None = None,
                 planner: TendencyPlanner | None = None, n_lanes: int = 3):
        self.planner = planner or TendencyPlanner(config, n_lanes)
        self.tendency_source = tendency
        # A source that reads the interaction model (the greedy rule; the online learner's reward) declares
        # ``planner = None`` and gets this agent's planner, so it sees the same IDM settings as the targets.
        if getattr(tendency, "planner", False) is None:
            tendency.planner = self.planner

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


class GreedyTendency:
    """A rule-based tendency: drive toward the lane the interaction model calls most open.

    Each step the IDM roll-out of every lane over ``lookahead_s`` (8 s, longer than the planner's 3 s so the
    leaders' speeds count, not only their gaps) says how far the ego would get; a neighbour lane is taken when
    it promises ``margin_m`` more than the ego's own (:func:`tendency.prediction.lane_choice.most_open_lane`,
    the same rule the learner's ``r_dt`` rewards). Stateless, so it needs no reset. It is the reference the
    learned tendency should at least match.
    """

    def __init__(self, lookahead_s: float = 8.0, margin_m: float = 2.0, planner: TendencyPlanner | None = None):
        self.lookahead_s, self.margin_m = lookahead_s, margin_m
        self.planner = planner  # set by TendencyAgent when left out: the IDM settings are the planner's

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        progress = interaction_progress(self.planner.config, scene, impact, self.lookahead_s)
        lane = most_open_lane(progress, scene.ego_lane, self.margin_m)
        return lane_tendency(lane, scene.lane_map.n_lanes)
