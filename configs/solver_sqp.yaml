# The hard rungs of the failure ladder on the Gauss-Newton SQP (planning/sqp.py: single shooting, daqp QPs
# on screened rows) instead of IPOPT; the relaxed rung stays IPOPT's. docs/design.md, "Solvers".
#   tendency evaluate --agent tendency --scenario dense-highway --variant paper --config configs/solver_sqp.yaml ...
#   python benchmarks/planner_latency.py --solver sqp
planner:
  solver: sqp
