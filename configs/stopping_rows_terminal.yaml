# Stopping rows at the end of the plan only (the paper's reading, the default of earlier releases): the ego must be
# able to stop behind the leader of its lane at the end of the horizon, braking at the rate limit behind a leader
# assumed to brake at 6 m/s^2. Leaders that brake harder between two plans can then be hit: in the stress suite's
# hard-brake family (leaders braking at 6-9 m/s^2) this planner has at-fault collisions that the default
# (every-step rows behind a leader braking at 9 m/s^2) does not (docs/stress.md, docs/design.md "Stopping rows").
#   tendency evaluate --agent mpc --scenario dense-highway --config configs/stopping_rows_terminal.yaml ...
#   tendency stress --agent mpc --config configs/stopping_rows_terminal.yaml --families hard-brake ...
planner:
  stopping_rows: terminal
  lead_brake_decel: 6.0
