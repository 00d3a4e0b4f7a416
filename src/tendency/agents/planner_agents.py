"""The two planner-based agents: the paper's MPC baseline and the tendency-steered NMPC."""
from __future__ import annotations

import math

import numpy as np

from tendency.agents.base import Decision, TendencySource
from tendency.agents.route import Route, behind_lane_traffic
from tendency.perception.scene import S, SPEED, Scene
from tendency.perception.selection import ImpactSet
from tendency.planning.config import PlannerConfig
from tendency.planning.nmpc import Objective, TendencyPlanner, interaction_progress
from tendency.planning.weights import (GREEDY_MARGIN_M, committed_lane, lane_tendency, most_open_tendency,
                                       tendency_lane_weights)
from tendency.prediction.idm import LaneTargets


def free_road_progress(speed: float, cfg: PlannerConfig) -> float:
    """[m] covered over the horizon accelerating at the rate limit up to the desired speed, then holding it."""
    v, progress = max(speed, 0.0), 0.0
    for _ in range(cfg.horizon):
        v = min(v + cfg.accel_rate * cfg.dt, cfg.desired_speed)
        progress += v * cfg.dt
    return progress


def lane_goals(scene: Scene, lane_targets: LaneTargets, cfg: PlannerConfig) -> np.ndarray:
    """(m, 3) terminal targets ``[s, d, heading]`` per lane, by ``cfg.lane_goal``.

    ``"interaction"``: the IDM roll-out's terminal pose (paper Algorithm 1). ``"reach"``: as far along the lane
    as the free road allows and the following constraint behind the leader's predicted position permits
    (``d_s`` plus a car length), never short of the IDM roll-out -- the same aim as the MPC baseline's, so
    the two differ in lane choice only, not in how closely they follow (docs/design.md, "Lane goals").
    """
    targets = lane_targets.target.copy()
    if cfg.lane_goal == "reach" and lane_targets.leader_s is not None:
        free = scene.ego[S] + free_road_progress(scene.ego[SPEED], cfg)
        behind_leader = lane_targets.leader_s - (cfg.safety_distance + cfg.geometry.length)
        targets[:, 0] = np.maximum(targets[:, 0], np.minimum(free, behind_leader))
    return targets


def usable_tendency(value) -> float:
    """``value`` clipped to [-1, 1]; a non-finite one (a learned source could emit a NaN) becomes 0, "keep the
    middle", rather than reach the planner."""
    value = float(value)
    return float(np.clip(value, -1.0, 1.0)) if math.isfinite(value) else 0.0


