# The fastest planner measured here (docs/design.md, "Solvers"): the Gauss-Newton SQP on every NLP rung, its
# functions generated as C and compiled once (cached; without a working compiler it falls back to CasADi's
# virtual machine with a warning). Same problem, same ladder, iteration caps only: runs stay reproducible.
#   tendency evaluate --agent tendency --scenario dense-highway --variant paper --config configs/realtime.yaml ...
#   python benchmarks/planner_latency.py --solver sqp --codegen jit
planner:
  solver: sqp
  codegen: jit
