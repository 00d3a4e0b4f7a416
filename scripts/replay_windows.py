"""Replay every CommonRoad window of a directory with one agent: every tracked vehicle of every window as ego.

Runs ``tendency evaluate --scenario commonroad --scenario-file FILE`` for each ``*.xml`` / ``*.xml.gz`` file of
``--data`` (one run directory per window under ``--out``, skipped when it already has its metrics, so an
interrupted sweep continues), then prints the totals over all episodes: collisions and at-fault collisions (ours
and nuPlan's rule),
the ego's mean speed against the replaced human's (paired by episode, mean ± standard error), and the minimum
bumper gaps of the ego and of the humans. ``--out/summary.json`` keeps them.

    python scripts/replay_windows.py --data DIR --agent mpc --out runs/ngsim-mpc
    python scripts/replay_windows.py --data DIR --agent tendency --out runs/ngsim-tendency [--config FILE]
    python scripts/replay_windows.py ... --shard 0/2 & python scripts/replay_windows.py ... --shard 1/2  # parallel
    python scripts/replay_windows.py --data DIR --agent mpc --reactive --out runs/ngsim-mpc-reactive

``--reactive``: recorded vehicles hand over to IDM once within their braking distance of the ego (``tendency
evaluate --reactive``); the summary then also counts the handovers and the contacts among traffic.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np
import yaml

from tendency.errors import ConfigError
from tendency.sweep import evaluate_each, parse_shard
from tendency.scenarios.commonroad import SUFFIXES, load_recording


def window_files(data: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in data.iterdir() if any(p.name.endswith(s) for s in SUFFIXES))


def window_name(path: pathlib.Path) -> str:
    name = path.name
    for suffix in sorted(SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def summarise(runs: list[pathlib.Path]) -> dict:
    """Totals over every episode of the runs (each a ``tendency evaluate`` directory of one window)."""
    episodes = []
    for run in runs:
        metrics = json.loads((run / "metrics.json").read_text())
        config = yaml.safe_load((run / "config.yaml").read_text())
        recording = load_recording(config["scenario_config"]["scenario_file"])
        for ep, vehicle in zip(metrics["per_episode"], config["replaced_vehicles"]):
            # the human's distance over the ego's steps, from the first to the last scene the ego acted in
            human_s = recording.states[list(recording.ids).index(vehicle), :, 0]
            human_distance = float(human_s[ep["steps"] - 1] - human_s[0])
            episodes.append({**ep, "window": run.name, "replaced_vehicle": vehicle,
                             "human": {**ep["human"], "distance_m": human_distance}})
    diff = np.array([ep["speed_vs_human_mps"] for ep in episodes])
    gaps = [ep["min_distance_m"] for ep in episodes if np.isfinite(ep["min_distance_m"])]
    human_gaps = [ep["human"]["min_distance_m"] for ep in episodes if np.isfinite(ep["human"]["min_distance_m"])]
    return {
        "windows": len(runs),
        "episodes": len(episodes),
        "collisions": int(sum(ep["collided"] for ep in episodes)),
        "at_fault_collisions": int(sum(ep["at_fault_collision"] for ep in episodes)),
        "at_fault_episodes": [(ep["window"], ep["replaced_vehicle"]) for ep in episodes if ep["at_fault_collision"]],
        "at_fault_nuplan_collisions": int(sum(ep.get("at_fault_nuplan_collision", False) for ep in episodes)),
        "at_fault_nuplan_episodes": [(ep["window"], ep["replaced_vehicle"]) for ep in episodes
                                     if ep.get("at_fault_nuplan_collision", False)],
        "collision_episodes": [(ep["window"], ep["replaced_vehicle"], ep["at_fault_collision"]) for ep in episodes
                               if ep["collided"]],
        "off_road": int(sum(ep["off_road"] for ep in episodes)),
        "distance_m": float(np.mean([ep["distance_m"] for ep in episodes])),
        "human_distance_m": float(np.mean([ep["human"]["distance_m"] for ep in episodes])),
        "mean_speed_mps": float(np.mean([ep["mean_speed_mps"] for ep in episodes])),
        "human_mean_speed_mps": float(np.mean([ep["human"]["mean_speed_mps"] for ep in episodes])),
        "speed_vs_human_mps": {"mean": float(diff.mean()), "se": float(diff.std(ddof=1) / np.sqrt(len(diff))),
                               "faster": int(np.sum(diff > 0))},
        "min_distance_m": float(min(gaps)),
        "median_min_distance_m": float(np.median(gaps)),
        "human_min_distance_m": float(min(human_gaps)),
        "human_median_min_distance_m": float(np.median(human_gaps)),
        "fallback_steps": int(sum(ep["fallbacks"] for ep in episodes)),
        "emergency_steps": int(sum(ep["emergency_steps"] for ep in episodes)),
        "steps": int(sum(ep["steps"] for ep in episodes)),
        **({"handovers": int(sum(ep["handovers"] for ep in episodes)),
            "traffic_crashes": int(sum(ep["traffic_crashes"] for ep in episodes))}
           if episodes and all("handovers" in ep for ep in episodes) else {}),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, required=True, help="directory of CommonRoad windows")
    ap.add_argument("--agent", required=True, help="as tendency evaluate --agent")
    ap.add_argument("--tendency", default=None, type=lambda text: text if text == "greedy" else float(text),
                    help="as tendency evaluate --tendency")
    ap.add_argument("--config", default=None, help="as tendency evaluate --config (e.g. configs/solver_ipopt.yaml)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reactive", action="store_true", help="as tendency evaluate --reactive")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--shard", default=None, metavar="K/N",
                    help="run only every N-th window from the K-th (0-based), for N processes in parallel; "
                         "without --shard the remaining windows are run and all of them summarised")
    args = ap.parse_args(argv)
    files = window_files(args.data)
    try:
        shard = parse_shard(args.shard)
    except ConfigError as exc:
        print(f"replay_windows: {exc}", file=sys.stderr)
        return 2
    if not files:
        print(f"replay_windows: no {' or '.join(SUFFIXES)} files in '{args.data}'", file=sys.stderr)
        return 2
    def evaluate_kwargs(path: pathlib.Path) -> dict:
        return {"agent": args.agent, "tendency": args.tendency, "config": args.config, "reactive": args.reactive,
                "scenario": "commonroad", "scenario_file": path, "seed": args.seed}

    runs = evaluate_each(files, out=args.out, name=window_name, evaluate_kwargs=evaluate_kwargs, shard=shard,
                         label="replay_windows")
    if isinstance(runs, int):
        return runs
    if shard is not None:
        print(f"replay_windows: shard {args.shard} done ({len(runs)} windows); summarise without --shard")
        return 0
    summary = summarise(runs)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    d = summary["speed_vs_human_mps"]
    print(f"{args.agent}: {summary['episodes']} episodes in {summary['windows']} windows; collisions "
          f"{summary['collisions']} (at fault {summary['at_fault_collisions']}, nuPlan's rule "
          f"{summary['at_fault_nuplan_collisions']}), off road {summary['off_road']}; "
          f"speed {summary['mean_speed_mps']:.2f} m/s vs human {summary['human_mean_speed_mps']:.2f} "
          f"({d['mean']:+.2f} ± {d['se']:.2f}, faster in {d['faster']}); min gap {summary['min_distance_m']:.2f} m "
          f"(human {summary['human_min_distance_m']:.2f} m); distance {summary['distance_m']:.1f} m vs human "
          f"{summary['human_distance_m']:.1f} m; fallback steps {summary['fallback_steps']} of "
          f"{summary['steps']}" + (f"; handovers {summary['handovers']}, traffic contacts "
                                   f"{summary['traffic_crashes']}" if "handovers" in summary else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
