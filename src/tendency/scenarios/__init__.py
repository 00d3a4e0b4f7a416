"""Scenarios: gymnasium environments over a simulator adapter (highway-env today), and exact box geometry.

Importing this package registers ``tendency/DenseHighway-v0``, ``tendency/StaticObstacles-v0`` and
``tendency/CutIn-v0`` with gymnasium; ``gymnasium.make(env_id, variant=..., **config_fields)`` and
:func:`make_scenario` build the same :class:`DrivingEnv`.
"""
from __future__ import annotations

import gymnasium

from tendency.scenarios.config import ScenarioConfig
from tendency.scenarios.env import DrivingEnv
from tendency.scenarios.registry import SCENARIOS, ScenarioSpec, make_scenario, scenario_spec

__all__ = ["SCENARIOS", "DrivingEnv", "ScenarioConfig", "ScenarioSpec", "make_scenario", "scenario_spec"]

for _spec in SCENARIOS.values():
    if _spec.env_id not in gymnasium.registry:
        gymnasium.register(id=_spec.env_id, entry_point="tendency.scenarios.registry:make_scenario",
                           kwargs={"name": _spec.name})
