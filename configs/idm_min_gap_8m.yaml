# Interaction model with an 8 m IDM minimum gap instead of the paper's 20 m. Measured in the previous release,
# when each lane's terminal target was the IDM roll-out's end (planner.lane_goal: interaction) on congested
# traffic: the learned tendency then drove +0.71 +- 0.15 m/s faster than the MPC baseline (with 20 m,
# +0.04 +- 0.17). With today's default lane goals (reach: up to the following constraint) s0 only shapes the
# interaction model's lane choice and hot start. Usable with `tendency train --config` and `tendency evaluate --config`.
planner:
  idm:
    min_gap: 8.0
