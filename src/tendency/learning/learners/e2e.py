"""The end-to-end SAC baseline's learner (``--agent sac-e2e``): SAC drives the car directly through the
quintic local trajectory and PID loops of :class:`~tendency.e2e.env.EndToEndEnv`; no planner, no safety layer.

Same SAC and training settings as the tendency learner (``sac``, ``training`` sections); its own settings are
the ``e2e`` section (:class:`~tendency.e2e.config.E2EConfig`). Collisions and road departures end training
episodes and are counted like the tendency learner's (``safety/collisions``, ``training_summary.json``).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from tendency.names import END_TO_END
from tendency.learning.harness.run import RunSpec
from tendency.learning.harness.sac import SacModels
from tendency.e2e.controller import observation_names
from tendency.e2e.env import EndToEndEnv
from tendency.scenarios import make_scenario

REWARD_TERMS = ("speed", "comfort", "lane", "collision", "off_road")  # EndToEndEnv's info["reward_<term>"]


@dataclass
class EndToEndTotals:
    """Run totals of the end-to-end baseline (checkpointed in progress.json)."""

    off_road: int = 0  # training episodes that left the road


class EndToEndAccounting:
    """Per log interval: means of the reward terms, speed, |jerk| and |steering rate|; per run: road departures."""

    def __init__(self, totals: EndToEndTotals) -> None:
        self.totals = totals
        self._start_interval()

    def _start_interval(self) -> None:
        self.terms = np.zeros(len(REWARD_TERMS))
        self.speed = self.jerk = self.steer_rate = 0.0
        self.steps = 0

    def on_step(self, info: Mapping[str, Any]) -> None:
        self.terms += [float(info[f"reward_{k}"]) for k in REWARD_TERMS]
        self.speed += float(info["ego_speed"])
        self.jerk += abs(float(info["jerk"]))
        self.steer_rate += abs(float(info["steer_rate"]))
        self.steps += 1
        if info.get("episode_summary") is not None:
            self.totals.off_road += int(bool(info["episode_summary"]["off_road"]))

    def record(self, logger) -> None:
        n = max(self.steps, 1)
        for name, value in zip(REWARD_TERMS, self.terms):
            logger.record(f"rollout/reward_{name}", value / n)
        logger.record("rollout/speed_mps", self.speed / n)
        logger.record("rollout/abs_jerk_mps3", self.jerk / n)
        logger.record("rollout/abs_steer_rate_radps", self.steer_rate / n)
        logger.record("safety/off_road", self.totals.off_road)
        self._start_interval()

    def postfix(self) -> str:
        return f"off-road {self.totals.off_road}"

    def summary(self) -> dict[str, Any]:
        return {"off_road": self.totals.off_road}


class EndToEndLearner(SacModels):
    agent = END_TO_END
    totals_type = EndToEndTotals

    def observation_names(self, spec: RunSpec) -> tuple[str, ...]:
        return tuple(observation_names(spec.scenario_config.n_lanes))

    def build_env(self, spec: RunSpec, *, record: bool = False, seed_schedule: list[int] | None = None):
        driving = make_scenario(spec.scenario, spec.variant, config=spec.scenario_config)
        return EndToEndEnv(driving, spec.learning.e2e, seed_schedule=seed_schedule, record=record)

    def accounting(self, totals: EndToEndTotals) -> EndToEndAccounting:
        return EndToEndAccounting(totals)
