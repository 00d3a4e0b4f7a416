"""The tendency learner (``--agent tendency``): SAC chooses the driving tendency, the planner inside
:class:`~tendency.learning.env.TendencyEnv` turns it into every executed control.

Besides the shared rows, it logs the reward terms, the tendency's error against the lane ``r_dt`` points
at, and the planner's fallbacks, emergency plans and solve times.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tendency.learning.features import feature_names
from tendency.names import TENDENCY
from tendency.learning.harness.run import RunSpec
from tendency.learning.harness.sac import SacModels
from tendency.learning.harness.summary import rounded
from tendency.agents import TendencyAgent
from tendency.learning.env import TendencyEnv
from tendency.scenarios import make_scenario


@dataclass
class PlannerTotals:
    """Run totals of the planner under training (checkpointed in progress.json)."""

    fallbacks: int = 0  # steps whose control came from a fallback rung
    emergency_steps: int = 0
    solve_ms: list[float] = field(default_factory=list)  # every step's solve time [ms]


class TendencyAccounting:
    """Per step: the planner totals; per log interval: means of the reward terms, speed, tendency error."""

    def __init__(self, totals: PlannerTotals) -> None:
        self.totals = totals
        self._start_interval()

    def _start_interval(self) -> None:
        self.solve_ms: list[float] = []
        self.reward_terms = np.zeros(3)  # speed, proximity, tendency
        self.speed = 0.0
        self.tendency_error = 0.0
        self.fallbacks = 0
        self.steps = 0

    def on_step(self, info: Mapping[str, Any]) -> None:
        ms = float(info["planner_solve_ms"])
        self.totals.solve_ms.append(round(ms, 3))
        self.totals.fallbacks += int(info["fallback"])
        self.totals.emergency_steps += int(info["emergency"])
        self.solve_ms.append(ms)
        self.reward_terms += (info["reward_speed"], info["reward_proximity"], info["reward_tendency"])
        self.speed += float(info["ego_speed"])
        self.tendency_error += abs(float(info["tendency"]) - float(info["target_tendency"]))
        self.fallbacks += int(info["fallback"])
        self.steps += 1

    def record(self, logger) -> None:
        n = max(self.steps, 1)
        for name, value in zip(("speed", "proximity", "tendency"), self.reward_terms):
            logger.record(f"rollout/reward_{name}", value / n)
        logger.record("rollout/speed_mps", self.speed / n)
        logger.record("rollout/tendency_error", self.tendency_error / n)
        logger.record("safety/fallbacks", self.totals.fallbacks)
        logger.record("safety/emergency_steps", self.totals.emergency_steps)
        logger.record("safety/fallback_rate", self.fallbacks / n)
        if self.solve_ms:
            logger.record("time/planner_ms", float(np.mean(self.solve_ms)))
            logger.record("time/planner_p95_ms", float(np.percentile(self.solve_ms, 95)))
        self._start_interval()

    def postfix(self) -> str:
        return f"fb {self.totals.fallbacks} | ms {np.mean(self.totals.solve_ms[-100:]):.1f}"

    def summary(self) -> dict[str, Any]:
        solve = np.asarray(self.totals.solve_ms, dtype=float)
        stats = {"mean": np.mean, "median": np.median, "p95": lambda x: np.percentile(x, 95), "max": np.max}
        return {"fallbacks": self.totals.fallbacks, "emergency_steps": self.totals.emergency_steps,
                "planner_ms": {k: rounded(f(solve)) if solve.size else None for k, f in stats.items()}}


class TendencyLearner(SacModels):
    agent = TENDENCY
    totals_type = PlannerTotals

    def observation_names(self, spec: RunSpec) -> tuple[str, ...]:
        return feature_names(spec.scenario_config.n_lanes, spec.learning.features)

    def build_env(self, spec: RunSpec, *, record: bool = False, seed_schedule: list[int] | None = None):
        """Scenario env + TendencyAgent (planner built once) + features + reward."""
        driving = make_scenario(spec.scenario, spec.variant, config=spec.scenario_config)
        agent = TendencyAgent(0.0, spec.planner_config, n_lanes=spec.scenario_config.n_lanes)
        return TendencyEnv(driving, agent, features=spec.learning.features, reward=spec.learning.reward,
                           seed_schedule=seed_schedule, record=record)

    def accounting(self, totals: PlannerTotals) -> TendencyAccounting:
        return TendencyAccounting(totals)
