"""Train the tendency network for 2 000 steps, then drive one short episode with it.

    python examples/train_2000_steps.py RUN_DIR
    TENDENCY_EXAMPLE_FAST=1 python examples/train_2000_steps.py RUN_DIR   # 300 steps (a smoke test)
"""
import os
import sys

from tendency import TendencyAgent, evaluate, train

FAST = os.environ.get("TENDENCY_EXAMPLE_FAST") == "1"
out = sys.argv[1] if len(sys.argv) > 1 else "runs/example-train"
steps = 300 if FAST else 2000
# short training episodes, and updates from the 200th step on, so a few thousand steps learn something
config = {"training": {"episode_duration_s": 5.0 if FAST else 20.0},
          "sac": {"learning_starts": 100 if FAST else 200}}

run = train("dense-highway", "paper", steps=steps, seeds=(0,), out=out, config=config)
summary = run.summaries[0]
print(f"trained {summary['steps']} steps in {summary['wall_time_s']:.0f} s: {summary['episodes']} episodes, "
      f"{summary['collisions']} collisions")

agent = TendencyAgent.from_model(run.out)  # the run's best seed, loaded as --checkpoint loads it
result = evaluate(agent, "dense-highway", "paper", episodes=1, duration=2.0 if FAST else 10.0, seed=0)
print(f"learned tendency: {result.mean_speed_mps:.2f} m/s, {result.collisions} collisions")
