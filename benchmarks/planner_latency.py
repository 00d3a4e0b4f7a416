"""Closed-loop planner latency on dense-highway, next to a naive reference measured in the same run.

The production planner (hot start from the shifted plan / interaction model; IPOPT on multiple shooting with a
dual warm start, or ``--solver sqp``; ``--codegen`` picks whether the solver evaluates CasADi's virtual machine or
generated, compiled code) drives the ego, and every step's scene and objective are kept. Then the IPOPT
configuration (the planner before the SQP: IPOPT, no budget, no generated code) is handed the same steps after each episode (with its own warm start from its own previous plans), and on
every ``--reference-every``-th step the naive reference (the same NLP in single shooting, cold start, no
generated code): all are timed on identical problems on the same machine in the same run, each configuration
running alone, as it would in the vehicle (interleaved step by step, each evicts the other's code and data
from the caches, which slowed the SQP's median by half).

    python benchmarks/planner_latency.py [--episodes 2] [--steps 300] [--seed 0] [--reference-every 5]
                                         [--solver sqp|ipopt] [--codegen none|jit] [--step-budget-ms MS]
                                         [--json FILE]

``--solver sqp`` (the default, as ``planner.solver``'s) drives with the Gauss-Newton SQP, ``--solver ipopt`` with
IPOPT; ``--step-budget-ms`` gives the production planner a worst-case step budget (``planner.step_budget_ms``);
unless the production planner is the IPOPT configuration itself, that configuration is timed beside it on the
same steps. Last, the worst-case path: a scene where every NLP rung is infeasible (all of them run out of iterations
or time before the emergency plan answers), timed ``--worst-repeats`` times for both configurations.

``--json FILE`` writes ``median_ms, p95_ms, p99_ms, max_ms`` (production configuration, every step),
``max_over_median`` (the slowest step against the median, same run), ``step_iterations`` (the step's work budget),
``naive_median_ms``, ``speedup_median`` (naive / production, median over the reference steps), ``failures``
(failed solver attempts, each answered by the next rung) and ``unhandled`` (steps whose control was not finite),
plus the settings, the worst-case path (``worst_median_ms``, ``worst_max_ms``) and the IPOPT configuration's
numbers (``today_*``: the keys keep their first name).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import numpy as np

from tendency.episodes import episode_seeds
from tendency.planning.config import CODEGEN, SOLVERS
from tendency.planning.nmpc import Objective, Rung, TendencyPlanner
from tendency.planning.weights import tendency_lane_weights
from tendency.realtime import collector_off
from tendency.resolve import planner_limits_from
from tendency.scenarios import make_scenario


def stats(ms: list[float]) -> dict:
    a = np.asarray(ms, dtype=float)
    if a.size == 0:
        return {"n": 0, "median_ms": float("nan"), "p95_ms": float("nan"), "p99_ms": float("nan"),
                "max_ms": float("nan")}
    return {"n": int(a.size), "median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


class Timed:
    """One planner configuration and what it did on the steps it was handed."""

    def __init__(self, label: str, planner: TendencyPlanner):
        self.label, self.planner = label, planner
        self.ms: list[float] = []
        self.failures = self.fallbacks = self.unhandled = 0

    def plan(self, scene, objective, impact, lane_targets):
        t0 = time.perf_counter()
        result = self.planner.plan(scene, objective, impact, lane_targets)
        self.ms.append((time.perf_counter() - t0) * 1e3)
        self.failures += len(result.failures)
        self.fallbacks += result.rung != Rung.NOMINAL
        self.unhandled += not np.all(np.isfinite(result.control))
        return result


def worst_case_scene():
    """Closing at 12 m/s on a stopped car 1.5 m from the bumper, cars alongside on both sides: no NLP rung has a
    solution (the same scene as the planner tests' worst case)."""
    from tendency.perception.scene import LaneMap, Scene

    traffic = np.array([[6.5, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])
    return Scene(time=0.0, ego=np.array([0.0, 3.5, 0.0, 12.0]), traffic=traffic, lane_map=LaneMap(),
                 traffic_ids=np.arange(3), ego_control=np.array([12.0, 0.0]))


def worst_case_path(planner: TendencyPlanner, repeats: int, tendency: float) -> tuple[list[float], list[int], list[int]]:
    scene = worst_case_scene()
    ms, rungs, iters = [], [], []
    for _ in range(repeats):
        planner.reset()
        impact = planner.select(scene)
        lt = planner.lane_targets(scene, impact)
        objective = Objective(lt.target, tendency_lane_weights(tendency, scene.lane_map.n_lanes,
                                                               planner.config.weights.tendency_sigma))
        t0 = time.perf_counter()
        result = planner.plan(scene, objective, impact, lt)
        ms.append((time.perf_counter() - t0) * 1e3)
        rungs.append(int(result.rung))
        iters.append(result.iterations)
    return ms, rungs, iters


def row(label: str, s: dict, timed: Timed | None = None) -> str:
    line = f"{label:38s}{s['n']:6d}{s['median_ms']:9.2f}{s['p95_ms']:9.2f}{s['p99_ms']:9.2f}{s['max_ms']:9.2f}"
    return line + (f"  {timed.failures:8d}  {timed.fallbacks:9d}" if timed is not None else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300, help="steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tendency", type=float, default=0.5)
    ap.add_argument("--reference-every", type=int, default=5)
    ap.add_argument("--codegen", choices=CODEGEN, default="none",
                    help="production planner: CasADi's virtual machine (none, the default) or compiled code (jit)")
    ap.add_argument("--solver", choices=SOLVERS, default="sqp",
                    help="production planner: the Gauss-Newton SQP (planner.solver: sqp, the default) or IPOPT")
    ap.add_argument("--step-budget-ms", type=float, default=None,
                    help="production planner: worst-case wall-clock budget of a step (planner.step_budget_ms)")
    ap.add_argument("--worst-repeats", type=int, default=20, help="timings of the worst-case path")
    ap.add_argument("--json", type=pathlib.Path, metavar="FILE", help="write the result to FILE as JSON")
    args = ap.parse_args(argv)

    env = make_scenario("dense-highway", duration_s=args.steps * 0.1)
    cfg = planner_limits_from(env.unwrapped.config)
    prod_cfg = dataclasses.replace(cfg, codegen=args.codegen, step_budget_ms=args.step_budget_ms, solver=args.solver)
    budget = "" if args.step_budget_ms is None else f", budget {args.step_budget_ms:g} ms"
    label = "hot-started multiple shooting" if args.solver == "ipopt" else "Gauss-Newton SQP, single shooting"
    prod = Timed(f"{label}, {args.codegen}{budget}", TendencyPlanner(prod_cfg))
    # the IPOPT configuration beside the production one, on the same steps
    today_cfg = dataclasses.replace(prod_cfg, codegen="none", step_budget_ms=None, solver="ipopt")
    today = Timed("  IPOPT configuration: no budget, no codegen", TendencyPlanner(today_cfg)) if today_cfg != prod_cfg else None
    naive = Timed("naive: single shooting, cold", TendencyPlanner(
        dataclasses.replace(cfg, transcription="single", hot_start=False, codegen="none", solver="ipopt")))
    prod_paired: list[float] = []

    # Episode by episode: 1. the production planner drives, every step's inputs kept; 2. the IPOPT configuration and
    # 3. the naive reference are handed the same steps right after. Each configuration runs alone, as it would in
    # the vehicle: interleaved on every step, each evicts the other's code and data from the caches (measured: the
    # SQP's median 3.1 ms interleaved with IPOPT against 2.1 ms alone, on the same steps). Block by block, not
    # phase after phase, so that the machine's speed drifting over the run (it does, on shared machines) enters
    # the same-run ratios as little as possible.
    for ep_seed in episode_seeds(args.seed, args.episodes):
        env.reset(seed=ep_seed)
        prod.planner.reset()
        offset = len(prod.ms)
        steps: list[tuple] = []
        with collector_off():  # as in every closed-loop episode: no garbage-collector pause inside the loop
            for k in range(args.steps):
                scene = env.unwrapped.scene
                impact = prod.planner.select(scene)
                lt = prod.planner.lane_targets(scene, impact)
                objective = Objective(lt.target, tendency_lane_weights(args.tendency, scene.lane_map.n_lanes,
                                                                       cfg.weights.tendency_sigma))
                steps.append((scene, objective, impact, lt))
                result = prod.plan(scene, objective, impact, lt)
                _, _, terminated, truncated, _ = env.step(result.control.astype(np.float32))
                if terminated or truncated:
                    break
        if today is not None:
            today.planner.reset()  # its own warm start from its own previous plans, on the same scenes
            with collector_off():
                for step in steps:
                    today.plan(*step)
        with collector_off():
            for k, step in enumerate(steps):
                if k % args.reference_every == 0:
                    naive.planner.reset()
                    naive.plan(*step)
                    prod_paired.append(prod.ms[offset + k])

    f, fp, n = stats(prod.ms), stats(prod_paired), stats(naive.ms)
    speedup = n["median_ms"] / fp["median_ms"] if fp["n"] else float("nan")
    compiled = prod.planner.compiled
    print(f"planner latency, closed loop on dense-highway ({args.episodes} episodes, tendency {args.tendency}, "
          f"solver {args.solver}, codegen {args.codegen}"
          f"{'' if compiled or args.codegen == 'none' else ': NOT compiled, fell back'})")
    print(f"{'':38s}{'n':>6s}{'median':>9s}{'p95':>9s}{'p99':>9s}{'max':>9s}  failures  fallbacks")
    print(row(prod.label, f, prod))
    out = {"median_ms": f["median_ms"], "p95_ms": f["p95_ms"], "p99_ms": f["p99_ms"], "max_ms": f["max_ms"],
           "naive_median_ms": n["median_ms"], "speedup_median": speedup, "failures": prod.failures,
           "unhandled": prod.unhandled, "steps": f["n"], "fallbacks": prod.fallbacks, "codegen": args.codegen,
           "compiled": compiled, "solver": args.solver, "episodes": args.episodes, "seed": args.seed, "tendency": args.tendency,
           "step_budget_ms": args.step_budget_ms, "max_over_median": f["max_ms"] / f["median_ms"],
           "step_iterations": prod_cfg.step_iterations}
    if today is not None:
        t = stats(today.ms)
        ratio = t["median_ms"] / f["median_ms"]
        print(row(today.label, t, today))
        print(f"{'  ratio IPOPT / production':38s}{'':6s}{ratio:9.2f}{t['p95_ms'] / f['p95_ms']:9.2f}"
              f"{t['p99_ms'] / f['p99_ms']:9.2f}{t['max_ms'] / f['max_ms']:9.2f}")
        out.update(today_median_ms=t["median_ms"], today_p95_ms=t["p95_ms"], today_p99_ms=t["p99_ms"],
                   today_max_ms=t["max_ms"], today_failures=today.failures, today_unhandled=today.unhandled,
                   ratio_today_median=ratio, ratio_today_p99=t["p99_ms"] / f["p99_ms"])
    print(row("  production, on the reference steps", fp))
    print(row(naive.label, n, naive))
    print(f"speed-up (naive / production, same steps): median {speedup:.1f}x, p95 {n['p95_ms'] / fp['p95_ms']:.1f}x")
    print(f"slowest step / median (same run): {f['max_ms'] / f['median_ms']:.1f}x; the step's work budget: "
          f"{prod_cfg.step_iterations} nominal iterations (planner.step_iterations)")
    print(f"real-time budget 100 ms per step; non-finite controls reaching the vehicle: {prod.unhandled}")
    # the worst-case path: every NLP rung infeasible, the emergency plan answers. As configured, a pre-check (the
    # every-step stopping rows', or the stopping gap of a relaxed plan) sees that no plan can pass and skips the
    # solves; with the terminal stopping rows and without the stopping-gap check (the second rows) every NLP rung
    # is solved to its end: the longest a step's NLP rungs can take
    print(f"worst-case path (every NLP rung infeasible), {args.worst_repeats} repeats:")
    for key, timed, solved_label in (("worst", prod, "  the same, terminal rows, every rung solved"),
                                     ("today_worst", today, "  IPOPT, terminal rows, every rung solved")):
        if timed is None:
            continue
        unchecked = TendencyPlanner(dataclasses.replace(timed.planner.config, relaxed_min_stop_gap=None,
                                                        stopping_rows="terminal", lead_brake_decel=6.0))
        for suffix, planner, label in (("", timed.planner, timed.label), ("_solved", unchecked, solved_label)):
            with collector_off():
                ms, rungs, iters = worst_case_path(planner, args.worst_repeats, args.tendency)
            w = stats(ms)
            print(row(label, w) + f"  rung {max(rungs)}, {max(iters)} iterations")
            out.update({f"{key}{suffix}_median_ms": w["median_ms"], f"{key}{suffix}_max_ms": w["max_ms"]})
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
