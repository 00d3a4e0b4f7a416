# The stress suite's planner (configs/stopping_rows_every_step.yaml: stopping rows at every step of the plan)
# on the Gauss-Newton SQP (configs/solver_sqp.yaml). README, "Stress suite".
#   tendency stress --agent tendency --config configs/stopping_rows_every_step_sqp.yaml --episodes-per-family 30 --seed 0 --out DIR
planner:
  stopping_rows: every-step
  lead_brake_decel: 9.0
  solver: sqp
