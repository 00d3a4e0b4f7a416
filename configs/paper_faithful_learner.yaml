# The paper-faithful tendency learner (docs/learning.md, "Paper-faithful learner"): exactly the paper's 2m-entry
# state s^eps = [D_1, L_1, ..., D_m, L_m] (no speed features, no interaction-model progress entries) and r_dt at
# the paper's magnitude (kappa = 1: r_dt spans +-10 per step, as Eq. 31), pointing at the lane with the widest
# front gap (the only rule that state can see). The planner is the default one. Usable with `tendency train --config`.
features:
  ego_speed: false
  relative_speeds: false
  interaction_progress: false
reward:
  tendency_scale: 1.0
  open_lane_rule: gap
