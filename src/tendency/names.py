"""The agents' names, as the command line, run directories, checkpoints and model files spell them, and the
bounds every entry point puts on a run's seed and size. One definition, imported by every layer."""
from __future__ import annotations

MPC = "mpc"  # the NMPC baseline, its lane fixed (the paper's "MPC")
TENDENCY = "tendency"  # the driving tendency steering the NMPC: learned, a fixed value or the greedy rule
END_TO_END = "sac-e2e"  # the Soft Actor-Critic driving end to end, no planner (the paper's "RL")

PLANNER_AGENTS = (MPC, TENDENCY)  # agents that drive through the NMPC
LEARNED_AGENTS = (TENDENCY, END_TO_END)  # what `tendency train --agent` trains
EVALUATED_AGENTS = (MPC, TENDENCY, END_TO_END)  # what `tendency evaluate --agent` drives

MAX_SEED = 2**32 - 1  # numpy's SeedSequence takes no negative seed; torch and the run records take this range
MAX_EPISODES = 10_000  # per run (or per stress family): every episode's log is held for the metrics
