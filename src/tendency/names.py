"""The agents' names, as the command line, run directories, checkpoints and model files spell them, and the
bounds every entry point puts on a run's seed and size. One definition, imported by every layer."""
from __future__ import annotations

MPC = "mpc"  # the NMPC baseline, its lane fixed (the paper's "MPC")
TENDENCY = "tendency"  # the driving tendency steering the NMPC: learned, a fixed value or the greedy rule
END_TO_END = "sac-e2e"  # the Soft Actor-Critic driving end to end, no planner (the paper's "RL")
REACTIVE_PLANNER = "reactive-planner"  # a peer: CommonRoad's sampling-based reactive planner (tendency[peers])

PLANNER_AGENTS = (MPC, TENDENCY)  # agents that drive through the NMPC
LEARNED_AGENTS = (TENDENCY, END_TO_END)  # what `tendency train --agent` trains
PEER_AGENTS = (REACTIVE_PLANNER,)  # other groups' planners, driven through the same evaluation (docs/peers.md)
EVALUATED_AGENTS = (MPC, TENDENCY, END_TO_END, *PEER_AGENTS)  # what `tendency evaluate --agent` drives
STRESSED_AGENTS = (MPC, TENDENCY, END_TO_END)  # what `tendency stress` and `tendency falsify` drive

MAX_SEED = 2**32 - 1  # numpy's SeedSequence takes no negative seed; torch and the run records take this range
MAX_EPISODES = 10_000  # per run (or per stress family): every episode's log is held for the metrics
