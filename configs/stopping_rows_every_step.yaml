# Stopping rows at every step of the plan (RSS-style): at every step the ego, braking at emergency_decel
# (6 m/s^2), can stop behind a leader braking at lead_brake_decel; when braking at the rate limit cannot keep
# that, the planner goes straight to the emergency plan. docs/design.md, "Stopping rows"; the stress suite's
# 300-episode results (README, "Stress suite") use it (with the default solver, the SQP; add `solver: ipopt` for IPOPT).
#   tendency stress --agent tendency --config configs/stopping_rows_every_step.yaml --episodes-per-family 30 --seed 0 --out DIR
#   tendency evaluate --agent tendency --scenario dense-highway --config configs/stopping_rows_every_step.yaml ...
planner:
  stopping_rows: every-step
  lead_brake_decel: 9.0
