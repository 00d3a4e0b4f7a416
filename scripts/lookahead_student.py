"""A student of the clairvoyant look-ahead: learn from the scene alone where another lane beats the greedy rule.

The look-ahead (:mod:`tendency.evaluation.lookahead`, ``scripts/lookahead_headroom.py``) sees the simulator's
future; its decisions files hold, per decision, the scene and how far every option got in the next 12 s. The
student ("learning by cheating": a privileged teacher, a student that sees only what the car sees) is a ridge
regression from the scene's features (the tendency learner's, :func:`tendency.learning.features.scene_features`,
with the longer forecasts, the gaps behind and the lane flows) to each lane's advantage over the rule [m]. It
drives as the teacher does, without the copies: every ``every_s`` it holds the lane of the largest predicted
advantage for ``hold_s`` if that advantage exceeds ``threshold_m``, else the rule drives.

    python scripts/lookahead_student.py fit --decisions DIR [DIR ...] --out STUDENT_DIR
    python scripts/lookahead_student.py evaluate --student STUDENT_DIR --scenario dense-highway --variant paper \\
        --episodes 30 --seed 0 [--shard K/N] --out DIR

``fit`` picks the regularisation and the threshold by 5-fold cross-validation over the teacher's episodes (the
pair whose held-out decisions gained most; never overriding, the rule itself, is one of the choices) and writes ``student.npz`` (weights, no pickle) and
``student.json``; ``evaluate`` writes ``episodes.jsonl`` (the rule and the student on the same episodes,
resumable) and ``summary.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

from tendency.agents.planner_agents import TendencyAgent
from tendency.episodes import episode_seeds
from tendency.errors import ConfigError
from tendency.evaluation.agents import AgentFlags
from tendency.evaluation.lookahead import LaneOverride, drive_paired, paired_summary
from tendency.evaluation.runner import AgentRecipe
from tendency.learning.config import FeatureConfig
from tendency.learning.features import scene_features
from tendency.perception.scene import Scene
from tendency.perception.selection import select_potential_impact
from tendency.planning.weights import lane_tendency
from tendency.sweep import parse_shard

FEATURES = FeatureConfig(progress_horizons_s=(16.0,), rear=True, lane_flow=True, residual=True)
WORST_ADVANTAGE_M = -20.0  # an option that collided or left the road counts as this far behind the rule
CLIP_M = 40.0  # [m] advantages above this count as this in the fit
RIDGES = (1.0, 10.0, 100.0, 1000.0, 10000.0)  # the regularisations cross-validation chooses from
TAUS = (0.5, 1.0, 2.0, 4.0, 8.0)  # [m] the thresholds cross-validation chooses from


def features(scene: Scene, planner_config) -> np.ndarray:
    geo = planner_config.geometry
    impact = select_potential_impact(scene, vehicle_width=geo.width)
    obs, _ = scene_features(planner_config, scene, impact, FEATURES, vehicle_length=geo.length,
                            v_max=planner_config.max_speed)
    return np.concatenate([obs, np.eye(scene.lane_map.n_lanes)[scene.ego_lane]]).astype(np.float32)


def read_decisions(dirs: list[pathlib.Path], lane_map, planner_config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, advantage per lane [m], episode id) of every decision in ``dirs``."""
    X, A, G = [], [], []
    for d_i, d in enumerate(dirs):
        for f in sorted((d / "decisions").glob("episode_*.npz")):
            z = np.load(f, allow_pickle=False)
            for k in range(len(z["time"])):
                tr = z["traffic"][k]
                ok = np.isfinite(tr[:, 0])
                size = z["traffic_size"][k][ok]
                scene = Scene(time=float(z["time"][k]), ego=z["ego"][k], traffic=tr[ok], lane_map=lane_map,
                              ego_control=z["ego_control"][k], traffic_size=None if np.isnan(size).all() else size)
                X.append(features(scene, planner_config))
                p = z["progress_m"][k]
                greedy = p[0] if np.isfinite(p[0]) else -1e9
                A.append(np.maximum(np.where(np.isfinite(p[1:]), p[1:] - greedy, -np.inf), WORST_ADVANTAGE_M))
                G.append(d_i * 10_000 + int(f.stem.split("_")[1]))
    return np.array(X, np.float32), np.array(A, np.float32), np.array(G)


def train_ridge(X: np.ndarray, A: np.ndarray, ridge: float) -> dict[str, np.ndarray]:
    """Ridge regression of each lane's advantage [m] on the standardised features (the targets clipped at
    ``CLIP_M``: a rare large gain must not decide the fit)."""
    mean, std = X.mean(0), X.std(0) + 1e-6
    Z = np.c_[(X - mean) / std, np.ones(len(X))]
    penalty = ridge * np.eye(Z.shape[1])
    penalty[-1, -1] = 0.0  # the intercept is not shrunk
    W = np.linalg.solve(Z.T @ Z + penalty, Z.T @ np.clip(A, WORST_ADVANTAGE_M, CLIP_M))
    return {"w": W[:-1], "b": W[-1], "mean": mean, "std": std}


def predict(w: dict[str, np.ndarray], X: np.ndarray) -> np.ndarray:
    return ((np.atleast_2d(X) - w["mean"]) / w["std"]) @ w["w"] + w["b"]


def gained(pred: np.ndarray, A: np.ndarray, tau: float) -> np.ndarray:
    """[m] per decision, what overriding where the predicted advantage exceeds ``tau`` gained (0: the rule)."""
    j = pred.argmax(1)
    return np.where(pred.max(1) > tau, A[np.arange(len(A)), j], 0.0)


