"""Where a planner step's time goes, closed loop on dense-highway: the solver's pieces per solve, against the
whole step.

``--solver sqp`` (the default planner): every CasADi function evaluation of the Gauss-Newton SQP (roll-out,
residuals, rows and their sparse Jacobians, through ``sqp.Buffered``) and every daqp QP (``qp.solve_qp``) is
timed; the rest of the solver call is its numpy work (condensing the Jacobians, Gauss-Newton Hessian,
screening, line search). ``--solver ipopt``: IPOPT's own timers per solve, split by CasADi's solver statistics
into function evaluations (``t_wall_nlp_f`` / ``_g`` / ``_grad_f`` / ``_jac_g`` / ``_hess_l``) and the rest of
the call (IPOPT's linear algebra with MUMPS, its line search and bookkeeping, CasADi's argument handling). The
remainder of the step (selection, interaction model, step data, hot starts and their ranking, checks, result)
is Python around the solver.

    python benchmarks/planner_profile.py [--solver sqp|ipopt] [--episodes 2] [--steps 300] [--seed 0]
                                         [--codegen none|jit]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from tendency.agents import TendencyAgent
from tendency.episodes import episode_seeds
from tendency.planning import nlp, sqp
from tendency.planning import qp as qp_layer
from tendency.planning.config import CODEGEN, SOLVERS
from tendency.resolve import planner_limits_from
from tendency.scenarios import make_scenario

FUNCTION_TIMERS = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g", "t_wall_nlp_hess_l")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300, help="steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tendency", type=float, default=0.5)
    ap.add_argument("--codegen", choices=CODEGEN, default="none")
    ap.add_argument("--solver", choices=SOLVERS, default="sqp", help="the planner's solver (default: sqp, the default)")
    ap.add_argument("--json", metavar="FILE", help="also write the breakdown as JSON")
    args = ap.parse_args(argv)

    env = make_scenario("dense-highway", duration_s=args.steps * 0.1)
    cfg = dataclasses.replace(planner_limits_from(env.unwrapped.config), codegen=args.codegen, solver=args.solver)
    agent = TendencyAgent(args.tendency, cfg)

    solves: list[dict] = []
    original = nlp.solve
    # the SQP's pieces, summed over the solve in progress
    sqp_ms = {"functions": 0.0, "qp": 0.0, "qps": 0}
    buffered_call, solve_qp = sqp.Buffered.__call__, qp_layer.solve_qp

    def timed_buffered(self, *a):
        t0 = time.perf_counter()
        out = buffered_call(self, *a)
        sqp_ms["functions"] += (time.perf_counter() - t0) * 1e3
        return out

    def timed_qp(*a, **kw):
        t0 = time.perf_counter()
        out = solve_qp(*a, **kw)
        sqp_ms["qp"] += (time.perf_counter() - t0) * 1e3
        sqp_ms["qps"] += 1
        return out

    def timed_solve(problem, *a, **kw):
        sqp_ms.update(functions=0.0, qp=0.0, qps=0)
        t0 = time.perf_counter()
        attempt = original(problem, *a, **kw)
        wall = (time.perf_counter() - t0) * 1e3
        if problem.kind == "sqp":
            functions, qp, qps = sqp_ms["functions"], sqp_ms["qp"], sqp_ms["qps"]
        else:
            stats = problem.solver.stats()
            functions, qp, qps = sum(float(stats.get(k, 0.0)) for k in FUNCTION_TIMERS) * 1e3, 0.0, 0
        solves.append({"wall_ms": wall, "functions_ms": functions, "qp_ms": qp, "qps": qps,
                       "iterations": attempt.iterations, "relaxed": problem.relaxed})
        return attempt

    import tendency.planning.nmpc as nmpc
    nmpc.solve = timed_solve  # the ladder calls nlp.solve through this name
    sqp.Buffered.__call__, qp_layer.solve_qp = timed_buffered, timed_qp  # every CasADi call and QP of the SQP
    step_ms, per_step_solves = [], []
    for ep_seed in episode_seeds(args.seed, args.episodes):
        env.reset(seed=ep_seed)
        agent.reset()
        for _ in range(args.steps):
            before = len(solves)
            t0 = time.perf_counter()
            decision = agent.act(env.unwrapped.scene)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            per_step_solves.append(solves[before:])
            _, _, terminated, truncated, _ = env.step(decision.control.astype(np.float32))
            if terminated or truncated:
                break
    nmpc.solve = original
    sqp.Buffered.__call__, qp_layer.solve_qp = buffered_call, solve_qp

    total = float(np.sum(step_ms))
    wall = sum(s["wall_ms"] for s in solves)
    functions = sum(s["functions_ms"] for s in solves)
    qp = sum(s["qp_ms"] for s in solves)
    iters = np.array([s["iterations"] for s in solves])
    n_solves = np.array([len(s) for s in per_step_solves])
    result = {
        "steps": len(step_ms), "solver": args.solver, "codegen": args.codegen,
        "step_median_ms": float(np.median(step_ms)),
        "share_function_evaluations": functions / total, "share_qp": qp / total,
        "share_solver_rest": (wall - functions - qp) / total, "share_python_outside_solver": (total - wall) / total,
        "solves_per_step_mean": float(np.mean(n_solves)), "iterations_median": float(np.median(iters)),
        "iterations_p95": float(np.percentile(iters, 95)), "solver_ms_per_iteration": wall / max(int(iters.sum()), 1),
        "qps_per_iteration": sum(s["qps"] for s in solves) / max(int(iters.sum()), 1),
    }
    print(f"planner step breakdown, closed loop on dense-highway ({result['steps']} steps, tendency "
          f"{args.tendency}, solver {args.solver}, codegen {args.codegen}); median step "
          f"{result['step_median_ms']:.2f} ms")
    rest = ("rest of the solver call: IPOPT (MUMPS KKT factorisation, line search) and CasADi" if args.solver == "ipopt"
            else "rest of the solver call: numpy (condensed Jacobians, Hessian, screening, line search)")
    shares = [("share_function_evaluations", "CasADi function evaluations (roll-out, rows, residuals, Jacobians)"),
              ("share_qp", "QP solves (daqp, warm-started)"), ("share_solver_rest", rest),
              ("share_python_outside_solver", "Python outside the solver (selection, IDM, hot starts, checks)")]
    for key, label in shares:
        if key != "share_qp" or args.solver == "sqp":
            print(f"  {100 * result[key]:5.1f} %  {label}")
    print(f"  solves per step {result['solves_per_step_mean']:.2f}; iterations per solve median "
          f"{result['iterations_median']:.0f}, p95 {result['iterations_p95']:.0f}; "
          f"{result['solver_ms_per_iteration']:.2f} ms of solver call per iteration"
          + (f", {result['qps_per_iteration']:.2f} QPs per iteration" if args.solver == "sqp" else ""))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
