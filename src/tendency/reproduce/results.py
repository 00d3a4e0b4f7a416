"""``comparison.json`` and ``comparison.md``: every agent's metrics (paired against MPC with
:mod:`tendency.evaluation.compare`), the training cost of the models, and the paper's table beside ours.

Tables are built once as :class:`Table` (header, rows, note) and rendered as Markdown here and as HTML by
the report.
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any

from tendency.evaluation.compare import compare
from tendency.reproduce.plan import (AGENTS, E2E_LEARNER, MAIN_AGENTS, SCENARIO_GROUPS, TENDENCY_LEARNER, Plan,
                                     model_path)
from tendency.reproduce.workdir import MODELS, SUMMARY, job_dir

PAPER_LABEL = "paper (CARLA)"
# The paper's Section VI table: 30 runs in its own CARLA traffic (not the same traffic as ours).
PAPER: dict[str, dict[str, str]] = {
    "learned": {"method": "proposed", "collision_rate": "0 %", "speed": "11.20 ± 0.82", "completion_rate": "100 %"},
    "mpc": {"method": "MPC", "collision_rate": "3.33 %", "speed": "8.93 ± 1.74", "completion_rate": "96.67 %"},
    "sac-e2e": {"method": "RL (SAC)", "collision_rate": "26.7 %", "speed": "11.85 ± 0.65", "completion_rate": "73.3 %"},
}
LEARNERS = (TENDENCY_LEARNER, E2E_LEARNER)
_PER_EPISODE_KEYS = ("seed", "collided", "completed", "end_reason", "mean_speed_mps", "min_distance_m", "fallbacks")


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""

    def markdown(self) -> str:
        lines = [f"### {self.title}", "", "| " + " | ".join(self.header) + " |",
                 "|" + "---|" * len(self.header)]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        return "\n".join(lines + (["", self.note] if self.note else []))


# --- collecting ------------------------------------------------------------------------------------
def collect(root: pathlib.Path, plan: Plan) -> dict[str, Any]:
    """Everything comparison.json holds, from the job directories and the models' training summaries."""
    main = plan.group("main")
    data: dict[str, Any] = {
        "reproduction": {**plan.identity()["request"], "episodes": plan.preset.episodes,
                         "duration_s": _duration(root, main["mpc"]),
                         "shared_episode": plan.shared_episode},
        "agents": _group(root, plan, "main"),
        "paper": {"label": PAPER_LABEL, "runs": 30, **PAPER},
        "scenarios": {group: _group(root, plan, group) for group, *_ in SCENARIO_GROUPS},
        "density": {str(n): _runs(root, by_agent, baseline="mpc") for n, by_agent in plan.density.items()},
        "training": {learner: training_cost(root, plan, learner) for learner in LEARNERS},
    }
    return data


def _duration(root: pathlib.Path, job) -> float:
    import yaml

    cfg = yaml.safe_load((job_dir(root, job) / "config.yaml").read_text())
    return float(cfg["scenario_config"]["duration_s"])


def _group(root: pathlib.Path, plan: Plan, group: str) -> dict[str, Any]:
    return _runs(root, {agent: job.name for agent, job in plan.group(group).items()}, baseline="mpc")


def _runs(root: pathlib.Path, by_agent: dict[str, str], *, baseline: str) -> dict[str, Any]:
    """Each agent's metrics (without the per-step planner details) and its paired speed difference
    against ``baseline``, by :func:`tendency.evaluation.compare.compare`."""
    agents = list(by_agent)
    others = [a for a in agents if a != baseline]
    rows = compare([job_dir(root, by_agent[a]) for a in others], job_dir(root, by_agent[baseline]))
    out = {}
    for agent, row in zip([baseline, *others], rows):
        m = json.loads((job_dir(root, by_agent[agent]) / "metrics.json").read_text())
        out[agent] = {
            "label": AGENTS[agent].label, "job": by_agent[agent],
            **{k: m.get(k) for k in ("episodes", "collisions", "collision_rate", "completion_rate", "off_road_rate",
                                     "mean_speed_mps", "speed_std_mps", "min_distance_m", "time_in_lane",
                                     "lane_keeping", "lane_changes", "steps")},
            "fallback_steps": row["fallback_steps"], "left_start_lane_episodes": row["left_start_lane_episodes"],
            "planner_ms": {k: (m.get("planner") or {}).get(k) for k in ("median_ms", "p95_ms", "max_ms")},
            "vs_" + baseline: row["vs_baseline"],
            "per_episode": [{k: e.get(k) for k in _PER_EPISODE_KEYS} for e in m.get("per_episode", [])],
        }
    return {a: out[a] for a in agents}


