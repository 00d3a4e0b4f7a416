# Every NLP rung of the failure ladder on CasADi's IPOPT (MUMPS; hot-started multiple shooting with its own dual
# warm start) instead of the default Gauss-Newton SQP (planning/sqp.py) — the default before the real-time planner,
# ~3.5x slower per step (README, "Benchmarks"; docs/design.md, "The Gauss-Newton SQP").
#   tendency evaluate --agent tendency --scenario dense-highway --variant paper --config configs/solver_ipopt.yaml ...
#   python benchmarks/planner_latency.py --solver ipopt
planner:
  solver: ipopt