def fit(args) -> int:
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario=args.scenario,
                         variant=args.variant)
    agent, env = recipe.build()
    env.reset(seed=0)
    X, A, G = read_decisions(args.decisions, env.unwrapped.scene.lane_map, agent.planner.config)
    teacher = np.where(A.max(1) > 1.0, A.max(1), 0.0)
    episodes = np.unique(G)
    rng = np.random.default_rng(args.seed)
    rng.shuffle(episodes)
    folds = np.array_split(episodes, 5)
    cv: dict[tuple[float, float], np.ndarray] = {}
    for ridge in RIDGES:
        pred = np.zeros_like(A)
        for fold in folds:
            held = np.isin(G, fold)
            if held.any() and (~held).any():
                pred[held] = predict(train_ridge(X[~held], A[~held], ridge), X[held])
        for tau in (*TAUS, math.inf):  # inf: never override, the rule itself
            cv[ridge, tau] = gained(pred, A, tau)
            share = f"{cv[ridge, tau].mean() / teacher.mean():+.0%}" if teacher.mean() > 0 else "-"
            print(f"ridge {ridge:7.0f}, threshold {tau:4.1f} m: overrides {np.mean(pred.max(1) > tau):.3f} of "
                  f"decisions, held-out gain {cv[ridge, tau].mean():+.3f} m per decision ({share} of the "
                  f"teacher's), {int(np.sum(cv[ridge, tau] < 0))} worse than the rule")
    # the best held-out gain; ties: the more cautious threshold, then the stronger regularisation
    ridge, tau = max(cv, key=lambda k: (round(float(cv[k].mean()), 6), k[1], k[0]))
    w = train_ridge(X, A, ridge)
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez(args.out / "student.npz", **w)
    meta = {"threshold_m": tau if math.isfinite(tau) else None, "ridge": ridge, "every_s": args.every, "hold_s": args.hold, "decisions": int(len(X)),
            "episodes": int(len(episodes)), "teacher_gain_m_per_decision": float(teacher.mean()),
            "cv_gain_m_per_decision": float(cv[ridge, tau].mean()), "scenario": args.scenario, "variant": args.variant,
            "decisions_dirs": [str(d) for d in args.decisions]}
    (args.out / "student.json").write_text(json.dumps(meta, indent=2))
    print(f"ridge {ridge:g}, threshold {tau} m; wrote {args.out}")
    return 0


class StudentAgent(LaneOverride):
    """The rule, with the student's lane held for ``hold_s`` where it predicts more than ``threshold_m``."""

    name = "student"

    def __init__(self, inner: TendencyAgent, weights: dict[str, np.ndarray], threshold_m: float, every_s: float,
                 hold_s: float):
        super().__init__(inner, every_s=every_s, hold_s=hold_s)
        self.w, self.threshold_m = weights, threshold_m

    def _decide(self, scene: Scene) -> None:
        advantage = predict(self.w, features(scene, self.inner.planner.config))[0]
        j = int(np.argmax(advantage))
        if advantage[j] > self.threshold_m:  # else a lane held earlier stays held to its end
            self.hold(lane_tendency(j, scene.lane_map.n_lanes), scene)


def evaluate(args) -> int:
    try:
        k, n = parse_shard(args.shard)
    except ConfigError as exc:
        print(f"lookahead_student: {exc}", file=sys.stderr)
        return 2
    meta = json.loads((args.student / "student.json").read_text())
    with np.load(args.student / "student.npz", allow_pickle=False) as z:
        w = {key: z[key] for key in z.files}
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario=args.scenario,
                         variant=args.variant, duration_s=args.duration)
    greedy, env = recipe.build()
    threshold = math.inf if meta["threshold_m"] is None else meta["threshold_m"]
    student = StudentAgent(recipe.build()[0], w, threshold, meta["every_s"], meta["hold_s"])
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "episodes.jsonl"

    def extra(name: str, agent, i: int) -> dict:
        return {"decisions": agent.stats.decisions, "overrides": agent.stats.overrides} if name == "student" else {}

    drive_paired(env, {"greedy": greedy, "student": student}, episode_seeds(args.seed, args.episodes),
                 range(k, args.episodes, n), log, extra)
    paired = paired_summary(log, "student")
    if paired is None:
        return 0
    paired.pop("rows")
    summary = {"scenario": args.scenario, "variant": args.variant, "seed": args.seed, "episodes": paired["episodes"],
               "student": meta, **paired}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"{paired['episodes']} episodes: greedy {paired['greedy_mps']:.2f} m/s, student "
          f"{paired['student_mps']:.2f} m/s; student - greedy {paired['student_minus_greedy']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fit")
    f.add_argument("--decisions", type=pathlib.Path, nargs="+", required=True)
    f.add_argument("--scenario", default="dense-highway")
    f.add_argument("--variant", default="paper")
    f.add_argument("--every", type=float, default=2.0)
    f.add_argument("--hold", type=float, default=4.0)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--out", type=pathlib.Path, required=True)
    e = sub.add_parser("evaluate")
    e.add_argument("--student", type=pathlib.Path, required=True)
    e.add_argument("--scenario", default="dense-highway")
    e.add_argument("--variant", default="paper")
    e.add_argument("--episodes", type=int, default=30)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--duration", type=float, default=None, help="[s] per episode (default: the scenario's)")
    e.add_argument("--shard", default="0/1")
    e.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args(argv)
    return fit(args) if args.command == "fit" else evaluate(args)


if __name__ == "__main__":
    sys.exit(main())
