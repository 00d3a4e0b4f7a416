"""Tendency-weighted nonlinear MPC (paper Sec. V.B): :class:`TendencyPlanner` runs the failure ladder.

The parts: :mod:`~tendency.planning.nlp` builds and solves the CasADi/IPOPT problem (its docstring has the
formulation), :mod:`~tendency.planning.step` holds one step's data (the parameters and what the numpy checks
read), :mod:`~tendency.planning.hot_start` the initial guesses, :mod:`~tendency.planning.emergency` the last
rung, :mod:`~tendency.planning.results` what a step returns.

Lane changes keep the following rule. The NLP holds the following and stopping rows for the leader of the
ego's lane and of the target lane (the objective's heaviest). Before solving, a cheap check says whether the
target lane's rows can be met with moderate braking (:func:`~tendency.planning.checks.target_enterable`); if not, the lane
change is deferred and the step aims at the ego's own lane (the result's status says so). And every accepted
solution is checked against the leader of every other lane its terminal box overlaps
(:func:`~tendency.planning.checks.terminal_conflict`) and against the cars behind in every lane it moves into
(:func:`~tendency.planning.checks.follower_conflict`: they must be able to stop behind the ego without braking harder than
``follower_brake_decel``). A plan that leaves the ego's lane must keep its boxes clear of the predicted
follower of that lane too (:func:`~tendency.planning.checks.own_follower_clearance`), which the NLP leaves out: it brakes for
an ego that stays in front of it, not for one whose rear swings across its path.

Failure ladder (every rung is reported in :class:`PlanResult`):
    0 nominal   solve from the better of the two hot starts (shifted previous plan, interaction model)
    1 retry     solve from the other hot start; if a solution ended in a lane where it could not stop behind
                that lane's leader (:func:`~tendency.planning.checks.terminal_conflict`, checked on every accepted solution
                rather than inside the NLP), this rung and the next keep the ego's lane instead (the lane
                change is called off). Not run after the SQP's ``Infeasible_QP`` on the nominal rung (the
                linearised hard rows contradict each other; the other hot start meets the same rows)
    2 relaxed   following constraints softened with an L1-penalised slack; the circle constraints too, with a
                10x heavier penalty, and such a plan is accepted only if the exact boxes stay apart and, if
                it gives up some of the following distance, keeps the ego able to stop behind the leader at
                every step (``relaxed_min_stop_gap``; else the emergency plan, which brakes harder
                than any NLP plan may, answers). Not run when even braking at the rate limit cannot keep that
                gap (:func:`~tendency.planning.checks.braking_stop_gap`): its plan would be turned down after the solve
    3 emergency brake in lane toward the lane centre (no optimisation, cannot fail)

The NLP rungs of one step share a budget of ``planner.step_iterations`` solver iterations (the nominal rung leaves
``step_iterations_reserve`` of them to the later rungs; the SQP counts its QPs' daqp iterations too,
:class:`~tendency.planning.qp.SolveWork`), so a step's time is bounded by a count, not a clock. An SQP rung with
none left is still handed its hot start with no iteration: a point that meets every hard row and every check of a
plan answers (IPOPT's rung is skipped); else the emergency plan does.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from tendency.perception.scene import Scene
from tendency.perception.selection import ImpactSet, select_potential_impact
from tendency.planning import checks
from tendency.planning.config import STEP_BUDGET_SHARES, PlannerConfig
from tendency.planning.emergency import (EMERGENCY_SWITCH_GAIN_M, EMERGENCY_SWITCH_STEPS, emergency_plan,
                                         first_contact)
from tendency.planning.hot_start import hot_starts
from tendency.planning.latency import LatencyCompensator
from tendency.planning.tracks import TrackMemory
from tendency.planning.layout import Layout
from tendency.planning.nlp import Problem, SolveAttempt, build_problem, rank, solve
from tendency.planning.results import Objective, PlanResult, Rung
from tendency.planning.step import FAR_AWAY, StepData, two_circle_clearance
from tendency.prediction.idm import LaneTargets, rollout_lane_targets
from tendency.prediction.lane_choice import lane_progress

__all__ = ["EMERGENCY_SWITCH_GAIN_M", "EMERGENCY_SWITCH_STEPS", "FAR_AWAY", "Layout", "Objective", "PlanResult",
           "Rung", "StepData", "TendencyPlanner", "first_contact", "interaction_progress", "two_circle_clearance"]


# [m] how much farther out of its lane than it starts a plan may reach and still count as keeping it
LANE_TOLERANCE_M = 0.1


def curvature_feed_forward(delta_f: float, kappa: float, wheelbase: float) -> float:
    """The front-wheel angle [rad] that turns ``kappa`` [1/m] more than ``delta_f`` does: the kinematic bicycle's
    curvature is ``tan(delta_f) / wheelbase``, so the road's curvature adds ``wheelbase * kappa`` to the tangent.

    In the road's curvilinear frame a bicycle at heading ``h`` relative to the road, ``d`` from its reference line,
    turns relative to it at ``v tan(delta_f) / L - kappa v cos(h) / (1 - kappa d)``; with the feed-forward that is
    the straight road's ``v tan(delta_rel) / L`` up to ``kappa v (1 - cos(h) / (1 - kappa d))``, a second-order
    term (at a 250 m radius, 7 m off the line: under 0.002 rad/s at 15 m/s)."""
    return float(np.arctan(np.tan(delta_f) + wheelbase * kappa))


CURVE_LATERAL_ACCEL = 2.0  # [m/s^2] the lateral acceleration a bend may ask of the ego (a comfortable highway value)
CURVE_PREVIEW_STEP_M = 5.0  # [m] spacing of the curvature samples ahead


def curve_speed_cap(scene: Scene, cfg: PlannerConfig) -> np.ndarray | None:
    """(N_c,) speed limits [m/s] of the plan's inputs for the bends ahead, or None where they do not bind.

    At ``s`` ahead a bend of curvature kappa allows ``sqrt(CURVE_LATERAL_ACCEL / |kappa|)``; from here that is
    reachable braking at the rate limit, so the limit now is the smallest ``sqrt(v_bend^2 + 2 a (s - s0))`` over
    the road ahead. Input ``k`` is never asked below what the rate limit lets it reach from today's speed, so the
    bound never makes a plan infeasible by itself."""
    lanes = scene.lane_map
    s0, v0 = float(scene.ego[0]), max(float(scene.ego[3]), 0.0)
    a = cfg.accel_rate
    reach = max(cfg.max_speed, v0) ** 2 / (2.0 * a) + max(cfg.max_speed, v0) * cfg.horizon * cfg.dt
    ahead = np.arange(0.0, reach + CURVE_PREVIEW_STEP_M, CURVE_PREVIEW_STEP_M)
    kappa = np.abs(np.asarray(lanes.curvature_at(s0 + ahead), dtype=float))
    bend = np.sqrt(CURVE_LATERAL_ACCEL / np.maximum(kappa, 1e-9))
    allowed = float(np.min(np.sqrt(bend**2 + 2.0 * a * ahead)))
    if allowed >= cfg.max_speed:
        return None
    k = np.arange(cfg.control_horizon)
    return np.maximum(allowed, v0 - (k + 1) * a * cfg.dt)


def interaction_progress(config: PlannerConfig, scene: Scene, impact: ImpactSet, lookahead_s: float) -> np.ndarray:
    """(m,) distance [m] the interaction model (this planner's IDM, desired speed and braking limit) lets the
    ego cover in ``lookahead_s`` behind each lane's leader."""
    return lane_progress(scene, impact, lookahead_s=lookahead_s, dt=config.dt, desired_speed=config.desired_speed,
                         params=config.idm, vehicle_length=config.geometry.length, max_decel=config.accel_rate)


class TendencyPlanner:
    """The NMPC of DESIGN.md. Build once (``__init__``), then call :meth:`plan` every control step."""

    def __init__(self, config: PlannerConfig | None = None, n_lanes: int = 3):
        self.config = cfg = config or PlannerConfig()
        self.layout = Layout(cfg, n_lanes)
        shares = self._budget_shares_ms()
        self._nominal = build_problem(cfg, self.layout, relaxed=False, max_iter=cfg.max_iter,
                                      max_time_ms=shares[Rung.NOMINAL])
        self._retry = build_problem(cfg, self.layout, relaxed=False, max_iter=cfg.max_iter_retry,
                                    max_time_ms=shares[Rung.RETRY])
        # the relaxed rung on the same solver and layout: the SQP's (its soft rows an exact L1 penalty,
        # planning/sqp.py) or IPOPT's with slack variables
        self._relaxed = build_problem(cfg, self.layout, relaxed=True, max_iter=cfg.max_iter_relaxed,
                                      max_time_ms=shares[Rung.RELAXED])
        self.latency = LatencyCompensator(cfg.dt, cfg.geometry.wheelbase) if cfg.latency_compensation else None
        self.tracks = TrackMemory(cfg.track_hold_s, (cfg.geometry.length, cfg.geometry.width))
        self._speed_cap: np.ndarray | None = None  # this step's bend speed limits of the inputs (curve_speed_cap)
        self.reset()

    def _budget_shares_ms(self) -> dict[Rung, float | None]:
        """Each NLP rung's share of ``step_budget_ms`` [ms] (None: no budget)."""
        budget = self.config.step_budget_ms
        rungs = (Rung.NOMINAL, Rung.RETRY, Rung.RELAXED)
        return {rung: None if budget is None else share * budget for rung, share in zip(rungs, STEP_BUDGET_SHARES)}

    @property
    def compiled(self) -> bool:
        """Whether the solvers run on generated, compiled code (``codegen: jit`` and a working compiler)."""
        return all(prob.compiled for prob in (self._nominal, self._retry, self._relaxed))

    # ------------------------------------------------------------------ per step
    def reset(self) -> None:
        """Forget the previous plan and the commands sent (call at the start of an episode)."""
        self._forget_plan()
        self.tracks.reset()
        if self.latency is not None:
            self.latency.reset()

    def compensate(self, scene: Scene) -> Scene:
        """The scene to plan from: ``scene`` with the vehicles seen within ``track_hold_s`` that it is missing put
        back (:mod:`~tendency.planning.tracks`), rolled forward through the commands still in flight to the
        vehicle if it applies them late (:mod:`~tendency.planning.latency`); ``scene`` itself where neither
        changes anything."""
        scene = self.tracks.fill(scene)
        return scene if self.latency is None else self.latency.compensate(scene)

    def _forget_plan(self) -> None:
        """Drop the warm start and last step's speed command: the next step starts from the interaction model."""
        # the warm start is plain data on purpose: the training env's checkpoints save it (bit-exact resume)
        self._prev_z: np.ndarray | None = None
        self._prev_lam_g: np.ndarray | None = None
        self._prev_lam_x: np.ndarray | None = None
        # the last speed this planner commanded: until this step's result is built, last step's (the
        # emergency plan reads it)
        self._speed_command: float | None = None

    def lane_targets(self, scene: Scene, impact: ImpactSet) -> LaneTargets:
        """The interaction model (Algorithm 1) with this planner's horizon, desired speed and braking limit."""
        cfg = self.config
        return rollout_lane_targets(scene, impact, horizon=cfg.horizon, dt=cfg.dt, desired_speed=cfg.desired_speed,
                                    params=cfg.idm, vehicle_length=cfg.geometry.length, max_decel=cfg.accel_rate)

    def select(self, scene: Scene) -> ImpactSet:
        cfg = self.config
        return select_potential_impact(scene, vehicle_width=cfg.geometry.width,
                                       ahead_range=cfg.ahead_range, behind_range=cfg.behind_range)

    def step_data(self, scene: Scene, objective: Objective, impact: ImpactSet) -> StepData:
        """This step's data (relative to the ego's s): the NLP's parameters and what the checks read."""
        return StepData.build(self.config, self.layout, scene, objective, impact)

    def plan(self, scene: Scene, objective: Objective, impact: ImpactSet,
             lane_rollout: LaneTargets | None = None) -> PlanResult:
        """One control step. Never raises for numerical trouble: the ladder ends in an emergency plan.

        On a curved road (``scene.lane_map.curved``) the plan is made in the road's curvilinear frame, where the
        road is straight: the steering it plans is relative to the road's, and the command adds the road's
        curvature as a feed-forward (:func:`curvature_feed_forward`)."""
        if not scene.lane_map.curved:
            return self._plan(scene, objective, impact, lane_rollout)
        geo = self.config.geometry
        kappa = float(scene.lane_map.curvature_at(float(scene.ego[0])))
        applied = np.array(scene.ego_control, dtype=float)
        applied[1] = curvature_feed_forward(applied[1], -kappa, geo.wheelbase)  # the road's share taken out
        # The box's centre, which the scene reports, runs around a bend at a slip angle to the heading,
        # asin(kappa l / 2) in the steady turn; the planner's bicycle moves along its heading, so it is shown
        # the direction the centre moves in (else it holds the heading on the road's and drifts outward)
        ego = np.array(scene.ego, dtype=float)
        ego[2] += float(np.arcsin(np.clip(0.5 * kappa * geo.length, -1.0, 1.0)))
        self._speed_cap = curve_speed_cap(scene, self.config)
        try:
            result = self._plan(replace(scene, ego=ego, ego_control=applied), objective, impact, lane_rollout)
        finally:
            self._speed_cap = None
        control = result.control.copy()
        control[1] = curvature_feed_forward(control[1], kappa, geo.wheelbase)
        return replace(result, control=control)

    def _plan(self, scene: Scene, objective: Objective, impact: ImpactSet,
              lane_rollout: LaneTargets | None = None) -> PlanResult:
        """:meth:`plan` in road coordinates (a straight road's, or a curved road's curvilinear frame)."""
        cfg, L = self.config, self.layout
        t0 = time.perf_counter()
        clock = time.process_time if cfg.step_budget_clock == "cpu" else time.perf_counter
        budget_t0 = clock()
        failures: list[str] = []
        iterations = 0
        work_spent = 0.0  # of the step's iteration budget (planner.step_iterations), in nominal iterations
        step = None
        try:
            step = self.step_data(scene, objective, impact)
            deferred = None
            if not checks.target_enterable(step, cfg):
                deferred = step.target_lane
                step = step.with_objective(self._keep_lane(scene, step.objective), cfg)
            if cfg.stopping_rows == "every-step" and not checks.stopping_reachable(step, cfg):
                # the leader is (predicted to be) closer than braking at the rate limit can make safe: the
                # emergency plan brakes harder than any NLP plan may (the rule's premise), so it answers at once
                failures.append("nominal:stopping distance behind the leader unreachable (pre-check)")
                return self._emergency(scene, step.objective, t0, iterations, failures, step)
            guesses = hot_starts(cfg, L, step, lane_rollout, self._prev_z)
            order = rank(self._nominal, guesses, step.p)
            attempts: list[tuple[Rung, Problem, np.ndarray, bool]] = []
            if checks.following_reachable(step, cfg):
                attempts.append((Rung.NOMINAL, self._nominal, guesses[order[0]], True))
                if len(order) > 1:
                    attempts.append((Rung.RETRY, self._retry, guesses[order[1]], False))
            else:
                # Even braking at the rate limit from now on breaks the following distance: the hard problem is
                # infeasible, and IPOPT may take its whole iteration budget to say so. Go straight to rung 2.
                failures.append("nominal:following distance unreachable (pre-check)")
            attempts.append((Rung.RELAXED, self._relaxed, guesses[order[0]], False))
            keep_guesses: list[np.ndarray] | None = None
            shares = self._budget_shares_ms()
            skip_retry = False
            for rung, problem, z0, use_duals in attempts:
                if rung == Rung.RETRY and skip_retry:
                    continue
                gap = self._unreachable_stop_gap(step) if rung == Rung.RELAXED else None
                if gap is not None:
                    # no hard plan was found, so a relaxed one gives up following distance, and then it must keep
                    # the stopping gap, which even braking at the rate limit cannot: it would be turned down after
                    # the solve, so the emergency plan answers now
                    failures.append(f"relaxed:stopping gap behind the leader unreachable (pre-check, "
                                    f"{gap:.2f} m braking at the rate limit)")
                    break
                if rung != Rung.NOMINAL and shares[rung] is not None:
                    spent = (clock() - budget_t0) * 1e3
                    if spent + shares[rung] > cfg.step_budget_ms * sum(STEP_BUDGET_SHARES):
                        # the rung's share no longer fits: answer now rather than late
                        failures.append(f"{rung.name.lower()}:skipped, time budget ({spent:.1f} of "
                                        f"{cfg.step_budget_ms:g} ms spent)")
                        break
                cap = self._iteration_cap(rung, work_spent)
                if cap is not None and cap < 1:
                    if problem.kind != "sqp":
                        # the step's iterations are spent: the emergency plan answers now rather than late
                        failures.append(f"{rung.name.lower()}:skipped, iteration budget ({work_spent:.1f} of "
                                        f"{cfg.step_iterations} spent)")
                        break
                    cap = 0  # the SQP without an iteration: its hot start, if it meets every hard row and every check
                if keep_guesses is not None:  # an earlier solution ended where it could not stop: keep the lane
                    # from the best guess for the new objective (most often the shifted previous plan, itself a
                    # plan in the ego's lane): the rejected solve's start was ranked for another objective
                    z0 = keep_guesses[0]
                attempt = self._attempt(problem, z0, step, use_duals, cap)
                iterations += attempt.iterations
                work_spent += attempt.work
                if attempt.ok:
                    hard = not problem.relaxed  # only a hard solution's duals fit the next nominal solve
                    self._remember(attempt.z[: L.nx], attempt.lam_g if hard else None,
                                   attempt.lam_x[: L.nx] if hard else None)
                    if deferred is not None:
                        attempt = replace(attempt, status=f"{attempt.status} (lane change to {deferred} "
                                                          f"deferred: cannot keep the distance behind its leader)")
                    return self._result(step, attempt, rung, t0, iterations, failures)
                budget = ("" if cap != 0 else
                          f"iteration budget spent ({work_spent:.1f} of {cfg.step_iterations}), hot start: ")
                failures.append(f"{rung.name.lower()}:{budget}{attempt.status}")
                # the SQP found the linearised hard rows inconsistent (even its elastic QPs left them violated):
                # the retry's other hot start linearises the same inconsistent rows, so the relaxed rung answers
                # at once (docs/design.md)
                skip_retry = rung == Rung.NOMINAL and problem.kind == "sqp" and attempt.status == "Infeasible_QP"
                if keep_guesses is None and attempt.lane_conflict is not None:
                    step = step.with_objective(self._keep_lane(scene, step.objective), cfg)
                    keep_guesses = hot_starts(cfg, L, step, lane_rollout, self._prev_z)
                    keep_guesses = [keep_guesses[k] for k in rank(self._nominal, keep_guesses, step.p)]
        except Exception as exc:  # noqa: BLE001 - any numerical failure must end in the emergency plan
            failures.append(f"exception:{type(exc).__name__}: {exc}")
        return self._emergency(scene, step.objective if step is not None else objective, t0, iterations,
                               failures, step)

    # ------------------------------------------------------------------ helpers
    def _iteration_cap(self, rung: Rung, spent: float) -> float | None:
        """The work ``rung`` may do once ``spent`` of the step's budget is gone (``planner.step_iterations``, in
        nominal iterations: :data:`~tendency.planning.sqp.ITERATION_WORK`, :class:`~tendency.planning.qp.SolveWork`; the
        nominal rung leaves ``step_iterations_reserve`` to the rungs after it); None without a budget."""
        cfg = self.config
        if cfg.step_iterations is None:
            return None
        return cfg.step_iterations - spent - (cfg.step_iterations_reserve if rung == Rung.NOMINAL else 0)

    def _attempt(self, problem: Problem, z0: np.ndarray, step: StepData, use_duals: bool,
                 max_work: float | None = None) -> SolveAttempt:
        """One rung's solve (at most ``max_work`` of the step's budget, if given), and the checks of its solution
        that the NLP does not contain."""
        cfg, L = self.config, problem.layout
        duals = None
        if use_duals and cfg.hot_start and self._prev_lam_g is not None and not problem.relaxed:
            duals = (self._prev_lam_g, self._prev_lam_x)
        attempt = solve(problem, L, z0, step.p, duals, speed_cap=self._speed_cap, max_work=max_work)
        if not attempt.ok:
            return attempt
        states, controls = L.unpack(attempt.z, step.x0)
        controls = L.held(controls)
        speeds = controls[:, 0]
        if cfg.relaxed_min_stop_gap is not None and attempt.follow_slack > 1e-4:
            # following distance given up: accept only if the ego can still stop behind the leader at every step
            gap = checks.stop_gap(step, states, speeds, cfg)
            if gap < cfg.relaxed_min_stop_gap:
                return attempt.rejected(f"stopping gap {gap:.2f} m behind the leader below the minimum")
        if attempt.circle_slack > 1e-4:
            # circles were given up somewhere: accept only if the exact boxes keep their distance
            clearance = checks.box_clearance(step, states, cfg)
            if clearance < cfg.relaxed_min_clearance:
                return attempt.rejected(f"box clearance {clearance:.2f} m below the minimum")
        conflict = checks.terminal_conflict(step, states, float(speeds[-1]), cfg)
        if conflict is not None:
            return attempt.rejected(f"ends in lane {conflict} unable to stop behind its leader", conflict)
        if step.waiting_lifted and not checks.crosses_lane_line(step, states, cfg):
            # past the waiting line of a lane that ends only to leave it: a plan that stays waits at the line
            return attempt.rejected("passes the lane end's waiting line without leaving the lane", step.ego_lane)
        conflict = None if cfg.follower_brake_decel is None else checks.follower_conflict(step, states, speeds, cfg)
        if conflict is not None:
            return attempt.rejected(f"enters lane {conflict} too close ahead of its follower", conflict)
        if checks.lane_excursion(step, states[1:], cfg) > max(checks.lane_excursion(step, step.x0[None, :], cfg), 0.0) + LANE_TOLERANCE_M:
            # the plan leaves the ego's lane: the follower there no longer brakes for the ego
            clearance = checks.own_follower_clearance(step, states, cfg)
            if clearance < cfg.relaxed_min_clearance:
                return attempt.rejected(f"leaves its lane across its follower's path ({clearance:.2f} m)",
                                        step.ego_lane)
        return replace(attempt, states=states, controls=controls)

    def _unreachable_stop_gap(self, step: StepData) -> float | None:
        """The stopping gap [m] braking at the rate limit keeps (:func:`~tendency.planning.checks.braking_stop_gap`) when it is
        below ``relaxed_min_stop_gap``, so no relaxed plan could pass the stopping-gap check; else None. Asked
        only once the hard rungs found no plan (or the following distance is out of reach), so a relaxed plan
        would give up following distance and be held to that gap."""
        cfg = self.config
        if cfg.relaxed_min_stop_gap is None:
            return None
        gap = checks.braking_stop_gap(step, cfg)
        return gap if gap < cfg.relaxed_min_stop_gap else None

    @staticmethod
    def _keep_lane(scene: Scene, objective: Objective) -> Objective:
        """The same targets, all terminal weight on the ego's current lane."""
        weights = np.zeros_like(objective.weights)
        weights[scene.ego_lane] = 1.0
        return Objective(objective.targets, weights)

    def _remember(self, z: np.ndarray, lam_g: np.ndarray | None, lam_x: np.ndarray | None) -> None:
        self._prev_z = z.copy()
        self._prev_lam_g = lam_g
        self._prev_lam_x = lam_x

    def _result(self, step: StepData, attempt: SolveAttempt, rung: Rung, t0: float, iterations: int,
                failures: list[str]) -> PlanResult:
        held = attempt.controls  # the plan's inputs, the last one held (set by _attempt's checks)
        states = attempt.states.copy()
        states[:, 0] += step.s0
        objective = step.objective
        self._speed_command = float(held[0, 0])
        if self.latency is not None:
            self.latency.sent(held[0])
        return PlanResult(control=held[0].copy(), states=states, controls=held, rung=rung, status=attempt.status,
                          solve_ms=(time.perf_counter() - t0) * 1e3, iterations=iterations, cost=attempt.cost,
                          lane_weights=objective.weights, targets=objective.targets, failures=tuple(failures))

    def _emergency(self, scene: Scene, objective: Objective, t0: float, iterations: int, failures: list[str],
                   step: StepData | None = None) -> PlanResult:
        """The last rung (:func:`~tendency.planning.emergency.emergency_plan`); ``step``: this step's data, for
        the candidates' clearances (``None``: brake)."""
        controls, states, choice = emergency_plan(self.config, scene, step, self._speed_command)
        self._forget_plan()  # the next step starts from the interaction model again
        self._speed_command = float(controls[0, 0])
        if self.latency is not None:
            self.latency.sent(controls[0])
        return PlanResult(control=controls[0].copy(), states=states, controls=controls, rung=Rung.EMERGENCY,
                          status=f"emergency ({choice})",
                          solve_ms=(time.perf_counter() - t0) * 1e3, iterations=iterations,
                          cost=float("nan"), lane_weights=objective.weights, targets=objective.targets,
                          failures=tuple(failures))
