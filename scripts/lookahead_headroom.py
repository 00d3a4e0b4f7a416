"""How much faster than the greedy rule can a lane-choosing tendency drive? A clairvoyant look-ahead measures it.

The greedy tendency agent of ``tendency evaluate --agent tendency --tendency greedy`` and the same agent with its
lane chosen by look-ahead in copies of the simulator (:class:`tendency.evaluation.lookahead.LookaheadAgent`)
drive the same episodes; the script prints each one's collisions and mean speed and the paired difference.

    python scripts/lookahead_headroom.py --scenario dense-highway --variant paper --episodes 30 --seed 0 \\
        [--every 2] [--horizon 12] [--hold 4] [--shard K/N] --out DIR

``DIR/decisions/episode_K.npz`` holds every decision's scene and each option's progress
(:meth:`~tendency.evaluation.lookahead.LookaheadStats.arrays`: a privileged teacher's labels);
``DIR/episodes.jsonl`` gets one line per episode and agent (resumable: episodes already there are skipped);
``DIR/summary.json`` the paired table over every episode in the file (run the shards into one DIR, then once more
without ``--shard`` to write the summary; the episodes are not driven again).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

from tendency.episodes import episode_seeds
from tendency.evaluation.agents import AgentFlags
from tendency.evaluation.evolve import paired_difference
from tendency.evaluation.lookahead import LookaheadAgent
from tendency.evaluation.rollout import run_episode
from tendency.evaluation.runner import AgentRecipe


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="dense-highway")
    ap.add_argument("--variant", default="paper")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None, help="[s] per episode (default: the scenario's)")
    ap.add_argument("--every", type=float, default=2.0, help="[s] between look-ahead decisions")
    ap.add_argument("--horizon", type=float, default=12.0, help="[s] each option is driven ahead")
    ap.add_argument("--hold", type=float, default=4.0, help="[s] an option's lane is held before the rule resumes")
    ap.add_argument("--margin", type=float, default=1.0, help="[m] an option must gain over the rule")
    ap.add_argument("--shard", default="0/1", help="K/N: drive every N-th episode from the K-th")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args(argv)
    try:
        k, n = (int(x) for x in args.shard.split("/"))
        if not 0 <= k < n:
            raise ValueError
    except ValueError:
        print(f"--shard: '{args.shard}'; allowed: K/N with 0 <= K < N", file=sys.stderr)
        return 2

    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "episodes.jsonl"
    done = set()
    if log.exists():
        done = {(r["agent"], r["episode"]) for r in map(json.loads, log.read_text().splitlines())}
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario=args.scenario,
                         variant=args.variant, duration_s=args.duration)
    greedy, env = recipe.build()
    lookahead = LookaheadAgent(recipe.build()[0], every_s=args.every, horizon_s=args.horizon, hold_s=args.hold,
                               margin_m=args.margin).bind(env)
    seeds = episode_seeds(args.seed, args.episodes)
    for i in range(k, args.episodes, n):
        for name, agent in (("greedy", greedy), ("lookahead", lookahead)):
            if (name, i) in done:
                continue
            t0 = time.perf_counter()
            s = run_episode(env, agent, seeds[i], keep_traffic=False).summary()
            row = {"agent": name, "episode": i, "seed": seeds[i], "mean_speed_mps": s["mean_speed_mps"],
                   "collided": s["collided"], "off_road": s["off_road"], "wall_s": time.perf_counter() - t0}
            if name == "lookahead":
                st = agent.stats
                row.update(decisions=st.decisions, overrides=st.overrides,
                           mean_gain_m=float(np.mean(st.gains_m)) if st.gains_m else 0.0)
                (args.out / "decisions").mkdir(exist_ok=True)
                np.savez_compressed(args.out / "decisions" / f"episode_{i:03d}.npz", **st.arrays())
            with log.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)

    rows = [json.loads(r) for r in log.read_text().splitlines()]
    by = {(r["agent"], r["episode"]): r for r in rows}
    both = sorted(e for a, e in by if a == "lookahead" and ("greedy", e) in by)
    if not both:
        return 0
    g = np.array([by["greedy", e]["mean_speed_mps"] for e in both])
    la = np.array([by["lookahead", e]["mean_speed_mps"] for e in both])
    summary = {"scenario": args.scenario, "variant": args.variant, "seed": args.seed, "episodes": len(both),
               "every_s": args.every, "horizon_s": args.horizon, "hold_s": args.hold, "margin_m": args.margin,
               "greedy_mps": float(g.mean()), "lookahead_mps": float(la.mean()),
               "lookahead_minus_greedy": paired_difference(la - g),
               "collisions": {a: sum(by[a, e]["collided"] for e in both) for a in ("greedy", "lookahead")},
               "overrides_per_decision": (sum(by["lookahead", e]["overrides"] for e in both)
                                          / max(1, sum(by["lookahead", e]["decisions"] for e in both)))}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    d = summary["lookahead_minus_greedy"]
    print(f"{len(both)} episodes: greedy {g.mean():.2f} m/s, look-ahead {la.mean():.2f} m/s; "
          f"look-ahead - greedy {d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
