"""Aggregate metrics over episodes (the paper's Table: collision rate, speed, completion) plus timing."""
from __future__ import annotations

import numpy as np

from tendency.episodes import EpisodeLog
from tendency.planning.nmpc import Rung


def aggregate(logs: list[EpisodeLog]) -> dict:
    """Metrics over all episodes. Speeds are per-episode means, then mean +- std across episodes (as the paper)."""
    summaries = [log.summary() for log in logs]
    n = len(logs)
    ep_speed = np.array([s["mean_speed_mps"] for s in summaries])
    solve = np.concatenate([np.asarray(log.solve_ms) for log in logs]) if logs else np.zeros(0)
    rungs = np.concatenate([np.asarray(log.rung, dtype=int) for log in logs]) if logs else np.zeros(0, int)
    lanes = np.concatenate([np.asarray(log.lane, dtype=int) for log in logs]) if logs else np.zeros(0, int)
    tend = np.concatenate([np.asarray(log.tendency) for log in logs]) if logs else np.zeros(0)
    n_lanes = logs[0].n_lanes if logs else 0
    gaps = [s["min_distance_m"] for s in summaries if np.isfinite(s["min_distance_m"])]
    pct = (lambda q: float(np.percentile(solve, q))) if solve.size else (lambda q: float("nan"))
    return {
        "episodes": n,
        "collisions": int(sum(s["collided"] for s in summaries)),
        "collision_rate": float(np.mean([s["collided"] for s in summaries])) if n else 0.0,
        # episodes with a contact the ego is to blame for (every contact but being hit from behind in a held lane)
        "at_fault_collisions": int(sum(s["at_fault_collision"] for s in summaries)),
        "at_fault_collision_rate": float(np.mean([s["at_fault_collision"] for s in summaries])) if n else 0.0,
        # the same under nuPlan's rule (DrivingEnv.at_fault_nuplan): not at fault when stopped or hit from behind
        "at_fault_nuplan_collisions": int(sum(s["at_fault_nuplan_collision"] for s in summaries)),
        "at_fault_nuplan_collision_rate": (float(np.mean([s["at_fault_nuplan_collision"] for s in summaries]))
                                           if n else 0.0),
        "off_road_rate": float(np.mean([s["off_road"] for s in summaries])) if n else 0.0,
        "completion_rate": float(np.mean([s["completed"] for s in summaries])) if n else 0.0,
        "mean_speed_mps": float(np.mean(ep_speed)) if n else 0.0,
        "speed_std_mps": float(np.std(ep_speed)) if n else 0.0,
        "min_distance_m": float(min(gaps)) if gaps else float("nan"),
        "steps": int(sum(s["steps"] for s in summaries)),
        "time_in_lane": [float(np.mean(lanes == j)) for j in range(n_lanes)] if lanes.size else [],
        # fraction of the steps outside lane changes within 1 m of a lane centre (EpisodeLog.lane_discipline)
        "lane_keeping": _weighted(summaries, "lane_keeping", "lane_keeping_steps"),
        "lateral_error_m": _weighted(summaries, "lateral_error_m", "lane_keeping_steps"),
        "lane_changes": int(sum(s["lane_changes"] for s in summaries)),
        "mean_tendency": float(np.nanmean(tend)) if tend.size and np.isfinite(tend).any() else None,
        # share of all steps answered by each rung of the failure ladder (nominal, retry, relaxed, emergency):
        # a run whose steps are mostly emergency plans says little about the planner it was meant to test
        "rung_share": rung_share(rungs),
        "planner": {
            "median_ms": pct(50),
            "p95_ms": pct(95),
            "p99_ms": pct(99),
            "max_ms": float(solve.max()) if solve.size else float("nan"),
            "failures": int(sum(log.failures for log in logs)),
            "fallbacks": int(np.sum(rungs != Rung.NOMINAL)),
            "rungs": {r.name.lower(): int(np.sum(rungs == r)) for r in Rung},
            # controls that reached the vehicle non-finite: the ladder exists so that this stays 0
            "unhandled_failures": int(sum(int(np.sum(~np.isfinite(np.asarray(log.control)).all(axis=1)))
                                          for log in logs if log.control)),
        },
        **_paired_with_humans(summaries),
        **_highway_env_totals(summaries),
        **_goal_metrics(summaries),
        **_merge_metrics(summaries),
        **_reactive(summaries),
        "per_episode": summaries,
    }


def rung_share(rungs: np.ndarray) -> dict[str, float]:
    """Share of the steps ``rungs`` (one ``Rung`` per step) each rung answered; zeros for no steps."""
    rungs = np.asarray(rungs, dtype=int)
    return {r.name.lower(): float(np.mean(rungs == r)) if rungs.size else 0.0 for r in Rung}