def training_summaries(root: pathlib.Path, plan: Plan, learner: str) -> tuple[str, list[tuple[dict, list[dict]]]]:
    """(where from, [(training_summary, its episode rows)]) of the model the main comparison drives with.
    Episode rows (episodes.csv) exist in a training run's seed directories, not in a shipped model."""
    key = next(j.model for j in plan.group("main").values() if j.model and j.model.startswith(learner + "/"))
    entry = plan.models[key]
    if entry["source"] == "shipped":
        kept = root / MODELS / entry["name"] / SUMMARY
        return f"shipped model {entry['name']}", [(json.loads(kept.read_text()), [])]
    seeds = sorted(model_path(plan, key, root).glob(f"seed_*/{SUMMARY}"))
    return (f"trained here ({entry['job']})",
            [(json.loads(s.read_text()), _rows(s.parent / "episodes.csv")) for s in seeds])


def _rows(path: pathlib.Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def training_cost(root: pathlib.Path, plan: Plan, learner: str) -> dict[str, Any]:
    source, summaries = training_summaries(root, plan, learner)
    seeds = [{k: s.get(k) for k in ("seed", "steps", "wall_time_s", "episodes", "collisions",
                                    "collisions_per_10k_steps", "steps_to_converge", "plateau_return")}
             for s, _ in summaries]
    return {"source": source, "seeds": seeds, "total_steps": sum(s["steps"] or 0 for s in seeds),
            "total_wall_time_s": round(sum(s["wall_time_s"] or 0.0 for s in seeds), 1),
            "collisions": sum(s["collisions"] or 0 for s in seeds)}


# --- tables ----------------------------------------------------------------------------------------
def paper_table(data: dict[str, Any]) -> Table:
    r = data["reproduction"]
    head = ("agent", "collision rate", "average speed [m/s]", "completion rate", "vs MPC, paired [m/s]",
            f"{PAPER_LABEL}: method", f"{PAPER_LABEL}: collision rate", f"{PAPER_LABEL}: average speed [m/s]",
            f"{PAPER_LABEL}: completion rate")
    rows = []
    for agent in MAIN_AGENTS:
        a, p = data["agents"][agent], PAPER.get(agent)
        paper = (p["method"], p["collision_rate"], p["speed"], p["completion_rate"]) if p else ("—",) * 4
        rows.append((a["label"], _rate(a["collision_rate"], a["collisions"], a["episodes"]), _speed(a),
                     _pct(a["completion_rate"]), _paired(a.get("vs_mpc")), *paper))
    episodes = f"{r['episodes']} episode{'s' if r['episodes'] != 1 else ''}"
    note = (f"Ours: {r['scenario']} ({r['variant']}), {episodes} of {r['duration_s']:g} s per agent, "
            f"run seed {r['seed']}: every agent drives the same traffic. Speed: mean ± std over episodes of the "
            f"episode's mean speed. \"vs MPC\": per-episode paired difference, mean ± s.e. (episodes faster). "
            f"{PAPER_LABEL}: the paper's Table (Section VI), 30 runs in its own CARLA traffic, not ours.")
    return Table(f"The paper's table: {r['scenario']} ({r['variant']})", head, tuple(rows), note)


def runs_table(title: str, runs: dict[str, Any], baseline: str = "mpc") -> Table:
    head = ("agent", "episodes", "collisions", "completion", "mean speed [m/s]", "min gap [m]", "fallback steps",
            "lane changes", f"vs {AGENTS[baseline].label} [m/s]")
    rows = tuple((a["label"], str(a["episodes"]), str(a["collisions"]), _pct(a["completion_rate"]), _speed(a),
                  _num(a["min_distance_m"]), str(a["fallback_steps"]), str(a["lane_changes"]),
                  _paired(a.get("vs_" + baseline)) if agent != baseline else "baseline")
                 for agent, a in runs.items())
    return Table(title, head, rows)


def density_table(data: dict[str, Any]) -> Table:
    counts = list(data["density"])
    agents = list(data["density"][counts[0]]) if counts else []
    head = ("vehicles", *[f"{AGENTS[a].label}: speed [m/s] (collisions)" for a in agents])
    rows = tuple((n, *[f"{_speed(data['density'][n][a])} ({data['density'][n][a]['collisions']})" for a in agents])
                 for n in counts)
    return Table("Speed against traffic density (dense-highway, paper)", head, rows,
                 "scenario.n_traffic vehicles spawned within 180 m ahead (and 40 m behind), never re-spawned.")


def training_table(data: dict[str, Any]) -> Table:
    head = ("learner", "model", "seeds", "steps per seed", "wall time", "episodes", "collisions in training",
            "per 10k steps", "converged at")
    rows = []
    for learner, t in data["training"].items():
        seeds = t["seeds"]
        rows.append((learner, t["source"], str(len(seeds)), ", ".join(str(s["steps"]) for s in seeds),
                     f"{t['total_wall_time_s'] / 60:.1f} min", ", ".join(str(s["episodes"]) for s in seeds),
                     str(t["collisions"]), "; ".join(",".join(map(str, s["collisions_per_10k_steps"] or []))
                                                    for s in seeds),
                     ", ".join("—" if s["steps_to_converge"] is None else str(s["steps_to_converge"]) for s in seeds)))
    return Table("Training cost of the models", head, tuple(rows),
                 "From the models' training_summary.json (a shipped model holds the seed it was exported from).")


def tables(data: dict[str, Any]) -> list[Table]:
    names = {"static-obstacles": "Static obstacles (weave)", "blocked": "Static obstacles, blocked (stop safely)",
             "cut-in": "Cut-in at t = 5.6 s"}
    return [paper_table(data), runs_table("All agents, paired against MPC", data["agents"]),
            *[runs_table(names[g], runs) for g, runs in data["scenarios"].items()],
            density_table(data), training_table(data)]


def write(root: pathlib.Path, plan: Plan) -> dict[str, Any]:
    data = collect(root, plan)
    (root / "comparison.json").write_text(json.dumps(data, indent=2))
    (root / "comparison.md").write_text("# Reproduction of the paper's Section VI\n\n"
                                        + "\n\n".join(t.markdown() for t in tables(data)) + "\n")
    return data


# --- formatting ------------------------------------------------------------------------------------
def _finite(v) -> bool:
    return v is not None and math.isfinite(v)


def _pct(v) -> str:
    return f"{100 * v:.1f} %" if _finite(v) else "—"


def _rate(rate, count, n) -> str:
    return f"{_pct(rate)} ({count}/{n})"


def _speed(a: dict) -> str:
    return f"{a['mean_speed_mps']:.2f} ± {a['speed_std_mps']:.2f}"


def _num(v) -> str:
    return f"{v:.2f}" if _finite(v) else "—"


def _paired(vs: dict | None) -> str:
    if not vs:
        return "—"
    se = f" ± {vs['se_mps']:.2f}" if _finite(vs["se_mps"]) else ""
    return f"{vs['mean_diff_mps']:+.2f}{se} ({vs['faster_episodes']}/{vs['episodes']} faster)"
