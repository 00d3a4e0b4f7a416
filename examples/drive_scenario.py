"""Drive the paper's dense highway with the MPC baseline and the greedy tendency; print the headline numbers.

    python examples/drive_scenario.py            # 2 episodes of 20 s each
    TENDENCY_EXAMPLE_FAST=1 python examples/drive_scenario.py   # 1 episode of 2 s (a smoke test)
"""
import os

from tendency import MpcAgent, TendencyAgent, evaluate
from tendency.api import planner_config

FAST = os.environ.get("TENDENCY_EXAMPLE_FAST") == "1"
EPISODES, DURATION = (1, 2.0) if FAST else (2, 20.0)
SCENARIO, VARIANT = "dense-highway", "paper"

# the planner settings `tendency evaluate` uses on this scenario (desired speed, vehicle limits, ...)
planner = planner_config(SCENARIO, VARIANT)
for agent in (MpcAgent(planner), TendencyAgent("greedy", planner)):
    result = evaluate(agent, SCENARIO, VARIANT, episodes=EPISODES, duration=DURATION, seed=0)
    print(f"{agent.name:>8}: {result.mean_speed_mps:.2f} ± {result.speed_std_mps:.2f} m/s, "
          f"{result.collisions} collisions, completion {result.completion_rate:.0%}, "
          f"min gap {result.min_distance_m:.1f} m")
