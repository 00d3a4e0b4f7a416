# Interaction model with an 8 m IDM minimum gap instead of the paper's 20 m (docs/learning.md, "Measured").
# Usable with `tendency train --config` and `tendency evaluate --config`.
planner:
  idm:
    min_gap: 8.0
