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
import math
from dataclasses import dataclass, field

import numpy as np

from tendency.agents.base import Decision
from tendency.agents.planner_agents import TendencyAgent
from tendency.perception.scene import S, Scene
from tendency.planning.weights import lane_tendency

GREEDY = None  # the option "the greedy rule" (the tendency source's value each step)


@dataclass
class LookaheadStats:
    """What the chooser did in an episode: decisions taken and how often an option beat the rule."""

    decisions: int = 0
    overrides: int = 0  # decisions where another lane beat the greedy rule by more than the margin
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


class LookaheadAgent:
    """The greedy tendency agent ``inner`` with its lane chosen by look-ahead in copies of ``env``
    (:meth:`bind` it to the env it drives before each run)."""

    name = "lookahead"

    def __init__(self, inner: TendencyAgent, *, every_s: float = 2.0, horizon_s: float = 12.0, hold_s: float = 4.0,
                 margin_m: float = 1.0):
        if every_s <= 0 or horizon_s <= 0 or not 0 < hold_s <= horizon_s:
            raise ValueError("lookahead: every_s, horizon_s > 0 and 0 < hold_s <= horizon_s")
        self.inner = inner
        self.every_s, self.horizon_s, self.hold_s, self.margin_m = every_s, horizon_s, hold_s, margin_m
        self.env = None
        self.stats = LookaheadStats()
        self._option: float | None = GREEDY
        self._option_until = -math.inf  # [s] scene time the option holds until
        self._next_decision = -math.inf

    def bind(self, env) -> LookaheadAgent:
        self.env = env
        return self

    def reset(self) -> None:
        self.inner.reset()
        self.stats = LookaheadStats()
        self._option, self._option_until, self._next_decision = GREEDY, -math.inf, -math.inf

    # ------------------------------------------------------------------ driving
    def act(self, scene: Scene) -> Decision:
        t = float(scene.time)
        if t >= self._next_decision - 1e-9:
            self._decide(scene)
            self._next_decision = t + self.every_s
        option = self._option if t < self._option_until - 1e-9 else GREEDY
        return self.inner.act(scene, tendency=option)

    def _decide(self, scene: Scene) -> None:
        m = scene.lane_map.n_lanes
        options: list[float | None] = [GREEDY] + [lane_tendency(j, m) for j in range(m)]
        progress = [self._rollout(option) for option in options]
        best = int(np.argmax(progress))
        self.stats.decisions += 1
        self.stats.scenes.append(scene)
        self.stats.progress_m.append(progress)
        if np.isfinite(progress[best]) and best != 0 and progress[best] > progress[0] + self.margin_m:
            self.stats.overrides += 1
            self.stats.gains_m.append(float(progress[best] - (progress[0] if np.isfinite(progress[0]) else 0.0)))
            self._option, self._option_until = options[best], float(scene.time) + self.hold_s
        else:
            self._option, self._option_until = GREEDY, -math.inf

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
