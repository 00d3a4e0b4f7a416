# The paper's own mechanism, Eq. 17/19 literally (docs/learning.md, "Eq. 17 literally"): every lane's terminal
# target is Algorithm 1's, the IDM roll-out's terminal pose (lane_goal: interaction), and the tendency weights all
# of them with the continuous Gaussian weights of its lane coordinate (lane_commitment: 0, no committed lane and
# no hysteresis). Everything else is the default planner. The default instead aims each lane as far as the
# following constraint allows (lane_goal: reach) and commits to one lane with hysteresis (docs/design.md).
#   tendency train --config configs/paper_eq17.yaml ...
#   tendency evaluate --agent tendency --scenario dense-highway --config configs/paper_eq17.yaml ...
planner:
  lane_goal: interaction
  weights:
    lane_commitment: 0.0
