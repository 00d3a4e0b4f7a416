"""Agents turn a scene into a control: the planner with some local objective."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from tendency.perception.scene import Scene
from tendency.perception.selection import ImpactSet
from tendency.planning.nmpc import PlanResult
from tendency.prediction.idm import LaneTargets


@dataclass(frozen=True)
class Decision:
    control: np.ndarray  # (2,) [v, delta_f] for the vehicle
    plan: PlanResult
    tendency: float  # nan for agents without one
    # (2,) raw plant inputs [accel m/s^2, steering rad (left > 0)]: when set, run_episode drives the env with
    # ``step_plant`` instead of ``step(control)`` (the end-to-end baseline; ``control`` is then its equivalent)
    plant_input: np.ndarray | None = None


class Agent(Protocol):
    name: str

    def reset(self) -> None: ...

    def act(self, scene: Scene) -> Decision: ...


# A tendency source: a constant, or a callable (the learned network) evaluated each step.
TendencySource = float | Callable[[Scene, ImpactSet, LaneTargets], float]