# Above this share of emergency plans, ``tendency evaluate`` warns that the planner's settings may be unusable.
EMERGENCY_WARNING_SHARE = 0.5


def emergency_warning(metrics: dict) -> str | None:
    """The warning for a run whose steps were mostly emergency plans, or None."""
    share = metrics.get("rung_share", {}).get("emergency", 0.0)
    if share <= EMERGENCY_WARNING_SHARE:
        return None
    return (f"{100 * share:.0f} % of all {metrics.get('steps', 0)} steps were emergency plans (the NLP rungs found "
            f"no plan): the planner's settings may be unusable; see metrics.json rung_share")


def _paired_with_humans(summaries: list[dict]) -> dict:
    """A replay's comparison with the recorded humans the ego replaced: their mean speed and minimum gap, and
    the ego's speed difference, paired by episode (mean +- standard error); empty for generated traffic."""
    paired = [s for s in summaries if "human" in s]
    if not paired:
        return {}
    diff = np.array([s["speed_vs_human_mps"] for s in paired])
    se = float(np.std(diff, ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
    gaps = [s["human"]["min_distance_m"] for s in paired if np.isfinite(s["human"]["min_distance_m"])]
    return {
        "human": {"mean_speed_mps": float(np.mean([s["human"]["mean_speed_mps"] for s in paired])),
                  "min_distance_m": float(min(gaps)) if gaps else float("nan"),
                  "distance_m": float(np.mean([s["human"]["distance_m"] for s in paired]))},
        "speed_vs_human_mps": {"mean": float(np.mean(diff)), "se": se, "faster": int(np.sum(diff > 0)),
                               "episodes": len(diff)},
        "distance_m": float(np.mean([s["distance_m"] for s in paired])),
    }


def _highway_env_totals(summaries: list[dict]) -> dict:
    """A stock highway-env environment's own accounting over the episodes (mean +- std of its return and episode
    length, its crash count beside our exact-box collisions); empty on other scenarios."""
    own = [s["highway_env"] for s in summaries if "highway_env" in s]
    if not own:
        return {}
    returns = np.array([h["return"] for h in own])
    seconds = np.array([h["episode_s"] for h in own])
    return {"highway_env": {
        "episodes": len(own), "mean_return": float(np.mean(returns)), "return_std": float(np.std(returns)),
        "mean_reward_sum": float(np.mean([h["reward_sum"] for h in own])),
        "mean_episode_s": float(np.mean(seconds)), "episode_s_std": float(np.std(seconds)),
        "mean_env_steps": float(np.mean([h["env_steps"] for h in own])),
        "crashes": int(sum(h["crashed"] for h in own)),
        "crash_rate": float(np.mean([h["crashed"] for h in own])),
    }}
def _reactive(summaries: list[dict]) -> dict:
    """A reactive replay's totals: recorded vehicles handed over to IDM, and contacts among traffic with a
    handed-over vehicle in them; empty elsewhere."""
    reactive = [s for s in summaries if "handovers" in s]
    if not reactive:
        return {}
    return {"handovers": int(sum(s["handovers"] for s in reactive)),
            "traffic_crashes": int(sum(s["traffic_crashes"] for s in reactive))}


def _weighted(summaries: list[dict], key: str, weight: str) -> float:
    pairs = [(s[key], s[weight]) for s in summaries if np.isfinite(s.get(key, np.nan))]
    total = sum(n for _, n in pairs)
    return float(sum(v * n for v, n in pairs) / total) if total else float("nan")


def _merge_metrics(summaries: list[dict]) -> dict:
    """Where the ego starts in a lane that ends (an on-ramp, a lane drop): ``merge_success_rate``, the share of
    those episodes in which it left that lane before its end, without a collision and on the road."""
    merging = [s for s in summaries if "merge_success" in s]
    if not merging:
        return {}
    return {"merge_episodes": len(merging),
            "merge_success_rate": float(np.mean([s["merge_success"] for s in merging]))}


def _goal_metrics(summaries: list[dict]) -> dict:
    """Where the episodes have a goal region (the interactive benchmark): ``success_rate`` (goal reached in
    time, no collision, on the road) and ``time_to_goal_s`` (mean over the successes; None without one)."""
    with_goal = [s for s in summaries if "success" in s]
    if not with_goal:
        return {}
    times = [s["time_to_goal_s"] for s in with_goal if s["success"]]
    return {"success_rate": float(np.mean([s["success"] for s in with_goal])), "successes": len(times),
            "time_to_goal_s": float(np.mean(times)) if times else None}
