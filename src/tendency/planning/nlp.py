"""The NMPC's nonlinear program: built once with CasADi (SX -> IPOPT with MUMPS, or the Gauss-Newton SQP of
:mod:`tendency.planning.sqp` with ``planner.solver: sqp``), solved with parameters.

Problem (multiple shooting, s measured from the ego so numbers stay small):

    min  sum_j w_j ||zeta_N - tau_j||^2_Q  +  R sum_i sum_p (1 / dist_ip^2)^2
         + R_u sum_k ||u_k||^2 + R_du sum_k ||u_k - u_{k-1}||^2 + heading damping
    s.t. zeta_{k+1} = f(zeta_k, u_k)                        kinematic bicycle, Euler
         |u_k - u_{k-1}| <= (accel_rate, steer_rate) * dt    control-increment limits (rates)
         ||c_e^a(i) - c_p^b(i)||^2 >= (2R + margin)^2          two circles each, every selected vehicle, every step
         s_i <= s_lead,i - gap                                safety following in the ego's lane
         s_N + v_N^2 / (2 a) <= s_lead,N + v_lead^2 / (2 a_lead) - gap   can still stop behind the lead
         s_i + v_i^2 / (2 a_e) <= s_lead,i + v_lead^2 / (2 a_lead) - gap  every step (stopping_rows: every-step)
         s_i <= s_tlead,i - gap,  s_N + v_N^2 / (2 a) <= stop_t          the same (every-step rows included)
                                                                          behind the nearest leader of the lanes
                                                                          a lane change enters, up to the target
                                                                          lane (the objective's heaviest)
         box inside the road edges

Inputs after ``N_c`` are held. The tendency only changes the weights ``w_j`` (parameters), so one
built problem serves every tendency and the MPC baseline alike. The relaxed variant (failure-ladder rung 2)
softens the following rows with an L1-penalised slack and the circle rows with a 10x heavier one (IPOPT: slack
variables; the SQP: the same L1 penalty on the rows' violation, planning/sqp.py).

``planner.codegen: jit`` evaluates the problem's functions from generated, compiled C
(:mod:`tendency.planning.codegen`) instead of CasADi's virtual machine.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from tendency.planning.codegen import compiled_functions, compiled_solver
from tendency.planning.config import PlannerConfig
from tendency.planning.layout import Layout
from tendency.planning.model import bicycle_step_casadi
from tendency.planning.qp import SoftRows
from tendency.planning.sqp import SQP_SUCCESS, GaussNewtonSqp, sqp_functions

SUCCESS = SQP_SUCCESS  # IPOPT's two statuses of a solution, and the SQP's feasible point at its iteration cap


@dataclass(frozen=True)
class Problem:
    """One built NLP: its solver (IPOPT, or the Gauss-Newton SQP), merit function (cost and constraint values),
    bounds."""

    solver: ca.Function | GaussNewtonSqp
    merit: ca.Function | Callable  # (z, p) -> (cost, g), uncompiled: ranks hot starts
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    relaxed: bool
    n_slack: int  # slack variables after the layout's ``nx`` (relaxed problem only)
    compiled: bool  # whether the solver evaluates generated, compiled code
    layout: Layout  # where states and inputs sit in this problem's decision vector
    kind: str = "ipopt"  # "ipopt" or "sqp" (planning/sqp.py)


@dataclass(frozen=True)
class SolveAttempt:
    """What one IPOPT solve returned, and whether it counts as a solution."""

    ok: bool  # success status, every number finite, constraint violation below 1e-3
    z: np.ndarray  # decision vector (with slack for the relaxed problem)
    status: str  # IPOPT's return status (relaxed: plus the slack used)
    iterations: int
    cost: float
    lam_g: np.ndarray  # multipliers of the constraints ...
    lam_x: np.ndarray  # ... and of the bounds (warm start of the next solve)
    work: float = 0.0  # of the step's iteration budget, in nominal iterations (the SQP's; IPOPT's: its iterations)
    circle_slack: float = 0.0  # [m^2] summed slack of the circle rows (relaxed problem)
    follow_slack: float = 0.0  # [m] summed slack of the following (and stopping) rows (relaxed problem)
    lane_conflict: int | None = None  # rejected: ends in this lane unable to stop behind its leader
    states: np.ndarray | None = None  # (N_p + 1, 3) the plan's states, relative s (set by the planner's checks)
    controls: np.ndarray | None = None  # (N_p, 2) the plan's inputs, the last one held (set with ``states``)

    def rejected(self, reason: str, lane_conflict: int | None = None) -> SolveAttempt:
        """This attempt turned down after the solve (by a check of the solution)."""
        return replace(self, ok=False, status=f"{self.status}: {reason}", lane_conflict=lane_conflict)


def build_problem(cfg: PlannerConfig, L: Layout, relaxed: bool, max_iter: int,
                  max_time_ms: float | None = None) -> Problem:
    """Build the NLP (``relaxed``: rung 2's softened variant) and its IPOPT solver, which stops after
    ``max_iter`` iterations or, if given, once ``max_time_ms`` are spent on ``cfg.step_budget_clock``."""
    geo, w = cfg.geometry, cfg.weights
    N, Nc, m, K = L.N, L.Nc, L.m, L.K
    z = ca.SX.sym("z", L.nx)
    p = ca.SX.sym("p", L.np)
    P = {name: p[sl] for name, sl in L.p_slices.items()}
    if L.single:
        U = ca.reshape(z, 2, Nc)
        cols = [P["x0"]]
        for k in range(N):
            cols.append(bicycle_step_casadi(cols[-1], U[:, min(k, Nc - 1)], cfg.dt, geo.wheelbase))
        X = ca.horzcat(*cols)
        if cfg.solver == "sqp":
            # the SQP condenses: rows and residuals are built on free state symbols, their Jacobians taken with
            # respect to states and inputs separately and chained with the roll-out's sensitivity (planning/sqp.py)
            X_of_z, X = X, ca.SX.sym("X", 3, N + 1)
    else:
        X = ca.reshape(z[: 3 * (N + 1)], 3, N + 1)  # column k = state k
        U = ca.reshape(z[3 * (N + 1):], 2, Nc)
    # relaxed problem: slack on the following rows (N + 1) and on each (vehicle, step) collision block (K * N).
    # IPOPT gets them as variables; the SQP as an L1 penalty on the rows' violation (planning/sqp.py, SoftRows)
    n_slack = (N + 1 + K * N) if relaxed else 0
    slack = ca.SX.sym("slack", n_slack) if relaxed and cfg.solver != "sqp" else None
    obst = ca.reshape(P["obst"], 3, K * N)  # column (p * N + i) = obstacle p at step i + 1
    targets = ca.reshape(P["targets"], 3, m)
    u_prev = P["u_prev"]

    def u_at(k: int) -> ca.SX:
        return U[:, min(k, Nc - 1)]

    g, lbg, ubg = [], [], []
    row_slack: list[int] = []  # per row: the relaxed problem's slack index that softens it, -1 for a hard row

    def add(expr, lo, hi, soft: int | None = None):
        """Rows ``lo <= expr <= hi``; ``soft``: the relaxed problem's slack index that softens them (one finite
        bound: a lower-bounded row gets ``+ slack``, an upper-bounded one ``- slack``)."""
        if soft is not None and slack is not None:
            expr = expr + slack[soft] if hi == ca.inf else expr - slack[soft]
        g.append(expr)
        n = expr.shape[0]
        lbg.extend([lo] * n if np.isscalar(lo) else list(lo))
        ubg.extend([hi] * n if np.isscalar(hi) else list(hi))
        row_slack.extend([soft if relaxed and soft is not None else -1] * n)

    if L.single:  # states are expressions: their heading bound becomes a constraint
        add(X[2, 1:].T, -cfg.max_heading, cfg.max_heading)
    else:  # dynamics (multiple shooting)
        add(X[:, 0] - P["x0"], 0.0, 0.0)
        for k in range(N):
            add(X[:, k + 1] - bicycle_step_casadi(X[:, k], u_at(k), cfg.dt, geo.wheelbase), 0.0, 0.0)
    # control-increment limits
    du_max = np.array([cfg.accel_rate * cfg.dt, cfg.steer_rate * cfg.dt])
    for k in range(Nc):
        prev = u_prev if k == 0 else U[:, k - 1]
        add(U[:, k] - prev, -du_max, du_max)

    # collision: two circles per vehicle, every pair, every step. The margin is anisotropic: the along-road
    # distance of a circle pair counts `along` times, so pairs must be 2R + collision_margin apart sideways
    # (cars in adjacent 3.5 m lanes leave the circles only 0.3 m) but 2R + collision_margin_along along the
    # road (a lane change must not end a few centimetres from the bumper of the car it slots in beside).
    r_min = 2.0 * geo.circle_radius + cfg.collision_margin
    r_min2 = r_min**2
    off = geo.circle_offset
    # each obstacle's own circles (step.obstacle_circles): offset, along-road factor and a scale that are the
    # constants above for a vehicle of the ego's size and stretch the circles into ellipses for long ones
    circles = ca.reshape(P["obst_circles"], 3, K)
    cost_obstacle = 0
    # the cost as residuals, J = ||r||^2 term by term (the Gauss-Newton SQP's form; IPOPT gets J as written)
    residuals = []
    for i in range(1, N + 1):
        s, d, h = X[0, i], X[1, i], X[2, i]
        ego_c = [(s + sgn * off * ca.cos(h), d + sgn * off * ca.sin(h)) for sgn in (1, -1)]
        for q in range(K):
            o = obst[:, q * N + i - 1]
            off_q, along_q, scale_q = circles[0, q], circles[1, q], circles[2, q]
            obs_c = [(o[0] + sgn * off_q * ca.cos(o[2]), o[1] + sgn * off_q * ca.sin(o[2])) for sgn in (1, -1)]
            pairs = ca.vertcat(*[scale_q * ((along_q * (es - os_)) ** 2 + (ed - od) ** 2)
                                 for es, ed in ego_c for os_, od in obs_c])
            add(pairs, r_min2, ca.inf, soft=N + 1 + q * N + i - 1)
            centre2 = (s - o[0]) ** 2 + (d - o[1]) ** 2
            cost_obstacle += (1.0 / (centre2 + 1.0)) ** 2
            residuals.append(np.sqrt(w.obstacle) / (centre2 + 1.0))

    # safety following behind a leader, and the terminal stopping condition; the relaxed problem shares one
    # slack per step (and one for the stop) among every leader's rows
    follow_gap = cfg.safety_distance + geo.length
    v_N = U[0, Nc - 1]

    def add_following(lead_s: ca.SX, stop_limit: ca.SX) -> None:
        for i in range(1, N + 1):
            expr = X[0, i] - (lead_s[i - 1] - follow_gap)
            add(expr, -ca.inf, 0.0, soft=i - 1)
        # the stopping point is rebuilt per leader on purpose: one shared subexpression changes the order in
        # which CasADi evaluates the derivatives, hence IPOPT's iterates and the plans
        expr = X[0, N] + v_N**2 / (2 * cfg.accel_rate) - stop_limit
        add(expr, -ca.inf, 0.0, soft=N)

    def add_stopping(lead_stop: ca.SX) -> None:
        # at every step the emergency plan (emergency_decel) could still stop behind the leader braking at
        # lead_brake_decel (lead_stop: its hard-stop point per step): no closing in on a leader faster than a
        # hard brake of its own would allow
        for i in range(1, N + 1):
            v_i = U[0, min(i - 1, Nc - 1)]
            expr = X[0, i] + v_i**2 / (2 * cfg.emergency_decel) - (lead_stop[i - 1] - follow_gap)
            add(expr, -ca.inf, 0.0, soft=i - 1)

    # the leader of the ego's lane
    # (lead_stop: its hard-stop points, or a car cutting in once it is predicted in the lane; StepData.lead_stop)
    add_following(P["lead_s"], P["lead_stop"][N - 1] - follow_gap)
    if cfg.stopping_rows == "every-step":
        add_stopping(P["lead_stop"])
    # A lane change keeps the following distance behind the leaders of the lanes it enters (StepData.
    # entered_leaders: the target's and any lane crossed on the way) at every step (once the ego is in such a
    # lane these are its own following rows: entering closer than d_s leaves the next step infeasible) and must
    # end where it can stop behind them; with every-step stopping rows it must also be able to stop behind their
    # hard brakes at every step, or it would enter a lane holding a car it could not stop behind. Parked far
    # ahead when the objective aims at the ego's lane or those lanes have no leader (StepData.with_objective).
    add_following(P["target_lead_s"], P["target_stop"][0])
    if cfg.stopping_rows == "every-step":
        add_stopping(P["target_lead_stop"])

    # road edges: both lateral extremes of the ego's box
    for i in range(1, N + 1):
        d, h = X[1, i], X[2, i]
        half_extent = 0.5 * geo.length * ca.sqrt(ca.sin(h) ** 2 + 1e-6) + 0.5 * geo.width * ca.cos(h)
        add(d - half_extent - (P["edges"][0] + cfg.road_margin), 0.0, ca.inf)
        add((P["edges"][1] - cfg.road_margin) - (d + half_extent), 0.0, ca.inf)

    # cost
    zN = X[:, N]
    scale = np.array([w.terminal_scale_s, w.terminal_scale_d, w.terminal_scale_heading])
    cost_terminal = 0
    for j in range(m):
        err = (zN - targets[:, j]) / scale
        cost_terminal += P["weights"][j] * ca.dot(err, err)
        residuals.append(ca.sqrt(w.terminal * P["weights"][j]) * err)
    u_scale = np.array([cfg.max_speed, cfg.max_steer])
    cost_input = sum(ca.sumsqr(U[:, k] / u_scale) for k in range(Nc))
    cost_rate = sum(ca.sumsqr((U[:, k] - (u_prev if k == 0 else U[:, k - 1])) / du_max) for k in range(Nc))
    cost_heading = ca.sumsqr(X[2, 1:] / 0.1) / N
    for k in range(Nc):
        residuals.append(np.sqrt(w.input) * U[:, k] / u_scale)
        residuals.append(np.sqrt(w.input_rate) * (U[:, k] - (u_prev if k == 0 else U[:, k - 1])) / du_max)
    residuals.append(np.sqrt(w.heading / N) * X[2, 1:].T / 0.1)
    J = (w.terminal * cost_terminal + w.obstacle * cost_obstacle + w.input * cost_input
         + w.input_rate * cost_rate + w.heading * cost_heading)

    lbx = np.full(L.nx, -np.inf)
    ubx = np.full(L.nx, np.inf)
    if not L.single:
        heading_idx = np.arange(N + 1) * 3 + 2
        lbx[heading_idx], ubx[heading_idx] = -cfg.max_heading, cfg.max_heading
    v_idx = L.speed_indices()
    lbx[v_idx], ubx[v_idx] = 0.0, cfg.max_speed
    lbx[v_idx + 1], ubx[v_idx + 1] = -cfg.max_steer, cfg.max_steer

    x_all = z
    if relaxed:
        # resolve the conflict in lane (yield), as a driver would: swerving does not shorten the gap
        J = J + w.relaxed_lane_keeping * ca.sumsqr((X[1, 1:] - P["lane_d"]) / 0.7) / N
        residuals.append(np.sqrt(w.relaxed_lane_keeping / N) * (X[1, 1:].T - P["lane_d"]) / 0.7)
        if slack is not None:
            J = J + w.follow_slack * ca.sum1(slack[: N + 1]) + w.collision_slack * ca.sum1(slack[N + 1:])
            x_all = ca.vertcat(z, slack)
        lbx = np.concatenate([lbx, np.zeros(n_slack)])
        ubx = np.concatenate([ubx, np.full(n_slack, np.inf)])
    gg = ca.vertcat(*g)
    opts = {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.max_iter": max_iter, "ipopt.tol": cfg.tol, "ipopt.acceptable_tol": 1e-3,
        "ipopt.acceptable_iter": 5, "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
        "ipopt.mu_init": 1e-2, "ipopt.linear_solver": "mumps",
        # adaptive barrier updates suit a hot-started solve (fewer iterations), and MUMPS' own scaling and
        # permutation cost more than they save at this KKT size (docs/design.md)
        "ipopt.mu_strategy": "adaptive", "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0,
    }
    if max_time_ms is not None:
        opts["ipopt.max_cpu_time" if cfg.step_budget_clock == "cpu" else "ipopt.max_wall_time"] = max_time_ms / 1e3
    name = "tendency_nmpc" + ("_relaxed" if relaxed else "")
    lbg, ubg = np.array(lbg), np.array(ubg)
    if cfg.solver == "sqp":
        functions = sqp_functions(z, p, ca.vec(X), ca.vec(X_of_z), ca.vertcat(*residuals), gg, name + "_sqp")
        compiled = False
        if cfg.codegen == "jit":
            functions, compiled = compiled_functions(functions, name + "_sqp")
        soft = None
        if relaxed:  # the slack's prices, as in IPOPT's cost above: per following block, then per circle block
            slack_weights = np.concatenate([np.full(N + 1, w.follow_slack), np.full(K * N, w.collision_slack)])
            soft = SoftRows(np.array(row_slack), lbg, ubg, slack_weights)
        solver = GaussNewtonSqp(*functions, max_iter=max_iter, max_time_ms=max_time_ms, clock=cfg.step_budget_clock,
                                soft=soft)
        return Problem(solver=solver, merit=solver.merit, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx, relaxed=relaxed,
                       n_slack=n_slack, compiled=compiled, layout=L, kind="sqp")
    merit = ca.Function("merit", [x_all, p], [J, gg])
    solver = ca.nlpsol(name, "ipopt", {"x": x_all, "p": p, "f": J, "g": gg}, opts)
    compiled = False
    if cfg.codegen == "jit":
        solver, compiled = compiled_solver(solver, name, opts)
    return Problem(solver=solver, merit=merit, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx,
                   relaxed=relaxed, n_slack=n_slack, compiled=compiled, layout=L)


def solve(problem: Problem, L: Layout, z0: np.ndarray, p: np.ndarray,
          duals: tuple[np.ndarray, np.ndarray] | None = None, speed_cap: np.ndarray | None = None,
          max_work: float | None = None) -> SolveAttempt:
    """Solve ``problem`` from ``z0`` (without slack) with parameters ``p``; ``duals``: ``(lam_g, lam_x)`` to
    warm-start the multipliers with; ``speed_cap``: (N_c,) upper bounds of the speed inputs [m/s] below the
    problem's own (a bend ahead); ``max_work``: what is left of the step's ``planner.step_iterations``, in nominal
    iterations (the SQP only, :data:`~tendency.planning.sqp.ITERATION_WORK`: IPOPT's cap is fixed when it is
    built)."""
    n_slack = problem.n_slack
    x0 = np.concatenate([z0, np.zeros(n_slack)]) if n_slack else z0
    ubx = problem.ubx
    if speed_cap is not None:
        ubx = ubx.copy()
        idx = L.speed_indices()
        ubx[idx] = np.minimum(ubx[idx], speed_cap)
    kwargs = dict(x0=x0, p=p, lbx=problem.lbx, ubx=ubx, lbg=problem.lbg, ubg=problem.ubg)
    if duals is not None:
        kwargs["lam_g0"], kwargs["lam_x0"] = duals
    if max_work is not None and problem.kind == "sqp":
        kwargs["max_work"] = max_work
    sol = problem.solver(**kwargs)
    stats = problem.solver.stats()
    status = str(stats.get("return_status", "unknown"))
    iters = int(stats.get("iter_count", 0))
    work = float(stats.get("work", iters))
    if status in ("Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded"):  # its share of planner.step_budget_ms
        status = f"time budget: {status}"
    z = np.asarray(sol["x"]).ravel()
    g = np.asarray(sol["g"]).ravel()
    cost = float(sol["f"])
    viol = max(np.max(problem.lbg - g, initial=0.0), np.max(g - problem.ubg, initial=0.0))
    ok = status in SUCCESS and np.all(np.isfinite(z)) and np.isfinite(cost) and viol < 1e-3
    collision = follow = 0.0
    if ok and problem.relaxed:
        follow = float(np.sum(z[L.nx: L.nx + L.N + 1]))
        collision = float(np.sum(z[L.nx + L.N + 1:]))
        status = f"{status} (follow slack {follow:.2f} m, circle slack {collision:.2f} m^2)"
    return SolveAttempt(ok=bool(ok), z=z, status=status, iterations=iters, work=work, cost=cost,
                        lam_g=np.asarray(sol["lam_g"]).ravel(), lam_x=np.asarray(sol["lam_x"]).ravel(),
                        circle_slack=collision, follow_slack=follow)


def rank(problem: Problem, guesses: list[np.ndarray], p: np.ndarray) -> list[int]:
    """Order hot starts by merit: cost plus a heavy penalty on constraint violation."""
    if len(guesses) == 1:
        return [0]
    merits = []
    for z in guesses:
        f, g = problem.merit(z, p)
        g = np.asarray(g).ravel()
        viol = np.maximum(problem.lbg - g, 0).sum() + np.maximum(g - problem.ubg, 0).sum()
        merits.append(float(f) + 1e3 * viol)
    return list(np.argsort(merits))
