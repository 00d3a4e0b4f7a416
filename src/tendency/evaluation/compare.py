"""``tendency compare``: several evaluation runs against a baseline, paired episode by episode.

Runs evaluated with the same ``--seed`` and ``--episodes`` drive the same traffic episode for episode, so the
per-episode difference in mean speed removes most of the traffic's variance (one episode's traffic moves
every agent's speed by ± 1 m/s). The table reports, per run, the usual totals, in how many episodes the
ego left its start lane (e.g. changed lane rather than yield in ``cut-in``), and the paired difference
against the baseline: mean ± standard error over episodes, and in how many episodes the run was faster.
Runs whose episode seeds differ are refused: an unpaired difference would look paired.
"""
from __future__ import annotations

import json
import math
import pathlib
from dataclasses import dataclass

import numpy as np
import yaml

from tendency.errors import ConfigError


@dataclass(frozen=True)
class RunSummary:
    path: pathlib.Path
    label: str
    seeds: tuple[int, ...]
    speeds: np.ndarray  # (episodes,) mean speed per episode [m/s]
    metrics: dict
    left_start_lane: int  # episodes in which the ego spent time outside its start lane


def load_run(path: pathlib.Path) -> RunSummary:
    path = pathlib.Path(path)
    metrics_file, config_file = path / "metrics.json", path / "config.yaml"
    if not metrics_file.is_file() or not config_file.is_file():
        raise ConfigError(f"compare: '{path}' is not a finished evaluation run (no metrics.json / config.yaml)")
    try:
        metrics = json.loads(metrics_file.read_text())
        config = yaml.safe_load(config_file.read_text()) or {}
    except (ValueError, yaml.YAMLError) as exc:
        raise ConfigError(f"compare: '{path}' has an unreadable metrics.json or config.yaml ({exc})") from None
    per_episode = metrics.get("per_episode") or []
    seeds = tuple(int(e["seed"]) for e in per_episode)
    speeds = np.array([float(e["mean_speed_mps"]) for e in per_episode])
    agent = config.get("agent", metrics.get("agent", "?"))
    tendency = config.get("tendency")
    label = agent if tendency is None or agent == "mpc" else f"{agent} ({tendency})"
    start = int((config.get("scenario_config") or {}).get("ego_start_lane", 1))
    left = sum(1 for e in per_episode if len(e.get("time_in_lane") or []) > start and e["time_in_lane"][start] < 1.0)
    return RunSummary(path, label, seeds, speeds, metrics, left)


def paired(run: RunSummary, baseline: RunSummary) -> dict:
    """Paired speed difference ``run - baseline`` over their common episodes (same seeds, same order)."""
    scenario = (run.metrics.get("scenario"), run.metrics.get("variant"))
    if scenario != (baseline.metrics.get("scenario"), baseline.metrics.get("variant")):
        raise ConfigError(f"compare: '{run.path}' drove {scenario[0]}/{scenario[1]}, the baseline '{baseline.path}' "
                          f"{baseline.metrics.get('scenario')}/{baseline.metrics.get('variant')}: compare like with like")
    if run.seeds != baseline.seeds:
        raise ConfigError(f"compare: '{run.path}' and the baseline '{baseline.path}' drove different episodes "
                          "(evaluate both with the same --seed and --episodes)")
    d = run.speeds - baseline.speeds
    n = len(d)
    se = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    return {"mean_diff_mps": float(np.mean(d)) if n else float("nan"), "se_mps": se,
            "faster_episodes": int(np.sum(d > 0)), "slower_episodes": int(np.sum(d < 0)), "episodes": n}


def compare(runs: list[pathlib.Path], baseline: pathlib.Path) -> list[dict]:
    base = load_run(baseline)
    rows = []
    for r in [base] + [load_run(p) for p in runs]:
        m = r.metrics
        row = {"run": str(r.path), "label": r.label, "episodes": len(r.seeds),
               "collisions": m.get("collisions"), "completion_rate": m.get("completion_rate"),
               "mean_speed_mps": m.get("mean_speed_mps"), "speed_std_mps": m.get("speed_std_mps"),
               "min_distance_m": m.get("min_distance_m"),
               "fallback_steps": (m.get("planner") or {}).get("fallbacks"),
               "lane_keeping": m.get("lane_keeping"),  # runs from before the metric existed have none
               "left_start_lane_episodes": r.left_start_lane}
        row["vs_baseline"] = None if r is base else paired(r, base)
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """A Markdown table (also readable in a terminal)."""
    head = ("| run | agent | collisions | completion | mean speed [m/s] | min gap [m] | fallback steps "
            "| lane keeping | left start lane | vs baseline [m/s] | faster in |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for row in rows:
        vs = row["vs_baseline"]
        diff = "baseline" if vs is None else f"{vs['mean_diff_mps']:+.2f} ± {vs['se_mps']:.2f}"
        wins = "" if vs is None else f"{vs['faster_episodes']}/{vs['episodes']}"
        completion = row["completion_rate"]
        lines.append(
            f"| {pathlib.Path(row['run']).name} | {row['label']} | {row['collisions']} "
            f"| {'' if completion is None else f'{100 * completion:.0f} %'} "
            f"| {row['mean_speed_mps']:.2f} ± {row['speed_std_mps']:.2f} | {_num(row['min_distance_m'])} "
            f"| {'' if row['fallback_steps'] is None else row['fallback_steps']} "
            f"| {_percent(row.get('lane_keeping'))} "
            f"| {row['left_start_lane_episodes']}/{row['episodes']} | {diff} | {wins} |")
    return "\n".join(lines)


def _num(v) -> str:
    return "" if v is None else f"{v:.2f}"


def _percent(v) -> str:
    return "" if v is None or not math.isfinite(v) else f"{100 * v:.1f} %"
