# Every NLP rung of the failure ladder on the Gauss-Newton SQP (planning/sqp.py: single shooting, daqp QPs on
# screened rows; the relaxed rung's soft rows as an exact L1 penalty) instead of IPOPT. docs/design.md, "Solvers".
#   tendency evaluate --agent tendency --scenario dense-highway --variant paper --config configs/solver_sqp.yaml ...
#   python benchmarks/planner_latency.py --solver sqp
planner:
  solver: sqp
