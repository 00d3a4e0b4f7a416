"""tendency: safe, self-evolving decision-making and control of autonomous vehicles.

A Soft Actor-Critic learns a scalar *driving tendency* that steers a constrained nonlinear MPC,
hot-started by an IDM traffic-interaction model.

The Python API (docs/api.md)::

    from tendency import make_env, MpcAgent, TendencyAgent, evaluate, train, stress, reproduce, drive

The names are imported on first use, so ``import tendency`` (and the command line) stays light.
"""
from __future__ import annotations

import importlib
import sys
import types
from typing import Any

__version__ = "0.1.0"

# public name -> the module that defines it
_API = {
    "make_env": "tendency.api", "planner_config": "tendency.api", "evaluate": "tendency.api",
    "train": "tendency.api", "resume_training": "tendency.api", "stress": "tendency.api",
    "resume_stress": "tendency.api", "falsify": "tendency.api", "evolve": "tendency.api",
    "reproduce": "tendency.api", "drive": "tendency.api",
    "load_tendency_model": "tendency.api", "EvaluationResult": "tendency.api", "TrainingResult": "tendency.api",
    "StressResult": "tendency.api", "FalsifyResult": "tendency.api", "ReproduceResult": "tendency.api",
    "MpcAgent": "tendency.agents", "TendencyAgent": "tendency.api", "GreedyTendency": "tendency.agents",
    "Decision": "tendency.agents", "ConfigError": "tendency.errors", "PlannerConfig": "tendency.planning.config",
}

__all__ = ["__version__", *_API]


# ``stress`` and ``reproduce`` are also subpackages. Importing a subpackage binds its name on the parent package,
# which would replace the API function of that name; the package refuses that binding, so ``tendency.stress`` is
# always the function and the subpackage is imported by its full name (``from tendency.stress import ...``).
_FUNCTIONS_OVER_SUBPACKAGES = ("stress", "reproduce")


class _Package(types.ModuleType):
    def __setattr__(self, name: str, value: Any) -> None:
        if name in _FUNCTIONS_OVER_SUBPACKAGES and isinstance(value, types.ModuleType):
            return  # the subpackage stays importable through sys.modules
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'tendency' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
