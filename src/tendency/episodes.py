"""What an episode leaves behind: its per-step log and safety accounting (:class:`EpisodeLog`), why it ended,
and the evaluation episodes' seeds. Shared by the evaluation roll-out, the training environments and the stress
suite, so it sits below all of them."""
from __future__ import annotations

import csv
import io
import pathlib
from dataclasses import dataclass, field

import numpy as np

from tendency.errors import ConfigError
from tendency.outdir import write_atomically
from tendency.perception.scene import SPEED
from tendency.planning.results import Rung


LANE_CENTRE_TOLERANCE_M = 1.0  # [m] "on a lane centre" (the lane-discipline requirement)
LANE_CHANGE_WINDOW_S = 3.0  # [s] either side of a lane crossing counts as "changing lane"


def end_reason(info: dict, truncated: bool) -> str:
    """Why an episode ended, from the simulator's final ``info``."""
    reasons = ("collided", "highway_env_crashed", "off_road", "goal_reached", "route_end", "standstill")
    return next((k for k in reasons if info.get(k)), "time_limit" if truncated else "terminated")


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """Episode seeds derived from the run seed: the same ``seed`` gives every agent the same traffic."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(episodes, dtype=np.uint32)]


@dataclass
class EpisodeLog:
    """Everything that happened in one episode, step by step (enough to redraw every figure)."""

    seed: int
    n_lanes: int = 3
    lane_width: float = 3.5  # [m]; lane j's centre is at d = j * lane_width
    lane_centres: tuple[float, ...] | None = None  # [m] each lane's centre d where lanes differ in width (a replay)
    time: list[float] = field(default_factory=list)
    ego: list[np.ndarray] = field(default_factory=list)  # [s, d, heading, speed] before the step
    control: list[np.ndarray] = field(default_factory=list)  # [v, delta_f] applied
    tendency: list[float] = field(default_factory=list)
    lane: list[int] = field(default_factory=list)
    # [m] the centre of the ego's lane in each step's scene: where lanes change width along the road it moves
    lane_centre: list[float] = field(default_factory=list)
    lane_weights: list[np.ndarray] = field(default_factory=list)
    rung: list[int] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    failures: int = 0  # failed solver attempts (each answered by the next rung)
    min_gap_m: list[float] = field(default_factory=list)  # bumper-to-bumper gap to the nearest box after the step
    plan: list[np.ndarray] = field(default_factory=list)  # planned states (N_p + 1, 3)
    traffic: list[np.ndarray] = field(default_factory=list)  # (n, 4) before the step
    traffic_ids: list[np.ndarray] = field(default_factory=list)
    collided: bool = False
    at_fault: bool = False  # a contact the ego is to blame for (DrivingEnv.at_fault)
    at_fault_nuplan: bool = False  # ... under nuPlan's rule (DrivingEnv.at_fault_nuplan)
    off_road: bool = False
    completed: bool = False
    end_reason: str = ""
    # a replay's human driver the ego replaced, over the same steps (pair_with_human): speed before each step,
    # bumper gap to the nearest recorded box after it, distance from the first to the last step's scene
    human_speed: list[float] = field(default_factory=list)
    human_min_gap_m: list[float] = field(default_factory=list)
    human_distance_m: float | None = None
    # a stock highway-env environment's own accounting (tendency.scenarios.stock_highway): its reward after each
    # step, its crash judgement (vehicle.crashed), the factor to the stock-scale return, the episode's seconds
    highway_env_reward: list[float] = field(default_factory=list)
    highway_env_crashed: bool = False
    highway_env_return_weight: float = 1.0
    highway_env_seconds: float = 0.0
    # a scenario with a goal region (the interactive benchmark): whether the ego reached it, and when [s]
    goal_reached: bool | None = None
    time_to_goal_s: float | None = None
    # a reactive replay (pair_with_handovers): the recorded vehicles that handed over to IDM, in order (obstacle
    # id, time [s], id of the vehicle they came within braking distance of, -1 the ego), and the contacts among
    # traffic with a handed-over vehicle in them; None elsewhere
    handovers: dict[str, np.ndarray] | None = None
    traffic_crashes: int = 0
    # a road with a lane that ends, the ego starting in it (an on-ramp, a lane drop): whether it left that lane
    # before its end; None elsewhere
    merged: bool | None = None

    @property
    def steps(self) -> int:
        return len(self.time)

    def record(self, scene, decision, control: np.ndarray, info: dict, *, keep_traffic: bool = True) -> None:
        """Append one step: the scene before it, the decision taken, and what the simulator reported."""
        plan = decision.plan
        self.time.append(float(scene.time))
        self.ego.append(np.array(scene.ego, dtype=float))
        self.control.append(np.array(control, dtype=float))
        self.tendency.append(float(decision.tendency))
        self.lane.append(int(scene.ego_lane))
        self.lane_centre.append(float(scene.lane_map.centres[self.lane[-1]]))
        self.lane_weights.append(np.asarray(plan.lane_weights, dtype=float))
        self.rung.append(int(plan.rung))
        self.solve_ms.append(float(plan.solve_ms))
        self.iterations.append(int(plan.iterations))
        self.failures += len(plan.failures)
        self.min_gap_m.append(float(info.get("min_gap_m", np.nan)))
        self.at_fault |= bool(info.get("at_fault_collision", False))
        self.at_fault_nuplan |= bool(info.get("at_fault_nuplan_collision", False))
        self.plan.append(np.asarray(plan.states, dtype=np.float32))
        if "highway_env_reward" in info:
            self.highway_env_reward.append(float(info["highway_env_reward"]))
            self.highway_env_crashed |= bool(info["highway_env_crashed"])
            self.highway_env_return_weight = float(info["highway_env_return_weight"])
            self.highway_env_seconds = float(info["time"])
        if keep_traffic:
            self.traffic.append(np.asarray(scene.traffic, dtype=np.float32))
            self.traffic_ids.append(np.asarray(scene.traffic_ids))

    def finish(self, info: dict, truncated: bool) -> None:
        """Close the episode with the simulator's final flags."""
        self.collided = bool(info.get("collided", False))
        self.off_road = bool(info.get("off_road", False))
        self.completed = bool(info.get("completed", False))
        self.end_reason = end_reason(info, truncated)
        if "goal_reached" in info:
            self.goal_reached = bool(info["goal_reached"])
            self.time_to_goal_s = info.get("time_to_goal_s")
        self.traffic_crashes = int(info.get("traffic_crashes", 0))
        if "merged" in info:
            self.merged = bool(info["merged"])

    def pair_with_human(self, reference: dict[str, np.ndarray], dt: float) -> None:
        """Keep the replaced human's recorded drive (``DrivingEnv.human_reference``) over this episode's steps."""
        if not self.time:
            return
        first = int(round(self.time[0] / dt))
        k = first + np.arange(self.steps)  # the recording's step of each scene the ego acted in
        after = np.minimum(k + 1, len(reference["time"]) - 1)
        state = reference["state"]
        self.human_speed = [float(v) for v in state[k, SPEED]]
        self.human_min_gap_m = [float(g) for g in reference["min_gap_m"][after]]
        # from the first to the last scene the ego acted in, as the ego's own distance_m
        self.human_distance_m = float(state[k[-1], 0] - state[first, 0])

    def summary(self) -> dict:
        speeds = np.array([e[SPEED] for e in self.ego]) if self.ego else np.zeros(1)
        human = {}
        if self.human_speed:
            human_speed = float(np.mean(self.human_speed))
            human = {"human": {"mean_speed_mps": human_speed, "min_distance_m": float(np.min(self.human_min_gap_m)),
                               "distance_m": self.human_distance_m},
                     "speed_vs_human_mps": float(np.mean(speeds)) - human_speed}
        return {
            "seed": self.seed,
            "collided": bool(self.collided),
            "at_fault_collision": bool(self.at_fault),
            "at_fault_nuplan_collision": bool(self.at_fault_nuplan),
            "off_road": bool(self.off_road),
            "completed": bool(self.completed),
            "end_reason": self.end_reason,
            "mean_speed_mps": float(np.mean(speeds)),
            "min_distance_m": float(np.min(self.min_gap_m)) if self.min_gap_m else float("nan"),
            "steps": self.steps,
            "distance_m": float(self.ego[-1][0] - self.ego[0][0]) if self.ego else 0.0,
            "fallbacks": int(sum(r != Rung.NOMINAL for r in self.rung)),
            "emergency_steps": int(sum(r == Rung.EMERGENCY for r in self.rung)),
            "failures": int(self.failures),
            "time_in_lane": [float(np.mean(np.array(self.lane) == j)) for j in range(self.n_lanes)] if self.lane else [],
            **self.lane_discipline(),
            **human,
            **self._highway_env_summary(),
            **self._goal_summary(),
            **({"merged": bool(self.merged),
                "merge_success": bool(self.merged and not self.collided and not self.off_road)}
               if self.merged is not None else {}),
            **({"handovers": int(self.handovers["vehicle_id"].size),
                "first_handover_s": (float(self.handovers["time_s"][0]) if self.handovers["time_s"].size else None),
                "traffic_crashes": int(self.traffic_crashes)} if self.handovers is not None else {}),
        }

    def _highway_env_summary(self) -> dict:
        """A stock highway-env episode's own return, length and crash judgement; empty on other scenarios."""
        if not self.highway_env_reward:
            return {}
        total = float(np.sum(self.highway_env_reward))
        return {"highway_env": {"return": self.highway_env_return_weight * total, "reward_sum": total,
                                "env_steps": len(self.highway_env_reward), "episode_s": self.highway_env_seconds,
                                "crashed": bool(self.highway_env_crashed)}}

    def _goal_summary(self) -> dict:
        """The benchmark's success (goal reached in time, no collision, on the road) where there is a goal."""
        if self.goal_reached is None:
            return {}
        success = bool(self.goal_reached and not self.collided and not self.off_road)
        return {"goal_reached": bool(self.goal_reached), "success": success,
                "time_to_goal_s": self.time_to_goal_s if self.goal_reached else None}

    def lane_discipline(self, tolerance_m: float = LANE_CENTRE_TOLERANCE_M,
                        window_s: float = LANE_CHANGE_WINDOW_S) -> dict:
        """How well the ego keeps to lane centres outside lane changes.

        A lane change is the stretch of ``window_s`` either side of a step where the ego's lane (nearest
        centre) changes; ``lane_keeping`` is the fraction of the other steps with ``|d - lane centre| <=
        tolerance_m``, ``lane_changes`` the number of lane crossings.
        """
        if not self.ego:
            return {"lane_keeping": float("nan"), "lane_keeping_steps": 0, "lane_changes": 0,
                    "lateral_error_m": float("nan")}
        d = np.array([e[1] for e in self.ego])
        lane = np.array(self.lane)
        if len(self.lane_centre) == len(d):  # each step's own lane centre (older logs have none)
            off = np.abs(d - np.asarray(self.lane_centre))
        else:
            centres = (np.asarray(self.lane_centres) if self.lane_centres is not None
                       else np.arange(self.n_lanes) * self.lane_width)
            off = np.abs(d - centres[lane])
        crossings = np.flatnonzero(np.diff(lane) != 0) + 1
        dt = float(np.median(np.diff(self.time))) if len(self.time) > 1 else 0.1
        half = int(round(window_s / max(dt, 1e-9)))
        changing = np.zeros(len(d), dtype=bool)
        for k in crossings:
            changing[max(k - half, 0): k + half + 1] = True
        keeping = off[~changing] <= tolerance_m
        return {"lane_keeping": float(np.mean(keeping)) if keeping.size else 1.0,
                "lane_keeping_steps": int(keeping.size), "lane_changes": int(len(crossings)),
                # mean distance from the lane centre outside lane changes (how well a curve is followed)
                "lateral_error_m": float(np.mean(off[~changing])) if keeping.size else 0.0}

    def save(self, directory: pathlib.Path, index: int) -> None:
        """``episode_XXX.npz`` with every array, and ``episode_XXX.csv`` with the ego's per-step record.

        Each file is written under a hidden temporary name and renamed when complete, the ``.npz`` last: an
        episode whose ``.npz`` is there is whole (what a continued evaluation reuses, :meth:`load`)."""
        stem = directory / f"episode_{index:03d}"
        n_max = max((len(t) for t in self.traffic), default=0)
        traffic = np.full((self.steps, n_max, 4), np.nan)
        ids = np.full((self.steps, n_max), -1, dtype=int)
        for k, (t, i) in enumerate(zip(self.traffic, self.traffic_ids)):
            traffic[k, : len(t)] = t
            ids[k, : len(i)] = i
        arrays = io.BytesIO()
        np.savez_compressed(
            arrays, seed=self.seed, n_lanes=self.n_lanes, lane_width=self.lane_width, failures=self.failures,
            **({"lane_centres": np.array(self.lane_centres)} if self.lane_centres is not None else {}),
            **({"human_distance_m": self.human_distance_m} if self.human_distance_m is not None else {}),
            **({"goal_reached": self.goal_reached} if self.goal_reached is not None else {}),
            **({"merged": self.merged} if self.merged is not None else {}),
            **({"time_to_goal_s": self.time_to_goal_s} if self.time_to_goal_s is not None else {}),
            time=np.array(self.time), ego=np.array(self.ego),
            control=np.array(self.control), tendency=np.array(self.tendency), lane=np.array(self.lane),
            lane_centre=np.array(self.lane_centre),
            lane_weights=np.array(self.lane_weights), rung=np.array(self.rung), solve_ms=np.array(self.solve_ms),
            iterations=np.array(self.iterations), min_gap_m=np.array(self.min_gap_m), plan=np.array(self.plan),
            traffic=traffic, traffic_ids=ids, collided=self.collided, at_fault=self.at_fault,
            at_fault_nuplan=self.at_fault_nuplan, off_road=self.off_road,
            completed=self.completed, end_reason=self.end_reason,
            **({"human_speed": np.array(self.human_speed), "human_min_gap_m": np.array(self.human_min_gap_m)}
               if self.human_speed else {}),
            **({"highway_env_reward": np.array(self.highway_env_reward),
                "highway_env_crashed": self.highway_env_crashed,
                "highway_env_return_weight": self.highway_env_return_weight,
                "highway_env_seconds": self.highway_env_seconds} if self.highway_env_reward else {}),
            **({f"handover_{k}": v for k, v in self.handovers.items()} if self.handovers is not None else {}),
            **({"traffic_crashes": self.traffic_crashes} if self.handovers is not None else {}),
        )
        text = io.StringIO(newline="")
        w = csv.writer(text)
        w.writerow(["time_s", "s_m", "d_m", "heading_rad", "speed_mps", "cmd_speed_mps", "cmd_steer_rad",
                    "tendency", "lane", "rung", "solve_ms", "iterations", "min_gap_m"])
        for k in range(self.steps):
            e, c = self.ego[k], self.control[k]
            w.writerow([f"{self.time[k]:.2f}", f"{e[0]:.3f}", f"{e[1]:.3f}", f"{e[2]:.5f}", f"{e[3]:.3f}",
                        f"{c[0]:.3f}", f"{c[1]:.5f}", f"{self.tendency[k]:.4f}", self.lane[k], self.rung[k],
                        f"{self.solve_ms[k]:.3f}", self.iterations[k], f"{self.min_gap_m[k]:.3f}"])
        write_atomically(stem.with_suffix(".csv"), text.getvalue().encode())
        write_atomically(stem.with_suffix(".npz"), arrays.getvalue())

    @classmethod
    def load(cls, path: pathlib.Path) -> EpisodeLog:
        """The log :meth:`save` wrote to ``path`` (``episode_XXX.npz``): the same summary and metrics as the
        log that was saved (the traffic without its padding)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                a = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"episode log '{path}' is unreadable: {exc}") from None
        missing = [k for k in ("n_lanes", "lane_width", "failures", "time", "ego", "rung") if k not in a]
        if missing:
            raise ConfigError(f"episode log '{path}' has no '{missing[0]}' (written by an older version); "
                              f"it cannot be continued: choose a new --out")
        log = cls(seed=int(a["seed"]), n_lanes=int(a["n_lanes"]), lane_width=float(a["lane_width"]),
                  lane_centres=tuple(float(c) for c in a["lane_centres"]) if "lane_centres" in a else None)
        log.time = [float(t) for t in a["time"]]
        log.ego = list(a["ego"])
        log.control = list(a["control"])
        log.tendency = [float(x) for x in a["tendency"]]
        log.lane = [int(x) for x in a["lane"]]
        log.lane_centre = [float(x) for x in a["lane_centre"]] if "lane_centre" in a else []
        log.lane_weights = list(a["lane_weights"])
        log.rung = [int(x) for x in a["rung"]]
        log.solve_ms = [float(x) for x in a["solve_ms"]]
        log.iterations = [int(x) for x in a["iterations"]]
        log.min_gap_m = [float(x) for x in a["min_gap_m"]]
        log.plan = list(a["plan"])
        if a["traffic"].ndim == 3 and a["traffic"].shape[1]:
            log.traffic = [t[i >= 0].astype(np.float32) for t, i in zip(a["traffic"], a["traffic_ids"])]
            log.traffic_ids = [i[i >= 0] for i in a["traffic_ids"]]
        log.failures = int(a["failures"])
        log.collided, log.at_fault = bool(a["collided"]), bool(a["at_fault"])
        log.at_fault_nuplan = bool(a["at_fault_nuplan"]) if "at_fault_nuplan" in a else False
        log.off_road, log.completed = bool(a["off_road"]), bool(a["completed"])
        log.end_reason = str(a["end_reason"])
        if "human_speed" in a:
            log.human_speed = [float(x) for x in a["human_speed"]]
            log.human_min_gap_m = [float(x) for x in a["human_min_gap_m"]]
        if "human_distance_m" in a:
            log.human_distance_m = float(a["human_distance_m"])
        if "highway_env_reward" in a:
            log.highway_env_reward = [float(x) for x in a["highway_env_reward"]]
            log.highway_env_crashed = bool(a["highway_env_crashed"])
            log.highway_env_return_weight = float(a["highway_env_return_weight"])
            log.highway_env_seconds = float(a["highway_env_seconds"])
        if "goal_reached" in a:
            log.goal_reached = bool(a["goal_reached"])
        if "merged" in a:
            log.merged = bool(a["merged"])
        if "time_to_goal_s" in a:
            log.time_to_goal_s = float(a["time_to_goal_s"])
        if "handover_vehicle_id" in a:
            log.handovers = {k: a[f"handover_{k}"].copy() for k in ("vehicle_id", "time_s", "behind_id")}
            log.traffic_crashes = int(a["traffic_crashes"])
        return log
