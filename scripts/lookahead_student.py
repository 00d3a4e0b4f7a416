"""A student of the clairvoyant look-ahead: learn from the scene alone where another lane beats the greedy rule.

The look-ahead (:mod:`tendency.evaluation.lookahead`, ``scripts/lookahead_headroom.py``) sees the simulator's
future; its decisions files hold, per decision, the scene and how far every option got in the next 12 s. The
student ("learning by cheating": a privileged teacher, a student that sees only what the car sees) is a ridge
regression from the scene's features (the tendency learner's, :func:`tendency.learning.features.scene_features`,
with the longer forecasts, the gaps behind and the lane flows) to each lane's advantage over the rule [m]. It
drives as the teacher does, without the copies: every ``every_s`` it holds the lane of the largest predicted
advantage for ``hold_s`` if that advantage exceeds ``threshold_m``, else the rule drives.

    python scripts/lookahead_student.py fit --decisions DIR [DIR ...] [--extra history] --out STUDENT_DIR
    python scripts/lookahead_student.py evaluate --student STUDENT_DIR --scenario dense-highway --variant paper \\
        --episodes 30 --seed 0 [--shard K/N] --out DIR
    python scripts/lookahead_student.py replay --decisions DIR --out DIR2

``replay`` drives the teacher's episodes again from its decisions files, without the copies (the same episodes bit
for bit: the lanes it held are read back from each decision's options), and writes them to ``DIR2/decisions`` with
what a scene does not hold: each traffic vehicle's observed speed history (:class:`TrafficHistory`) and its hidden
desired speed (the simulator's ``target_speed``). ``fit --extra`` then adds per-lane features of them to the
scene's: ``history`` (what the car could observe; a student that reads it drives with ``evaluate``), ``desired``
(the traffic's true desired speeds, privileged: cross-validation only, to ask whether knowing them would help) or
``both``.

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
from collections import deque

import numpy as np

from tendency.agents.base import Decision
from tendency.agents.planner_agents import TendencyAgent
from tendency.episodes import episode_seeds
from tendency.errors import ConfigError
from tendency.evaluation.agents import AgentFlags
from tendency.evaluation.lookahead import LaneOverride, chosen_option, drive_paired, paired_summary
from tendency.evaluation.runner import AgentRecipe
from tendency.learning.config import FeatureConfig
from tendency.learning.features import scene_features
from tendency.evaluation.rollout import run_episode
from tendency.perception.scene import S, SPEED, Scene
from tendency.perception.selection import select_potential_impact
from tendency.planning.weights import lane_tendency
from tendency.sweep import parse_shard

FEATURES = FeatureConfig(progress_horizons_s=(16.0,), rear=True, lane_flow=True, residual=True)
WORST_ADVANTAGE_M = -20.0  # an option that collided or left the road counts as this far behind the rule
CLIP_M = 40.0  # [m] advantages above this count as this in the fit
RIDGES = (1.0, 10.0, 100.0, 1000.0, 10000.0)  # the regularisations cross-validation chooses from
TAUS = (0.5, 1.0, 2.0, 4.0, 8.0)  # [m] the thresholds cross-validation chooses from


EXTRAS = ("none", "history", "desired", "both")  # fit --extra
HISTORY_S = 8.0  # [s] of each traffic vehicle's speeds the history keeps
TREND_S = 2.0  # [s] over which a vehicle's speed change is its trend
LANE_REACH_M = (80.0, 200.0)  # [m] ahead of the ego: the per-lane history features' two windows
FREE_LANE_MPS = 30.0  # what a lane's speed features read with nobody ahead in the window


class TrafficHistory:
    """Each traffic vehicle's observed speeds over the last ``HISTORY_S`` seconds, by its id: what a car that
    tracks the others knows beyond the scene (a vehicle held back by a slower one shows, in its past, that it
    wants to go faster)."""

    def __init__(self) -> None:
        self._seen: dict[int, deque] = {}

    def reset(self) -> None:
        self._seen.clear()

    def observe(self, scene: Scene) -> None:
        t = float(scene.time)
        for i, v in zip(np.asarray(scene.traffic_ids).tolist(), scene.traffic[:, SPEED].tolist()):
            h = self._seen.setdefault(i, deque())
            h.append((t, v))
            while h[0][0] < t - HISTORY_S - 1e-9:
                h.popleft()

    def summary(self, scene: Scene) -> np.ndarray:
        """(n, 3) per traffic row of ``scene``: the highest and the mean speed seen over ``HISTORY_S`` [m/s] and
        the speed's trend over the last ``TREND_S`` [m/s^2] (0 with less history)."""
        t = float(scene.time)
        out = np.zeros((len(scene.traffic), 3))
        for r, (i, v) in enumerate(zip(np.asarray(scene.traffic_ids).tolist(), scene.traffic[:, SPEED].tolist())):
            h = np.array(self._seen.get(i) or [(t, v)], dtype=float)
            recent = h[h[:, 0] >= t - TREND_S - 1e-9]
            span = recent[-1, 0] - recent[0, 0]
            out[r] = h[:, 1].max(), h[:, 1].mean(), (recent[-1, 1] - recent[0, 1]) / span if span > 0 else 0.0
        return out


