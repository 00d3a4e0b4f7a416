"""How the planner's failure ladder answers erratic tendencies: the situation of early training.

Before SAC's first update the tendency learner explores with uniform-random tendencies; every change of
tendency can ask the planner for a lane change into any gap. This drives the tendency agent with a new
uniform-random tendency every ``--hold-s`` seconds (one random stream per run seed) and counts, over all
steps, the rung that produced each control, the failed attempts by kind, the collisions and the closest
approach. It is how the lane-change rules of docs/design.md ("Lane changes keep the following rule") were
measured; a release that raises the fallback or emergency counts here has made exploration less safe.

    python scripts/random_tendency_ladder.py --variant congested --episodes 4 --steps 300 --seed 0
"""
from __future__ import annotations

import argparse
import collections
import json

import numpy as np

from tendency.agents import TendencyAgent
from tendency.episodes import episode_seeds
from tendency.resolve import planner_limits_from
from tendency.scenarios import make_scenario


def failure_kind(message: str) -> str:
    """'rung:status' -> a short category (the solver status, or the check that refused the solution)."""
    rung, _, status = message.partition(":")
    if "unable to stop behind its leader" in status:
        return f"{rung}:ends unable to stop behind a leader"
    return f"{rung}:{status.split('(')[0].strip()}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="dense-highway")
    ap.add_argument("--variant", default="congested")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--steps", type=int, default=300, help="steps per episode (0.1 s each)")
    ap.add_argument("--hold-s", type=float, default=1.0, help="seconds each random tendency is held")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = ap.parse_args(argv)

    env = make_scenario(args.scenario, variant=args.variant, duration_s=args.steps * 0.1)
    cfg = planner_limits_from(env.unwrapped.config)
    rng = np.random.default_rng(args.seed)
    current = {"tendency": 0.0}
    agent = TendencyAgent(lambda scene, impact, targets: current["tendency"], cfg)
    hold = max(int(round(args.hold_s / 0.1)), 1)
    rungs: collections.Counter = collections.Counter()
    failures: collections.Counter = collections.Counter()
    deferred = collisions = steps = 0
    min_gap = np.inf
    for ep_seed in episode_seeds(args.seed, args.episodes):
        env.reset(seed=ep_seed)
        agent.reset()
        for k in range(args.steps):
            if k % hold == 0:
                current["tendency"] = float(rng.uniform(-1.0, 1.0))
            decision = agent.act(env.unwrapped.scene)
            plan = decision.plan
            steps += 1
            rungs[plan.rung.name.lower()] += 1
            deferred += "deferred" in plan.status
            failures.update(failure_kind(f) for f in plan.failures)
            _, _, terminated, truncated, info = env.step(decision.control.astype(np.float32))
            min_gap = min(min_gap, float(info.get("min_gap_m", np.inf)))
            if info.get("collided"):
                collisions += 1
            if terminated or truncated:
                break
    result = {"scenario": args.scenario, "variant": args.variant, "episodes": args.episodes, "steps": steps,
              "rungs": dict(rungs), "deferred_lane_changes": deferred, "failures": dict(failures),
              "collisions": collisions, "min_gap_m": round(min_gap, 3)}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.scenario}/{args.variant}: {steps} steps, {args.episodes} episodes, random tendency every "
              f"{args.hold_s:g} s")
        print("  rungs:      " + ", ".join(f"{k} {v}" for k, v in sorted(rungs.items())))
        print(f"  deferred lane changes: {deferred}; collisions: {collisions}; closest approach {min_gap:.2f} m")
        for kind, n in failures.most_common():
            print(f"  failed attempt  {kind}: {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
