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

import numpy as np

from tendency.episodes import episode_seeds
from tendency.errors import ConfigError
from tendency.evaluation.agents import AgentFlags
from tendency.evaluation.lookahead import LookaheadAgent, drive_paired, paired_summary
from tendency.evaluation.runner import AgentRecipe
from tendency.sweep import parse_shard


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
        k, n = parse_shard(args.shard)
    except ConfigError as exc:
        print(f"lookahead_headroom: {exc}", file=sys.stderr)
        return 2

    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "episodes.jsonl"
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario=args.scenario,
                         variant=args.variant, duration_s=args.duration)
    greedy, env = recipe.build()
    lookahead = LookaheadAgent(recipe.build()[0], every_s=args.every, horizon_s=args.horizon, hold_s=args.hold,
                               margin_m=args.margin).bind(env)

    def extra(name: str, agent, i: int) -> dict:
        if name != "lookahead":
            return {}
        st = agent.stats
        (args.out / "decisions").mkdir(exist_ok=True)
        np.savez_compressed(args.out / "decisions" / f"episode_{i:03d}.npz", **st.arrays())
        return {"decisions": st.decisions, "overrides": st.overrides,
                "mean_gain_m": float(np.mean(st.gains_m)) if st.gains_m else 0.0}

    drive_paired(env, {"greedy": greedy, "lookahead": lookahead}, episode_seeds(args.seed, args.episodes),
                 range(k, args.episodes, n), log, extra)
    paired = paired_summary(log, "lookahead")
    if paired is None:
        return 0
    rows = paired.pop("rows")
    summary = {"scenario": args.scenario, "variant": args.variant, "seed": args.seed, "episodes": paired["episodes"],
               "duration_s": args.duration, "every_s": args.every, "horizon_s": args.horizon, "hold_s": args.hold, "margin_m": args.margin,
               **paired,
               "overrides_per_decision": sum(r["overrides"] for r in rows) / max(1, sum(r["decisions"] for r in rows))}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"{paired['episodes']} episodes: greedy {paired['greedy_mps']:.2f} m/s, look-ahead "
          f"{paired['lookahead_mps']:.2f} m/s; look-ahead - greedy {paired['lookahead_minus_greedy']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
