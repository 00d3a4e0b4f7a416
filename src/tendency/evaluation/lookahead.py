"""A clairvoyant lane chooser over the greedy rule: how much a tendency could gain over the rule in a scenario.

The learned tendency is asked to beat the greedy rule (``--tendency greedy``). Whether that is possible depends
on how much better lane choices exist at all, with the same planner driving. :class:`LookaheadAgent` answers by
trying them: every ``every_s`` seconds it copies the simulator and the agent (traffic, random streams, the
planner's warm start and track memory) and drives each option ahead for ``horizon_s``:

- the greedy rule all the way (the base policy);
- for every other lane: the tendency of that lane for ``hold_s`` seconds, the greedy rule after it.

It then drives the option that got furthest without a collision or leaving the road, and keeps the greedy rule
unless another option gains more than ``margin_m``. This is the rollout algorithm of dynamic programming with
the greedy rule as its base policy and an exact model: the copies see the traffic's future, random draws
included, so what no causal policy can have. Its gain over the rule is an optimistic measure of the headroom
a lane-choosing tendency has in a scenario, with the same planner and safety rules (every step of every
option, and of the episode, is the planner's own, checks and fallbacks included); it is not a driver.

The copies share the planner's solvers (read-only between calls) and copy everything else, so an option's
first seconds are, bit for bit, what the episode then drives.
"""
from __future__ import annotations

import copy
import json
import math
import pathlib
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from tendency.agents.base import Agent, Decision
from tendency.evaluation.evolve import paired_difference
from tendency.evaluation.rollout import run_episode
from tendency.agents.planner_agents import TendencyAgent
from tendency.perception.scene import S, Scene
from tendency.planning.weights import lane_tendency

GREEDY = None  # the option "the greedy rule" (the tendency source's value each step)


@dataclass
class OverrideStats:
    """What a :class:`LaneOverride` did in an episode."""

    decisions: int = 0
    overrides: int = 0  # decisions that held a lane other than the rule's


@dataclass
class LookaheadStats(OverrideStats):
    """What the look-ahead did in an episode: its decisions, how often an option beat the rule by more than the
    margin, and by how much."""

    gains_m: list[float] = field(default_factory=list)  # each override's predicted gain over the rule [m]
    # per decision: the scene it was taken in and every option's progress (a teacher's labels for a learner
    # that sees only the scene; :meth:`LookaheadStats.arrays`)
    scenes: list[Scene] = field(default_factory=list)
    progress_m: list[list[float]] = field(default_factory=list)  # [greedy, lane 0, lane 1, ...] per decision

    def arrays(self) -> dict[str, np.ndarray]:
        """The decisions as arrays (``np.savez``): ``time`` (k,), ``ego`` (k, 4), ``ego_control`` (k, 2),
        ``traffic`` (k, n, 4) and ``traffic_size`` (k, n, 2) NaN-padded to the busiest scene, ``progress_m``
        (k, 1 + lanes) each option's progress over the horizon (-inf: it collided or left the road)."""
        k = len(self.scenes)
        n = max((len(sc.traffic) for sc in self.scenes), default=0)
        traffic, size = np.full((k, n, 4), np.nan), np.full((k, n, 2), np.nan)
        for i, sc in enumerate(self.scenes):
            traffic[i, : len(sc.traffic)] = sc.traffic
            if sc.traffic_size is not None:
                size[i, : len(sc.traffic)] = sc.traffic_size
        return {"time": np.array([sc.time for sc in self.scenes], dtype=float),
                "ego": np.array([sc.ego for sc in self.scenes], dtype=float).reshape(k, 4),
                "ego_control": np.array([sc.ego_control for sc in self.scenes], dtype=float).reshape(k, 2),
                "traffic": traffic, "traffic_size": size,
                "progress_m": np.array(self.progress_m, dtype=float).reshape(k, -1)}


class LaneOverride:
    """The greedy tendency agent ``inner``, with a lane of :meth:`_decide`'s choosing held over the rule: every
    ``every_s`` seconds :meth:`_decide` may :meth:`hold` a lane's tendency for ``hold_s`` seconds (or
    :meth:`release` to the rule); between holds the rule drives."""

    name = "lane-override"
    stats_type: type[OverrideStats] = OverrideStats

    def __init__(self, inner: TendencyAgent, *, every_s: float, hold_s: float):
        self.inner = inner
        self.every_s, self.hold_s = every_s, hold_s
        self._reset_state()

    def _reset_state(self) -> None:
        self.stats = self.stats_type()
        self._option: float | None = GREEDY
        self._option_until = -math.inf  # [s] scene time the option holds until
        self._next_decision = -math.inf

    def reset(self) -> None:
        self.inner.reset()
        self._reset_state()

    def act(self, scene: Scene) -> Decision:
        t = float(scene.time)
        if t >= self._next_decision - 1e-9:
            self.stats.decisions += 1
            self._decide(scene)
            self._next_decision = t + self.every_s
        option = self._option if t < self._option_until - 1e-9 else GREEDY
        return self.inner.act(scene, tendency=option)

    def hold(self, option: float, scene: Scene) -> None:
        """Drive tendency ``option`` for ``hold_s`` from ``scene``'s time on."""
        self.stats.overrides += 1
        self._option, self._option_until = option, float(scene.time) + self.hold_s

    def release(self) -> None:
        """Back to the rule now."""
        self._option, self._option_until = GREEDY, -math.inf

    def _decide(self, scene: Scene) -> None:
        raise NotImplementedError


