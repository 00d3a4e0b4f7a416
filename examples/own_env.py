"""Drive a plain highway-env environment (your own, with its own config) with the planner.

    python examples/own_env.py                  # 10 s of highway-fast-v0
    TENDENCY_EXAMPLE_FAST=1 python examples/own_env.py   # 2 s
"""
import os

import gymnasium
import highway_env  # noqa: F401 - registers highway-env's environments

from tendency import drive

FAST = os.environ.get("TENDENCY_EXAMPLE_FAST") == "1"
env = gymnasium.make("highway-fast-v0", config={"vehicles_count": 30})
result = drive(env, "mpc", episodes=1, seed=0, duration=2.0 if FAST else 10.0)
episode = result.episodes[0]
print(f"mpc on highway-fast-v0: {episode['steps']} steps, {result.mean_speed_mps:.2f} m/s, "
      f"{result.collisions} collisions, highway-env return {episode['highway_env']['return']:.2f}")
env.close()