class TendencyAgent:
    """The proposed policy: interaction model -> tendency -> lane weights -> NMPC.

    With ``weights.lane_commitment > 0`` the tendency's lane coordinate moves a *committed* lane with
    hysteresis, a new commitment is held for ``weights.lane_commitment_hold_s``, and the terminal weights are
    those of that lane (see :func:`committed_lane`); with 0 they are the paper's continuous Gaussian weights
    of the tendency itself. A :class:`~tendency.agents.route.Route` (a goal lane by a deadline) keeps the
    committed lane, or the weights, inside its lane band and sets the lane targets on its schedule.
    """

    name = "tendency"

    def __init__(self, tendency: TendencySource | str = 0.0, config: PlannerConfig | None = None,
                 planner: TendencyPlanner | None = None, n_lanes: int = 3, route: Route | None = None):
        """:param tendency: a constant in [-1, 1], ``"greedy"`` (:class:`GreedyTendency`) or a callable
            ``(scene, impact, lane_targets) -> float`` evaluated each step
        :param config: the planner's settings (default ``PlannerConfig()``)
        :param planner: a planner to share instead of building one from ``config``
        :param n_lanes: the road's lane count
        :param route: a goal lane to be in by a deadline (a planning problem's goal region), or None
        """
        if isinstance(tendency, str):
            if tendency != "greedy":
                from tendency.errors import ConfigError

                raise ConfigError(f"tendency: must be a number in [-1, 1], 'greedy' or a callable, got {tendency!r}")
            tendency = GreedyTendency()
        self.planner = planner or TendencyPlanner(config, n_lanes)
        self.tendency_source = tendency
        self.route = route
        # A source that reads the interaction model (the greedy rule; the online learner's reward) declares
        # ``planner = None`` and gets this agent's planner, so it sees the same IDM settings as the targets.
        if getattr(tendency, "planner", False) is None:
            tendency.planner = self.planner

        self._committed: int | None = None
        self._committed_at = -float("inf")  # [s] scene time the committed lane last changed

    def reset(self) -> None:
        self.planner.reset()
        self._committed, self._committed_at = None, -float("inf")
        if hasattr(self.tendency_source, "reset"):
            self.tendency_source.reset()

    def commitment_state(self) -> tuple[int | None, float]:
        """The committed lane and when it last changed (part of an episode's state, e.g. for resume)."""
        return self._committed, self._committed_at

    def restore_commitment(self, state: tuple[int | None, float]) -> None:
        self._committed, self._committed_at = state

    def lane_weights(self, tendency: float, scene: Scene) -> np.ndarray:
        """Terminal weights per lane for ``tendency`` (committed lane with hysteresis, or continuous)."""
        w_cfg, m = self.planner.config.weights, scene.lane_map.n_lanes
        band = None if self.route is None else self.route.lane_band(float(scene.time), m)
        band = with_open_lanes(band, scene)
        if w_cfg.lane_commitment <= 0:
            weights = tendency_lane_weights(tendency, m, w_cfg.tendency_sigma)
            if band is not None:
                weights = _inside_band(weights, band)
            return weights
        current = scene.ego_lane if self._committed is None else self._committed
        if scene.time - self._committed_at >= w_cfg.lane_commitment_hold_s - 1e-9:
            self._committed = committed_lane(tendency, m, current, w_cfg.lane_commitment)
            if self._committed != current:
                self._committed_at = float(scene.time)
        else:
            self._committed = current
        if band is not None and not band[0] <= self._committed <= band[1]:
            # the route's deadline overrides the tendency (and the hold): the goal lane must stay reachable
            self._committed = int(np.clip(self._committed, *band))
            self._committed_at = float(scene.time)
        return tendency_lane_weights(lane_tendency(self._committed, m), m, w_cfg.tendency_sigma)

    def tendency_for(self, scene: Scene, impact, lane_targets) -> float:
        """The tendency source's value for this step, made usable (:func:`usable_tendency`)."""
        src = self.tendency_source
        return usable_tendency(src(scene, impact, lane_targets) if callable(src) else src)

    def act(self, scene: Scene, tendency: float | None = None, *, impact: ImpactSet | None = None) -> Decision:
        """One step. ``tendency``: drive with this tendency (made usable, :func:`usable_tendency`) instead of the
        tendency source's for this step (the learner's env commands it). ``impact``: ``planner.select(scene)``
        if the caller already has it."""
        planner = self.planner
        compensated = planner.compensate(scene)
        if compensated is not scene:  # an actuator delay: plan from where the commands in flight lead
            scene, impact = compensated, None
        if impact is None:
            impact = planner.select(scene)
        cfg = planner.config
        lane_targets = planner.lane_targets(scene, impact)
        if tendency is None:
            tendency = self.tendency_for(scene, impact, lane_targets)
        else:
            tendency = usable_tendency(tendency)
        weights = self.lane_weights(tendency, scene)
        targets = lane_goals(scene, lane_targets, cfg)
        if self.route is not None:
            targets = self.route.apply_targets(scene, targets, cfg.horizon * cfg.dt, gap_m=cfg.safety_distance,
                                               ego_length=cfg.geometry.length)
        targets = out_of_a_lane_that_ends(scene, targets, cfg)
        plan = planner.plan(scene, Objective(targets, weights), impact, lane_targets)
        return Decision(plan.control, plan, tendency)


# A lane that ends within this much driving (at the ego's speed) or this far ahead is no longer a lane to choose:
# an acceleration lane is left as soon as a gap allows (overtaking on it is what it is not for), and a dropping
# lane well before its end, where the traffic in it still moves and gaps can still be matched.
LANE_END_LOOKAHEAD_S = 20.0  # [s]
LANE_END_LOOKAHEAD_M = 300.0  # [m]


