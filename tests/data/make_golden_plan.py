"""Regenerate ``golden_plan.npz`` (the planner's solution of ``golden_scene`` at tendency 0.7, default config).

Run only when the NMPC's problem is changed on purpose (cost weights, constraints), and say so in the commit:
    python tests/data/make_golden_plan.py
"""
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from test_planning import GOLDEN, golden_scene, plan_for  # noqa: E402

from tendency.planning.nmpc import TendencyPlanner  # noqa: E402

result, _ = plan_for(TendencyPlanner(), golden_scene(), 0.7)
np.savez(GOLDEN, states=result.states, controls=result.controls)
print(f"{GOLDEN}: rung {result.rung.name}, cost {result.cost:.4f}")