def lane_features(scene: Scene, history: np.ndarray | None, desired: np.ndarray | None) -> np.ndarray:
    """Per lane and reach (:data:`LANE_REACH_M`), of the moving vehicles ahead of the ego in it (its leader the
    nearest): with ``history`` (:meth:`TrafficHistory.summary`) the lowest highest-seen speed, the leader's
    highest-seen speed and trend, the mean of the mean speeds, the lowest current speed; with ``desired`` (per
    traffic row [m/s]) the lowest desired speed and the leader's."""
    lanes = scene.lane_map.lane_of(scene.traffic[:, 1]) if len(scene.traffic) else np.zeros(0, dtype=int)
    ahead = scene.traffic[:, S] - float(scene.ego[S]) if len(scene.traffic) else np.zeros(0)
    moving = scene.traffic[:, SPEED] > 0.5 if len(scene.traffic) else np.zeros(0, dtype=bool)
    rows = []
    for j in range(scene.lane_map.n_lanes):
        for reach in LANE_REACH_M:
            m = (lanes == j) & (ahead > -5.0) & (ahead <= reach) & moving
            lead = int(np.argmin(np.where(m, ahead, np.inf))) if m.any() else -1
            if history is not None:
                rows += ([history[m, 0].min(), history[lead, 0], history[lead, 2], history[m, 1].mean(),
                          scene.traffic[m, SPEED].min()] if m.any() else [FREE_LANE_MPS, FREE_LANE_MPS, 0.0,
                                                                          FREE_LANE_MPS, FREE_LANE_MPS])
            if desired is not None:
                rows += [desired[m].min(), desired[lead]] if m.any() else [FREE_LANE_MPS, FREE_LANE_MPS]
    return np.array(rows, dtype=np.float32)


def features(scene: Scene, planner_config, history: np.ndarray | None = None,
             desired: np.ndarray | None = None) -> np.ndarray:
    geo = planner_config.geometry
    impact = select_potential_impact(scene, vehicle_width=geo.width)
    obs, _ = scene_features(planner_config, scene, impact, FEATURES, vehicle_length=geo.length,
                            v_max=planner_config.max_speed)
    extra = lane_features(scene, history, desired) if history is not None or desired is not None else []
    return np.concatenate([obs, np.eye(scene.lane_map.n_lanes)[scene.ego_lane], extra]).astype(np.float32)


