"""Run every scenario folder of CommonRoad's interactive benchmark in a directory with one agent.

Runs ``tendency evaluate --scenario commonroad-interactive --scenario-dir DIR`` for each folder of ``--data``
that matches ``--include`` (one run directory per folder under ``--out``, skipped when it already has its
metrics, so an interrupted sweep continues), then writes the totals to ``--out/summary.json`` and prints
them: success rate (goal reached in time, no collision, on the road), mean time to the goal over the
successes, collisions and at-fault collisions, and the folders that were not complete enough to run.

    python scripts/run_interactive.py --data DIR --agent mpc --out runs/interactive-mpc --include 'USA_US101-*'
    python scripts/run_interactive.py --data DIR --agent tendency --out runs/interactive-tendency
    python scripts/run_interactive.py ... --shard 0/2 & python scripts/run_interactive.py ... --shard 1/2
"""
from __future__ import annotations

import argparse
import fnmatch
import json
import pathlib
import sys

import numpy as np

from tendency.errors import ConfigError
from tendency.sweep import evaluate_each, parse_shard
from tendency.scenarios.interactive import load_interactive


def scenario_folders(data: pathlib.Path, include: str | list[str]) -> tuple[list[pathlib.Path], dict[str, str]]:
    """The runnable folders of ``data`` matching ``include`` (a glob, or several: any of them; sorted), and the
    others with why not: a folder the reader refuses (files missing, no planning problem, ...) is listed, not
    driven, and the rest still run."""
    globs = [include] if isinstance(include, str) else list(include)
    runnable, skipped = [], {}
    for folder in sorted(p for p in data.iterdir()
                         if p.is_dir() and any(fnmatch.fnmatch(p.name, g) for g in globs)):
        try:
            load_interactive(folder)
        except ConfigError as exc:
            skipped[folder.name] = str(exc)
            continue
        runnable.append(folder)
    return runnable, skipped


def summarise(runs: list[pathlib.Path], skipped: dict[str, str]) -> dict:
    """Totals over every episode of the runs (each a ``tendency evaluate`` directory of one folder)."""
    episodes = []
    for run in runs:
        metrics = json.loads((run / "metrics.json").read_text())
        episodes += [{**ep, "scenario": run.name} for ep in metrics["per_episode"]]
    successes = [ep for ep in episodes if ep.get("success")]
    return {
        "scenarios": len(runs),
        "episodes": len(episodes),
        "success_rate": float(np.mean([bool(ep.get("success")) for ep in episodes])) if episodes else 0.0,
        "successes": len(successes),
        "time_to_goal_s": float(np.mean([ep["time_to_goal_s"] for ep in successes])) if successes else None,
        "collisions": int(sum(ep["collided"] for ep in episodes)),
        "at_fault_collisions": int(sum(ep["at_fault_collision"] for ep in episodes)),
        "off_road": int(sum(ep["off_road"] for ep in episodes)),
        "failed": [(ep["scenario"], ep["end_reason"]) for ep in episodes if not ep.get("success")],
        "mean_speed_mps": float(np.mean([ep["mean_speed_mps"] for ep in episodes])) if episodes else 0.0,
        "fallback_steps": int(sum(ep["fallbacks"] for ep in episodes)),
        "emergency_steps": int(sum(ep["emergency_steps"] for ep in episodes)),
        "steps": int(sum(ep["steps"] for ep in episodes)),
        "not_run": skipped,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, required=True, help="directory of interactive scenario folders")
    ap.add_argument("--agent", required=True, help="as tendency evaluate --agent")
    ap.add_argument("--tendency", default=None, type=lambda text: text if text == "greedy" else float(text),
                    help="as tendency evaluate --tendency")
    ap.add_argument("--checkpoint", default=None, help="as tendency evaluate --checkpoint")
    ap.add_argument("--config", default=None, help="as tendency evaluate --config")
    ap.add_argument("--include", action="append", default=None, metavar="GLOB",
                    help="folder names to run, repeatable: a folder matching any (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--shard", default=None, metavar="K/N",
                    help="run only every N-th folder from the K-th (0-based), for N processes in parallel; "
                         "without --shard the remaining folders are run and all of them summarised")
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(f"run_interactive: --data '{args.data}' is not a directory", file=sys.stderr)
        return 2
    try:
        shard = parse_shard(args.shard)
    except ConfigError as exc:
        print(f"run_interactive: {exc}", file=sys.stderr)
        return 2
    include = args.include or ["*"]
    folders, skipped = scenario_folders(args.data, include)
    if not folders:
        reasons = "".join(f"; {name}: {why}" for name, why in skipped.items())
        print(f"run_interactive: no complete scenario folder matching {' or '.join(map(repr, include))} in "
              f"'{args.data}'{reasons}", file=sys.stderr)
        return 2
    def evaluate_kwargs(folder: pathlib.Path) -> dict:
        return {"agent": args.agent, "tendency": args.tendency, "checkpoint": args.checkpoint, "config": args.config,
                "scenario": "commonroad-interactive", "scenario_dir": folder, "seed": args.seed}

    runs = evaluate_each(folders, out=args.out, name=lambda folder: folder.name, evaluate_kwargs=evaluate_kwargs,
                         shard=shard, label="run_interactive")
    if isinstance(runs, int):
        return runs
    if shard is not None:
        print(f"run_interactive: shard {args.shard} done ({len(runs)} folders); summarise without --shard")
        return 0
    summary = summarise(runs, skipped)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    t = "n/a" if summary["time_to_goal_s"] is None else f"{summary['time_to_goal_s']:.2f} s"
    print(f"{args.agent}: {summary['episodes']} episodes in {summary['scenarios']} scenarios; success "
          f"{100 * summary['success_rate']:.1f} % ({summary['successes']}), time to goal {t}; collisions "
          f"{summary['collisions']} (at fault {summary['at_fault_collisions']}), off road {summary['off_road']}; "
          f"not run {len(skipped)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
