# Every NLP rung of the failure ladder on IPOPT (hot-started multiple shooting with a dual warm start) instead of
# the default Gauss-Newton SQP: the same NLP, the previous default. The tables marked "IPOPT" in the README and
# docs were measured with it. docs/design.md, "Solvers".
#   tendency evaluate --agent tendency --scenario dense-highway --variant paper --config configs/solver_ipopt.yaml ...
#   python benchmarks/planner_latency.py --solver ipopt
planner:
  solver: ipopt
