"""Closed-loop planner latency on dense-highway, next to a naive reference measured in the same run.

The production planner (multiple shooting, hot start from the shifted plan / interaction model, dual
warm start) drives the ego. On every ``--reference-every``-th step the *same* scene and objective are
also handed to the naive reference (the same NLP in single shooting, cold start), so both are timed on
identical problems on the same machine at the same time.

    python benchmarks/planner_latency.py [--episodes 2] [--steps 300] [--seed 0] [--reference-every 5]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from tendency.evaluation.rollout import episode_seeds
from tendency.resolve import planner_limits_from
from tendency.planning.nmpc import Objective, Rung, TendencyPlanner
from tendency.planning.weights import tendency_lane_weights
from tendency.scenarios import make_scenario


def stats(ms: np.ndarray) -> dict:
    return {"n": int(ms.size), "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300, help="steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tendency", type=float, default=0.5)
    ap.add_argument("--reference-every", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="print the result as JSON too")
    args = ap.parse_args()

    env = make_scenario("dense-highway", duration_s=args.steps * 0.1)
    cfg = planner_limits_from(env.unwrapped.config)
    fast = TendencyPlanner(cfg)
    naive = TendencyPlanner(dataclasses.replace(cfg, transcription="single", hot_start=False))

    fast_ms, fast_paired, naive_ms = [], [], []
    fast_fail = naive_fail = fast_fallback = naive_fallback = non_finite = 0
    for ep_seed in episode_seeds(args.seed, args.episodes):
        env.reset(seed=ep_seed)
        fast.reset()
        for k in range(args.steps):
            scene = env.unwrapped.scene
            impact = fast.select(scene)
            lt = fast.lane_targets(scene, impact)
            objective = Objective(lt.target, tendency_lane_weights(args.tendency, scene.lane_map.n_lanes, cfg.weights.tendency_sigma))
            t0 = time.perf_counter()
            result = fast.plan(scene, objective, impact, lt)
            elapsed = (time.perf_counter() - t0) * 1e3
            fast_ms.append(elapsed)
            fast_fail += len(result.failures)
            fast_fallback += result.rung != Rung.NOMINAL
            non_finite += not np.all(np.isfinite(result.control))
            if k % args.reference_every == 0:
                naive.reset()
                t0 = time.perf_counter()
                ref = naive.plan(scene, objective, impact, lt)
                naive_ms.append((time.perf_counter() - t0) * 1e3)
                fast_paired.append(elapsed)
                naive_fail += len(ref.failures)
                naive_fallback += ref.rung != Rung.NOMINAL
            _, _, terminated, truncated, _ = env.step(result.control.astype(np.float32))
            if terminated or truncated:
                break

    f, fp, n = stats(np.array(fast_ms)), stats(np.array(fast_paired)), stats(np.array(naive_ms))
    print(f"planner latency, closed loop on dense-highway ({args.episodes} episodes, tendency {args.tendency})")
    print(f"{'':34s}{'n':>6s}{'median':>9s}{'p95':>9s}{'p99':>9s}{'max':>9s}  failures  fallbacks")
    print(f"{'hot-started multiple shooting':34s}{f['n']:6d}{f['median_ms']:9.2f}{f['p95_ms']:9.2f}"
          f"{f['p99_ms']:9.2f}{f['max_ms']:9.2f}  {fast_fail:8d}  {fast_fallback:9d}")
    print(f"{'  same, on the reference steps':34s}{fp['n']:6d}{fp['median_ms']:9.2f}{fp['p95_ms']:9.2f}"
          f"{fp['p99_ms']:9.2f}{fp['max_ms']:9.2f}")
    print(f"{'naive: single shooting, cold':34s}{n['n']:6d}{n['median_ms']:9.2f}{n['p95_ms']:9.2f}"
          f"{n['p99_ms']:9.2f}{n['max_ms']:9.2f}  {naive_fail:8d}  {naive_fallback:9d}")
    print(f"speed-up (naive / ours, same steps): median {n['median_ms'] / fp['median_ms']:.1f}x, "
          f"p95 {n['p95_ms'] / fp['p95_ms']:.1f}x")
    print(f"real-time budget 100 ms per step; non-finite controls reaching the vehicle: {non_finite}")
    if args.json:
        print(json.dumps({"ours": f, "ours_paired": fp, "naive": n, "failures": fast_fail, "fallbacks": fast_fallback}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
