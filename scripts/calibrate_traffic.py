"""Calibrate the vehicle count of dense-highway's `paper` variant on the MPC baseline.

For each count, evaluates ``--agent mpc`` on ``--variant paper`` with ``scenario.n_traffic`` set to it and
prints the MPC's mean speed ± std over the episodes (the paper: 8.93 ± 1.74 m/s over 30 runs). The run
directories stay under ``--out`` (one per count), so every number here can be re-read and redrawn.

    python scripts/calibrate_traffic.py --counts 6 9 12 15 20 25 30 --episodes 10 --seed 0 --out runs/calibration
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

from tendency.cli import main as tendency_main

PAPER_MPC = (8.93, 1.74)  # [m/s] mean speed and std of the paper's MPC over 30 runs (Table, CARLA)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", required=True)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in args.counts:
        run = args.out / f"n{n:02d}"
        if not (run / "metrics.json").exists():
            cfg = args.out / f"n{n:02d}.yaml"
            cfg.write_text(f"scenario:\n  n_traffic: {n}\n")
            code = tendency_main(["evaluate", "--agent", "mpc", "--scenario", "dense-highway", "--variant", "paper",
                                  "--episodes", str(args.episodes), "--seed", str(args.seed), "--config", str(cfg),
                                  "--out", str(run)])
            if code:
                return code
        m = json.loads((run / "metrics.json").read_text())
        rows.append({"n_traffic": n, "episodes": m["episodes"], "mean_speed_mps": m["mean_speed_mps"],
                     "speed_std_mps": m["speed_std_mps"], "collision_rate": m["collision_rate"],
                     "fallbacks": m["planner"]["fallbacks"]})
    (args.out / "calibration.json").write_text(json.dumps({"paper_mpc": PAPER_MPC, "rows": rows}, indent=2))
    print(f"| vehicles | MPC mean speed ± std [m/s] | collisions | fallback steps |  (paper: {PAPER_MPC[0]} ± {PAPER_MPC[1]})")
    print("| --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['n_traffic']} | {r['mean_speed_mps']:.2f} ± {r['speed_std_mps']:.2f} | "
              f"{100 * r['collision_rate']:.0f} % | {r['fallbacks']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