def with_open_lanes(band: tuple[int, int] | None, scene: Scene) -> tuple[int, int] | None:
    """``band`` (lowest, highest lane; None: any) narrowed to the lanes that are there for the next
    ``max(LANE_END_LOOKAHEAD_M, LANE_END_LOOKAHEAD_S * speed)`` metres: a lane that ends ahead is not a lane
    to choose, whatever the tendency says, and the ego in it is led out of it. Where the two bands do not meet,
    the open lanes win (the road ends; a route's goal lane must then be reached from them)."""
    lanes = scene.lane_map
    if not lanes.has_extents:
        return band
    s = float(scene.ego[S])
    lookahead = max(LANE_END_LOOKAHEAD_M, LANE_END_LOOKAHEAD_S * max(float(scene.ego[SPEED]), 0.0))
    lo, hi = lanes.open_band(s, s + lookahead)
    if band is None:
        return lo, hi
    lo2, hi2 = max(lo, band[0]), min(hi, band[1])
    return (lo2, hi2) if lo2 <= hi2 else (lo, hi)


ENTRY_GAP_MARGIN_M = 1.0  # [m] kept beyond the gap the planner needs to enter a lane behind a car


def entry_gap(speed: float, cfg: PlannerConfig) -> float:
    """[m] bumper gap behind a car at ``speed`` that the planner lets the ego enter its lane at the same speed:
    the following distance, plus what its every-step stopping rows add (the ego's emergency stop must end the
    following distance behind the car's hard brake: ``v^2 / (2 a_emergency) - v^2 / (2 a_lead)``), plus a margin."""
    v2 = max(speed, 0.0) ** 2
    stopping = max(v2 / (2.0 * cfg.emergency_decel) - v2 / (2.0 * cfg.lead_brake_decel), 0.0)
    return cfg.safety_distance + (stopping if cfg.stopping_rows == "every-step" else 0.0) + ENTRY_GAP_MARGIN_M


