# Interaction model with an 8 m IDM minimum gap instead of the paper's 20 m (docs/learning.md, "Measured":
# the learned tendency then drives +0.71 +- 0.15 m/s faster than the MPC baseline; with 20 m, +0.04 +- 0.17).
# Usable with `tendency train --config` and `tendency evaluate --config`.
planner:
  idm:
    min_gap: 8.0