def chosen_option(progress, margin_m: float) -> int:
    """The look-ahead's choice among options ``[greedy, lane 0, lane 1, ...]`` by their ``progress`` [m]: the
    furthest, if it got anywhere (finite) and more than ``margin_m`` further than the rule; else 0, the rule."""
    best = int(np.argmax(progress))
    return best if np.isfinite(progress[best]) and best != 0 and progress[best] > progress[0] + margin_m else 0


class LookaheadAgent(LaneOverride):
    """The greedy tendency agent ``inner`` with its lane chosen by look-ahead in copies of ``env``
    (:meth:`bind` it to the env it drives before each run)."""

    name = "lookahead"
    stats_type = LookaheadStats

    def __init__(self, inner: TendencyAgent, *, every_s: float = 2.0, horizon_s: float = 12.0, hold_s: float = 4.0,
                 margin_m: float = 1.0):
        if every_s <= 0 or horizon_s <= 0 or not 0 < hold_s <= horizon_s:
            raise ValueError("lookahead: every_s, horizon_s > 0 and 0 < hold_s <= horizon_s")
        super().__init__(inner, every_s=every_s, hold_s=hold_s)
        self.horizon_s, self.margin_m = horizon_s, margin_m
        self.env = None

    def bind(self, env) -> LookaheadAgent:
        self.env = env
        return self

    def _decide(self, scene: Scene) -> None:
        m = scene.lane_map.n_lanes
        options: list[float | None] = [GREEDY] + [lane_tendency(j, m) for j in range(m)]
        progress = [self._rollout(option) for option in options]
        best = chosen_option(progress, self.margin_m)
        self.stats.scenes.append(scene)
        self.stats.progress_m.append(progress)
        if best:
            self.stats.gains_m.append(float(progress[best] - (progress[0] if np.isfinite(progress[0]) else 0.0)))
            self.hold(options[best], scene)
        else:
            self.release()

    def _rollout(self, option: float | None) -> float:
        """[m] how far the ego gets in ``horizon_s`` driving ``option`` (a tendency for ``hold_s``, then the rule)
        in copies of the env and the agent; -inf on a collision or off the road."""
        env, agent = self._copies()
        base = env.unwrapped
        start_t, start_s = float(base.scene.time), float(base.scene.ego[S])
        while True:
            scene = base.scene
            t = float(scene.time) - start_t
            if t >= self.horizon_s - 1e-9:
                break
            tendency = option if t < self.hold_s - 1e-9 else GREEDY
            decision = agent.act(scene, tendency=tendency)
            _, _, terminated, truncated, info = env.step(np.asarray(decision.control, dtype=np.float32))
            if info.get("collided") or info.get("off_road"):
                return -math.inf
            if terminated or truncated:
                break
        return float(base.scene.ego[S]) - start_s

    def _copies(self):
        """Deep copies of the env and the inner agent; the planner's solvers, layout and config are shared."""
        planner = self.inner.planner
        memo = {id(v): v for k, v in vars(planner).items() if k in ("_nominal", "_retry", "_relaxed", "layout",
                                                                      "config")}
        return copy.deepcopy(self.env, memo), copy.deepcopy(self.inner, memo)


# ---------------------------------------------------------------------- paired runs of the measurement scripts
def drive_paired(env, arms: dict[str, Agent], seeds: list[int], episodes: Iterable[int], log: pathlib.Path,
                 extra: Callable[[str, Agent, int], dict] | None = None) -> None:
    """Drive every arm (name -> agent) on each of ``episodes`` (indices into ``seeds``), one JSON line per arm and
    episode appended to ``log`` (``agent, episode, seed, mean_speed_mps, collided, off_road, wall_s`` and what
    ``extra(name, agent, episode)`` adds); pairs already in ``log`` are not driven again (resume, shards)."""
    done = {(r["agent"], r["episode"]) for r in map(json.loads, log.read_text().splitlines())} if log.exists() else set()
    for i in episodes:
        for name, agent in arms.items():
            if (name, i) in done:
                continue
            t0 = time.perf_counter()
            s = run_episode(env, agent, seeds[i], keep_traffic=False).summary()
            row = {"agent": name, "episode": i, "seed": seeds[i], "mean_speed_mps": s["mean_speed_mps"],
                   "collided": s["collided"], "off_road": s["off_road"], "wall_s": time.perf_counter() - t0}
            if extra is not None:
                row.update(extra(name, agent, i))
            with log.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)


def paired_summary(log: pathlib.Path, arm: str, baseline: str = "greedy") -> dict | None:
    """``arm`` against ``baseline`` over every episode ``log`` has both of: ``episodes``, each one's mean speed
    (``{baseline}_mps``, ``{arm}_mps``), ``{arm}_minus_{baseline}`` (paired, :func:`paired_difference`),
    ``collisions`` per arm, and ``rows`` (arm's rows, for its own totals); None without such an episode."""
    by = {(r["agent"], r["episode"]): r for r in map(json.loads, log.read_text().splitlines())}
    both = sorted(e for a, e in by if a == arm and (baseline, e) in by)
    if not both:
        return None
    base = np.array([by[baseline, e]["mean_speed_mps"] for e in both])
    ours = np.array([by[arm, e]["mean_speed_mps"] for e in both])
    return {"episodes": len(both), f"{baseline}_mps": float(base.mean()), f"{arm}_mps": float(ours.mean()),
            f"{arm}_minus_{baseline}": paired_difference(ours - base),
            "collisions": {a: sum(by[a, e]["collided"] for e in both) for a in (baseline, arm)},
            "rows": [by[arm, e] for e in both]}