def out_of_a_lane_that_ends(scene: Scene, targets: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """``targets`` (m, 3), where the ego is in a lane that ends ahead (outside :func:`with_open_lanes`' band), no
    further along the road than one following distance behind the car beside or just ahead in the nearest open
    lane (:func:`~tendency.agents.route.behind_lane_traffic`): the ego drops back into the gap behind it instead
    of riding alongside, waiting for a gap that a car at its own speed never opens. Unchanged elsewhere."""
    band = with_open_lanes(None, scene)
    if band is None or band[0] <= scene.ego_lane <= band[1]:
        return targets
    lane = int(np.clip(scene.ego_lane, *band))
    cap = behind_lane_traffic(scene, lane, cfg.horizon * cfg.dt, entry_gap(float(scene.ego[SPEED]), cfg),
                              cfg.geometry.length)
    if cap is None:
        return targets
    targets = np.array(targets, dtype=float)
    targets[:, 0] = np.minimum(targets[:, 0], cap)
    return targets


def _inside_band(weights: np.ndarray, band: tuple[int, int]) -> np.ndarray:
    """``weights`` with the lanes outside ``band`` (lowest, highest) set to 0 and the rest renormalised; all on
    the band's nearest lane to the weights' mean where none is left inside."""
    lo, hi = band
    inside = np.zeros_like(weights)
    inside[lo:hi + 1] = weights[lo:hi + 1]
    total = float(inside.sum())
    if total > 1e-12:
        return inside / total
    inside[int(np.clip(round(float(np.dot(np.arange(weights.size), weights))), lo, hi))] = 1.0
    return inside


MPC_LANES = ("middle", "start")  # MpcAgent's lane: the road's middle lane, or the lane the ego starts in


class MpcAgent:
    """The paper's MPC baseline: same NMPC and constraints, objective "maximise forward speed along the
    middle lane" -- a terminal target in the middle lane as far ahead as the desired speed allows, no
    interaction model, no tendency.

    ``lane="start"`` keeps the lane the ego is in at the episode's first step instead (a replay of recorded
    traffic, where the ego starts in the lane of the driver it replaces, not in the middle of the road); a lane
    index drives in that lane (the goal lane of an interactive benchmark scenario). ``terminal_s`` replaces the
    terminal target's ``s`` (an interactive scenario's reference motion to its goal region).
    """

    name = "mpc"

    def __init__(self, config: PlannerConfig | None = None, planner: TendencyPlanner | None = None,
                 n_lanes: int = 3, lane: str | int = "middle", terminal_s=None):
        if lane not in MPC_LANES and not (isinstance(lane, int) and lane >= 0):
            raise ValueError(f"lane {lane!r}; allowed: {', '.join(MPC_LANES)} or a lane index")
        self.planner = planner or TendencyPlanner(config, n_lanes)
        self.lane = lane
        # terminal_s(scene, horizon_s) -> [m]: where the plan should end along the road (a goal region's
        # reference motion); None: as far as the desired speed allows. Its optional attribute ``d`` [m] moves the
        # target lane's terminal target off the lane centre (a goal region that is not centred on its lane).
        # Applied as a route whose goal lane (a given lane) is mandatory from the start: the same schedule, slot
        # behind the goal lane's traffic and lateral offset as a tendency agent's in its route's last band.
        goal_lane = lane if isinstance(lane, int) else None
        self.route = (Route(goal_lane=goal_lane, terminal_s=terminal_s)
                      if terminal_s is not None or goal_lane is not None else None)
        self._start_lane: int | None = None

    def reset(self) -> None:
        self.planner.reset()
        self._start_lane = None

    def act(self, scene: Scene) -> Decision:
        planner, cfg = self.planner, self.planner.config
        scene = planner.compensate(scene)  # an actuator delay: plan from where the commands in flight lead
        impact = planner.select(scene)
        m = scene.lane_map.n_lanes
        if self._start_lane is None:
            self._start_lane = scene.ego_lane
        if isinstance(self.lane, int):  # a given lane (an interactive scenario's goal lane)
            target_lane = min(self.lane, m - 1)
        else:
            target_lane = (m - 1) // 2 if self.lane == "middle" else self._start_lane
        open_lanes = with_open_lanes(None, scene)
        if open_lanes is not None:  # never a lane that ends ahead (an on-ramp, a lane drop)
            target_lane = int(np.clip(target_lane, *open_lanes))
        targets = np.zeros((m, 3))
        targets[:, 0] = scene.ego[S] + free_road_progress(scene.ego[SPEED], cfg)
        targets[:, 1] = scene.lane_map.centres
        if self.route is not None:
            targets = self.route.apply_targets(scene, targets, cfg.horizon * cfg.dt, gap_m=cfg.safety_distance,
                                               ego_length=cfg.geometry.length)
        targets = out_of_a_lane_that_ends(scene, targets, cfg)
        weights = np.zeros(m)
        weights[target_lane] = 1.0
        plan = planner.plan(scene, Objective(targets, weights), impact, None)
        return Decision(plan.control, plan, float("nan"))


class GreedyTendency:
    """A rule-based tendency: drive toward the lane the interaction model calls most open.

    Each step the IDM roll-out of every lane over ``lookahead_s`` (8 s, longer than the planner's 3 s so the
    leaders' speeds count, not only their gaps) says how far the ego would get; a neighbour lane is taken when
    it promises ``margin_m`` more than the ego's own (:func:`tendency.prediction.lane_choice.most_open_lane`,
    the same rule the learner's ``r_dt`` rewards). Stateless, so it needs no reset. It is the reference the
    learned tendency should at least match.
    """

    def __init__(self, lookahead_s: float = 8.0, margin_m: float = GREEDY_MARGIN_M,
                 planner: TendencyPlanner | None = None):
        self.lookahead_s, self.margin_m = lookahead_s, margin_m
        self.planner = planner  # set by TendencyAgent when left out: the IDM settings are the planner's

    def __call__(self, scene: Scene, impact, lane_targets) -> float:
        progress = interaction_progress(self.planner.config, scene, impact, self.lookahead_s)
        return most_open_tendency(progress, scene.ego_lane, self.margin_m)
