"""What a training run leaves besides checkpoints and SB3 logs: ``episodes.csv``, ``training_summary.json``
per seed, and the learning curve over the seeds."""
from __future__ import annotations

import csv
import json
import os
import pathlib
from typing import Any

import numpy as np

from tendency.learning.harness.curves import moving_average, plateau_and_convergence, write_learning_curve
from tendency.learning.harness.protocols import StepAccounting
from tendency.learning.harness.progress import TrainingProgress
from tendency.learning.harness.run import RunSpec

SUMMARY = "training_summary.json"
COLLISION_BLOCK_STEPS = 10_000  # [steps] block of collisions_per_10k_steps

CONVERGENCE_DEFINITION = ("first episode end step after which the moving-average return stays within "
                          "tolerance * |plateau| of the plateau = mean moving average over the episodes "
                          "ending in the last plateau_fraction of the steps")


def training_summary(spec: RunSpec, seed: int, progress: TrainingProgress,
                     accounting: StepAccounting) -> dict[str, Any]:
    t = spec.learning.training
    eps = progress.episodes
    end_steps = np.array([e["end_step"] for e in eps], dtype=float)
    returns = np.array([e["return"] for e in eps], dtype=float)
    plateau, converge = plateau_and_convergence(end_steps, returns, total_steps=spec.total_steps,
                                                window=t.moving_average_episodes,
                                                plateau_fraction=t.plateau_fraction, tolerance=t.converge_tolerance)
    ma = moving_average(returns, t.moving_average_episodes) if len(eps) else np.zeros(0)
    wall = progress.wall_time_s
    return {
        "scenario": spec.scenario,
        "variant": spec.variant,
        "seed": seed,
        "steps": progress.step,
        "wall_time_s": round(wall, 2),
        "steps_per_s": round(progress.step / wall, 2) if wall > 0 else None,
        "episodes": len(eps),
        "collisions": progress.collisions,
        # training episodes that ended in a collision, per block of 10 000 steps (by the episode's end step)
        "collisions_per_10k_steps": collisions_per_block(eps, progress.step, COLLISION_BLOCK_STEPS),
        "wall_time_per_100k_steps_min": round(wall / progress.step * 1e5 / 60, 1) if progress.step else None,
        "min_gap_m": progress.min_gap_m,
        **accounting.summary(),
        "steps_to_converge": converge,
        "plateau_return": rounded(plateau) if plateau is not None else None,
        "convergence": {"moving_average_episodes": t.moving_average_episodes,
                        "plateau_fraction": t.plateau_fraction, "tolerance": t.converge_tolerance,
                        "definition": CONVERGENCE_DEFINITION},
        "return_curve": [{"episode": e["episode"], "step": e["end_step"], "return": rounded(e["return"]),
                          "moving_average": rounded(m), "length": e["steps"]} for e, m in zip(eps, ma)],
    }


def collisions_per_block(episodes: list[dict[str, Any]], steps: int, block: int) -> list[int]:
    """Collided training episodes in each block of ``block`` steps, by the step the episode ended at."""
    counts = [0] * max(-(-steps // block), 1)
    for e in episodes:
        if e.get("collided"):
            counts[min((int(e["end_step"]) - 1) // block, len(counts) - 1)] += 1
    return counts


def rounded(x: float) -> float:
    return round(float(x), 4)


def write_json_atomic(path: pathlib.Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def write_episodes_csv(seed_dir: pathlib.Path, episodes: list[dict[str, Any]]) -> None:
    if not episodes:
        return
    tmp = seed_dir / "episodes.csv.tmp"
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(episodes[0]), extrasaction="ignore")
        w.writeheader()
        w.writerows(episodes)
    os.replace(tmp, seed_dir / "episodes.csv")


def write_run_curve(out: pathlib.Path, spec: RunSpec, summaries: dict[int, dict[str, Any]]) -> pathlib.Path | None:
    curves = {}
    for seed, s in summaries.items():
        pts = s["return_curve"]
        if pts:
            curves[seed] = (np.array([p["step"] for p in pts]), np.array([p["moving_average"] for p in pts]))
    if not curves:
        return None
    title = (f"{spec.agent} on {spec.scenario} ({spec.variant}): average return in {len(curves)} "
             f"run{'s' if len(curves) != 1 else ''}")
    return write_learning_curve(out, curves, total_steps=spec.total_steps,
                                every=spec.learning.training.log_every, title=title)