def read_decisions(dirs: list[pathlib.Path], lane_map, planner_config,
                   extra: str = "none") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, advantage per lane [m], episode id) of every decision in ``dirs`` (``extra`` other than ``none``: the
    decisions files of ``replay``)."""
    X, A, G = [], [], []
    for d_i, d in enumerate(dirs):
        for f in sorted((d / "decisions").glob("episode_*.npz")):
            z = np.load(f, allow_pickle=False)
            if extra != "none" and "traffic_history" not in z.files:
                raise ConfigError(f"--extra {extra}: {f} has no traffic history; make the decisions with "
                                  "`lookahead_student.py replay`")
            for k in range(len(z["time"])):
                tr = z["traffic"][k]
                ok = np.isfinite(tr[:, 0])
                size = z["traffic_size"][k][ok]
                scene = Scene(time=float(z["time"][k]), ego=z["ego"][k], traffic=tr[ok], lane_map=lane_map,
                              ego_control=z["ego_control"][k], traffic_size=None if np.isnan(size).all() else size)
                history = z["traffic_history"][k][ok] if extra in ("history", "both") else None
                desired = z["traffic_desired_speed"][k][ok] if extra in ("desired", "both") else None
                X.append(features(scene, planner_config, history, desired))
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
    try:
        X, A, G = read_decisions(args.decisions, env.unwrapped.scene.lane_map, agent.planner.config, args.extra)
    except ConfigError as exc:
        print(f"lookahead_student: {exc}", file=sys.stderr)
        return 2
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
    meta = {"threshold_m": tau if math.isfinite(tau) else None, "ridge": ridge, "extra": args.extra, "every_s": args.every, "hold_s": args.hold, "decisions": int(len(X)),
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
                 hold_s: float, history: bool = False):
        self.history = TrafficHistory() if history else None
        super().__init__(inner, every_s=every_s, hold_s=hold_s)
        self.w, self.threshold_m = weights, threshold_m

    def _reset_state(self) -> None:
        super()._reset_state()
        if self.history is not None:
            self.history.reset()

    def act(self, scene: Scene) -> Decision:
        if self.history is not None:
            self.history.observe(scene)
        return super().act(scene)

    def _decide(self, scene: Scene) -> None:
        history = self.history.summary(scene) if self.history is not None else None
        advantage = predict(self.w, features(scene, self.inner.planner.config, history))[0]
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
    extra = meta.get("extra", "none")
    if extra not in ("none", "history"):
        print(f"lookahead_student: student.json extra: {extra} reads the traffic's hidden desired speeds, which a "
              "car does not see; allowed for evaluate: none, history", file=sys.stderr)
        return 2
    with np.load(args.student / "student.npz", allow_pickle=False) as z:
        w = {key: z[key] for key in z.files}
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario=args.scenario,
                         variant=args.variant, duration_s=args.duration)
    greedy, env = recipe.build()
    threshold = math.inf if meta["threshold_m"] is None else meta["threshold_m"]
    student = StudentAgent(recipe.build()[0], w, threshold, meta["every_s"], meta["hold_s"], extra == "history")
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


class TeacherReplay(LaneOverride):
    """The teacher's episode again from its decisions file ``z``: at each decision the option the look-ahead
    chose (the greedy rule unless an option got more than ``margin_m`` further), the copies not driven; records
    each decision's traffic history and desired speeds."""

    name = "teacher-replay"

    def __init__(self, inner: TendencyAgent, env, *, every_s: float, hold_s: float, margin_m: float):
        self.history = TrafficHistory()
        super().__init__(inner, every_s=every_s, hold_s=hold_s)
        self.env, self.margin_m = env, margin_m
        self.z: dict[str, np.ndarray] = {}

    def _reset_state(self) -> None:
        super()._reset_state()
        self.history.reset()
        self.k, self.recorded = 0, []

    def act(self, scene: Scene) -> Decision:
        self.history.observe(scene)
        return super().act(scene)

    def _decide(self, scene: Scene) -> None:
        k, z = self.k, self.z
        if k >= len(z["time"]) or abs(z["time"][k] - scene.time) > 1e-9 or not np.array_equal(z["ego"][k], scene.ego):
            raise RuntimeError(f"replay: decision {k} at {scene.time:.1f} s is not the teacher's; the episode "
                               "diverged (another planner or scenario than the teacher's?)")
        self.k += 1
        desired = {o.uid: float(getattr(o, "target_speed", 0.0)) for o in self.env.unwrapped.simulator.traffic}
        self.recorded.append((self.history.summary(scene),
                              np.array([desired.get(i, 0.0) for i in np.asarray(scene.traffic_ids).tolist()])))
        best = chosen_option(z["progress_m"][k], self.margin_m)
        if best:
            self.hold(lane_tendency(best - 1, scene.lane_map.n_lanes), scene)
        else:
            self.release()


def replay(args) -> int:
    source = args.decisions[0]
    teacher = json.loads((source / "summary.json").read_text())
    seeds = {r["episode"]: r["seed"] for r in map(json.loads, (source / "episodes.jsonl").read_text().splitlines())
             if r["agent"] == "lookahead"}
    recipe = AgentRecipe(flags=AgentFlags(agent="tendency", tendency="greedy"), scenario=teacher["scenario"],
                         variant=teacher["variant"], duration_s=teacher.get("duration_s"))
    inner, env = recipe.build()
    agent = TeacherReplay(inner, env, every_s=teacher["every_s"], hold_s=teacher["hold_s"],
                          margin_m=teacher["margin_m"])
    (args.out / "decisions").mkdir(parents=True, exist_ok=True)
    for f in sorted((source / "decisions").glob("episode_*.npz")):
        target = args.out / "decisions" / f.name
        if target.exists():
            continue
        with np.load(f, allow_pickle=False) as z:
            agent.z = {key: z[key] for key in z.files}
        run_episode(env, agent, seeds[int(f.stem.split("_")[1])], keep_traffic=False)
        if agent.k != len(agent.z["time"]):
            raise RuntimeError(f"replay: {f.name} drove {agent.k} of the teacher's {len(agent.z['time'])} decisions")
        n = agent.z["traffic"].shape[1]
        history, desired = np.full((agent.k, n, 3), np.nan), np.full((agent.k, n), np.nan)
        for i, (h, d) in enumerate(agent.recorded):
            history[i, : len(h)], desired[i, : len(d)] = h, d
        np.savez_compressed(target, **agent.z, traffic_history=history, traffic_desired_speed=desired)
        print(f"{f.name}: {agent.k} decisions", flush=True)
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
    f.add_argument("--extra", choices=EXTRAS, default="none",
                   help="per-lane features beyond the scene's (from `replay`'s decisions files)")
    f.add_argument("--out", type=pathlib.Path, required=True)
    r = sub.add_parser("replay")
    r.add_argument("--decisions", type=pathlib.Path, nargs=1, required=True, help="a lookahead_headroom.py run")
    r.add_argument("--out", type=pathlib.Path, required=True)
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
    return {"fit": fit, "evaluate": evaluate, "replay": replay}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
