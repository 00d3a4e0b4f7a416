"""Does the learned tendency point toward the most open lane? Read an evaluation run's episode logs and tabulate.

For every logged step the scene is rebuilt from the log (ego and traffic before the step), the most open
lane is computed exactly as the training reward did (:func:`tendency.learning.env.open_lane`, with the
checkpoint's reward settings and the run's interaction model), and the tendency the agent used is binned by
where that lane lies relative to the ego.

    python scripts/tendency_vs_open_lane.py runs/eval_learned [--figure docs/figures/tendency_vs_open_lane.png]
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np
import yaml

from tendency.config import from_dict
from tendency.learning.harness import checkpoint as ckpt
from tendency.learning.config import FeatureConfig, RewardConfig
from tendency.learning.env import open_lane
from tendency.planning.config import PlannerConfig
from tendency.planning.weights import lane_tendency
from tendency.perception.scene import LaneMap, Scene
from tendency.perception.selection import select_potential_impact

SIDES = ("right", "own lane", "left")


def step_table(run_dir: pathlib.Path) -> dict[str, np.ndarray]:
    """Per step of every episode: ego lane, preferred lane, tendency used, and the tendency pointing there."""
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    sc = cfg["scenario_config"]
    lanes = LaneMap(n_lanes=sc["n_lanes"], lane_width=sc["lane_width"], right_edge=-sc["lane_width"] / 2,
                    route_length=sc["route_length"])
    width = sc["vehicle"]["width"]
    # the "most open lane" as the training reward defines it, with the run's own interaction model
    features, reward = _learning_configs(cfg)
    planner = from_dict(PlannerConfig, cfg["planner_config"], where="planner_config")
    rows = {"ego_lane": [], "target_lane": [], "tendency": [], "target_tendency": [], "own_tendency": []}
    for f in sorted((run_dir / "episodes").glob("episode_*.npz")):
        z = np.load(f, allow_pickle=False)
        for k in range(len(z["time"])):
            traffic = z["traffic"][k]
            traffic = traffic[np.isfinite(traffic[:, 0])]
            scene = Scene(time=float(z["time"][k]), ego=z["ego"][k], traffic=traffic.astype(float), lane_map=lanes)
            impact = select_potential_impact(scene, vehicle_width=width)
            target = open_lane(scene, impact, reward, planner_config=planner, max_distance=features.max_distance_m)
            rows["ego_lane"].append(scene.ego_lane)
            rows["target_lane"].append(target)
            rows["tendency"].append(float(z["tendency"][k]))
            rows["target_tendency"].append(lane_tendency(target, lanes.n_lanes))
            rows["own_tendency"].append(lane_tendency(scene.ego_lane, lanes.n_lanes))
    return {k: np.asarray(v) for k, v in rows.items()}


def _learning_configs(cfg: dict) -> tuple[FeatureConfig, RewardConfig]:
    """The features and reward settings the evaluated checkpoint was trained with (defaults otherwise)."""
    learning = {}
    path = (cfg.get("checkpoint") or {}).get("path")
    if path and pathlib.Path(path).is_file():
        learning = ckpt.read_meta(pathlib.Path(path)).get("learning") or {}
    return (from_dict(FeatureConfig, learning.get("features") or {}, where="features"),
            from_dict(RewardConfig, learning.get("reward") or {}, where="reward"))


def summarise(t: dict[str, np.ndarray]) -> dict:
    """Mean tendency by side of the most open lane, and by (ego lane, most open lane).

    ``relative`` is the tendency minus the tendency of the ego's own lane: < 0 points right of it, > 0 left.
    """
    side = np.sign(t["target_lane"] - t["ego_lane"]).astype(int) + 1  # 0 right, 1 own, 2 left
    relative = t["tendency"] - t["own_tendency"]
    out = {"steps": int(len(side)), "by_side": {}, "by_lane": []}
    for s, name in enumerate(SIDES):
        sel = side == s
        if sel.any():
            tend = t["tendency"][sel]
            out["by_side"][name] = {"steps": int(sel.sum()), "mean_tendency": float(np.mean(tend)),
                                    "mean_relative_tendency": float(np.mean(relative[sel])),
                                    "points_toward_it": float(np.mean(np.sign(relative[sel]) == s - 1)
                                                              if s != 1 else np.mean(np.abs(relative[sel]) < 0.5))}
    for e in np.unique(t["ego_lane"]):
        for j in np.unique(t["target_lane"]):
            sel = (t["ego_lane"] == e) & (t["target_lane"] == j)
            if sel.any():
                out["by_lane"].append({"ego_lane": int(e), "most_open_lane": int(j), "steps": int(sel.sum()),
                                       "mean_tendency": float(np.mean(t["tendency"][sel])),
                                       "tendency_pointing_there": float(t["target_tendency"][sel][0])})
    err = np.abs(t["tendency"] - t["target_tendency"])
    out["mean_abs_error_to_target_tendency"] = float(np.mean(err)) if err.size else None
    return out


def figure(t: dict[str, np.ndarray], path: pathlib.Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    side = np.sign(t["target_lane"] - t["ego_lane"]).astype(int) + 1
    relative = t["tendency"] - t["own_tendency"]
    data = [relative[side == s] for s in range(3)]
    fig, ax = plt.subplots(figsize=(4.8, 3.4), dpi=120)
    present = [k for k in range(3) if len(data[k])]
    ax.boxplot([data[k] for k in present], positions=present, widths=0.5, showfliers=False)
    ax.set_xticks(range(3), [f"{SIDES[k]}\n(n={len(data[k])})" for k in range(3)])
    ax.axhline(0.0, color="grey", lw=0.7)
    ax.set_xlabel("most open lane (the target of r_dt), relative to the ego")
    ax.set_ylabel("ε − ε(own lane)   (< 0 right, > 0 left)")
    ax.set_ylim(-2.05, 2.05)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python scripts/tendency_vs_open_lane.py", description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=pathlib.Path, help="a `tendency evaluate` run directory")
    ap.add_argument("--figure", type=pathlib.Path, default=None, help="write a box plot here (PNG)")
    args = ap.parse_args(argv)
    if not (args.run_dir / "episodes").is_dir() or not (args.run_dir / "config.yaml").is_file():
        print(f"analysis: error: '{args.run_dir}' is not an evaluation run directory", file=sys.stderr)
        return 2
    t = step_table(args.run_dir)
    summary = summarise(t)
    print(json.dumps(summary, indent=2))
    if args.figure:
        figure(t, args.figure, f"{args.run_dir.name}: tendency vs most open lane ({summary['steps']} steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
