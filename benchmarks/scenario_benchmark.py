"""Measurements of the scenarios themselves: env throughput and traffic safety.

``python benchmarks/scenario_benchmark.py`` prints both; the functions return the figures.
"""
from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from tendency.scenarios.registry import make_scenario


def steps_per_second(name: str = "dense-highway", variant: str = "default", steps: int = 800,
                     speed: float = 12.0, seed: int = 0) -> float:
    """Env steps per second under a constant ``[speed, 0]`` command (ego drives through traffic)."""
    env = make_scenario(name, variant, end_on_collision=False)
    env.reset(seed=seed)
    action = np.array([speed, 0.0], dtype=np.float32)
    start = time.perf_counter()
    done = 0
    while done < steps:
        _, _, term, trunc, _ = env.step(action)
        done += 1
        if term or trunc:
            env.reset()
    return done / (time.perf_counter() - start)


def lane_following_speed(scene: Any, desired: float) -> float:
    """A reasonable lane-keeping ego: IDM-like speed command behind its lane's leader."""
    ego, traffic = scene.ego, scene.traffic
    same_lane = np.abs(traffic[:, 1] - ego[1]) < 2.75
    ahead = same_lane & (traffic[:, 0] > ego[0])
    if not ahead.any():
        return desired
    i = np.flatnonzero(ahead)[np.argmin(traffic[ahead, 0])]
    gap = traffic[i, 0] - ego[0] - 5.0
    # Speed that keeps a 1.5 s time gap plus 5 m, never above the desired speed.
    return float(np.clip(min(desired, traffic[i, 3] + 0.5 * (gap - 5.0 - 1.5 * ego[3])), 0.0, desired))


def traffic_safety(episodes: int = 20, ego: str = "constant", speed: float = 12.0,
                   duration_s: float = 80.0) -> dict[str, Any]:
    """Traffic crashes in dense-highway episodes.

    ``ego="constant"``: the ego holds ``speed`` and drives through traffic (``end_on_collision=False``);
    ``ego="following"``: the ego keeps its lane and follows its leader (a reasonable driver), episodes
    end on an ego collision. Returns crashed-vehicle counts, ego collisions and lane changes.
    """
    env = make_scenario("dense-highway", end_on_collision=(ego != "constant"), duration_s=duration_s)
    crashed_vehicles, ego_collisions, lane_changes, steps = 0, 0, 0, 0
    for seed in range(episodes):
        env.reset(seed=seed)
        lanes = env.scene.lane_map.lane_of(env.scene.traffic[:, 1])
        while True:
            v = speed if ego == "constant" else lane_following_speed(env.scene, speed)
            _, _, term, trunc, info = env.step(np.array([v, 0.0], dtype=np.float32))
            steps += 1
            now = env.scene.lane_map.lane_of(env.scene.traffic[:, 1])
            lane_changes += int(np.sum(now != lanes))
            lanes = now
            if term or trunc:
                break
        crashed_vehicles += info["traffic_crashes"]
        ego_collisions += int(info["collided"] and ego != "constant")
    return {"episodes": episodes, "ego": ego, "speed": speed, "steps": steps,
            "traffic_crashed_vehicles": crashed_vehicles, "ego_collisions": ego_collisions,
            "traffic_lane_changes": lane_changes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    report = {f"steps_per_s/{name}": round(steps_per_second(name), 1)
              for name in ("dense-highway", "cut-in", "static-obstacles")}
    report["safety/constant"] = traffic_safety(args.episodes, "constant", 12.0)
    report["safety/following"] = traffic_safety(args.episodes, "following", 15.0)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
