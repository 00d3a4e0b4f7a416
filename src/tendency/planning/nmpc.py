"""Tendency-weighted nonlinear MPC (paper Sec. V.B), built once with CasADi and solved with parameters.

Problem (multiple shooting, s measured from the ego so numbers stay small):

    min  sum_j w_j ||zeta_N - tau_j||^2_Q  +  R sum_i sum_p (1 / dist_ip^2)^2
         + R_u sum_k ||u_k||^2 + R_du sum_k ||u_k - u_{k-1}||^2 + heading damping
    s.t. zeta_{k+1} = f(zeta_k, u_k)                        kinematic bicycle, Euler
         |u_k - u_{k-1}| <= (accel_rate, steer_rate) * dt    control-increment limits (rates)
         ||c_e^a(i) - c_p^b(i)||^2 >= (2R + margin)^2          two circles each, every selected vehicle, every step
         s_i <= s_lead,i - gap                                safety following in the ego's lane
         s_N + v_N^2 / (2 a) <= s_lead,N + v_lead^2 / (2 a_lead) - gap   can still stop behind the lead
         box inside the road edges

and, checked on every accepted solution rather than inside the NLP (see :meth:`TendencyPlanner._terminal_conflict`),
the same stopping condition against the leader of every *other* lane the plan's terminal box overlaps.

Inputs after ``N_c`` are held. The tendency only changes the weights ``w_j`` (parameters), so one
compiled problem serves every tendency and the MPC baseline alike.

Failure ladder (every rung is reported in :class:`PlanResult`):
    0 nominal   solve from the better of the two hot starts (shifted previous plan, interaction model)
    1 retry     solve from the other hot start; if a solution ended in a lane where it could not stop behind
                that lane's leader, this rung and the next keep the ego's lane instead (the lane change is
                called off)
    2 relaxed   following constraints softened with an L1-penalised slack; the circle constraints too, with a
                10x heavier penalty, and such a plan is accepted only if the exact boxes stay apart
    3 emergency brake in lane toward the lane centre (no optimisation, cannot fail)
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from enum import IntEnum

import casadi as ca
import numpy as np

from tendency.perception.scene import D, HEADING, S, SPEED, Scene
from tendency.perception.selection import ImpactSet, select_potential_impact
from tendency.planning.config import PlannerConfig
from tendency.planning.model import bicycle_rollout, bicycle_step_casadi
from tendency.prediction.idm import LaneTargets, rollout_lane_targets
from tendency.prediction.lane_choice import lane_progress
from tendency.collision import min_box_distance

EMERGENCY_SWITCH_STEPS = 3  # [steps] how much later another emergency candidate must meet the traffic to replace braking
EMERGENCY_SWITCH_GAIN_M = 0.3  # [m] ... or, when no candidate meets it, how much more clearance it must keep
FAR_AWAY = 300.0  # [m] behind the ego: where unused obstacle slots are parked


class Rung(IntEnum):
    NOMINAL = 0
    RETRY = 1
    RELAXED = 2
    EMERGENCY = 3


@dataclass(frozen=True)
class PlanResult:
    """What one planner step returns."""

    control: np.ndarray  # (2,) [v, delta_f] to apply now
    states: np.ndarray  # (N_p + 1, 3) planned [s, d, heading], absolute s
    controls: np.ndarray  # (N_p, 2) planned [v, delta_f]
    rung: Rung  # which rung of the failure ladder produced the plan
    status: str  # solver return status of the rung used (or "emergency (brake|hold|accelerate)")
    solve_ms: float  # wall time of the whole step, all rungs [ms]
    iterations: int  # solver iterations, summed over rungs
    cost: float  # objective of the accepted plan (nan for emergency)
    lane_weights: np.ndarray  # (m,) terminal weights used
    targets: np.ndarray  # (m, 3) lane targets [s, d, heading]
    failures: tuple[str, ...] = ()  # statuses of the rungs that failed before this one

    @property
    def fallback(self) -> bool:
        return self.rung != Rung.NOMINAL


@dataclass(frozen=True)
class Objective:
    """The local objective for one step: per-lane terminal targets and their weights."""

    targets: np.ndarray  # (m, 3) [s, d, heading], absolute s
    weights: np.ndarray  # (m,) sum 1


class _Layout:
    """Index bookkeeping of the decision vector and parameter vector."""

    def __init__(self, cfg: PlannerConfig, n_lanes: int):
        self.N, self.Nc, self.m = cfg.horizon, cfg.control_horizon, n_lanes
        self.K = 2 * n_lanes  # obstacle slots: front and rear of each lane
        self.single = cfg.transcription == "single"
        self.dt, self.wheelbase = cfg.dt, cfg.geometry.wheelbase
        # multiple shooting: states and inputs are decision variables; single shooting: inputs only
        self.nx = 2 * self.Nc if self.single else 3 * (self.N + 1) + 2 * self.Nc
        # parameters: x0 (3), u_prev (2), obstacles (K * N * 3), lead s (N), lead speed (1),
        # targets (m * 3), weights (m), road edges (2), centre of the ego's lane (1)
        sizes = [("x0", 3), ("u_prev", 2), ("obst", self.K * self.N * 3), ("lead_s", self.N),
                 ("lead_v", 1), ("targets", 3 * self.m), ("weights", self.m), ("edges", 2),
                 ("lane_d", 1)]
        self.p_slices: dict[str, slice] = {}
        start = 0
        for name, size in sizes:
            self.p_slices[name] = slice(start, start + size)
            start += size
        self.np = start

    def unpack(self, z: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N + 1, 3) and inputs (N_c, 2) of decision vector ``z``."""
        if self.single:
            controls = z[: self.nx].reshape(self.Nc, 2)
            return bicycle_rollout(x0, self.held(controls), self.dt, self.wheelbase), controls
        n_state = 3 * (self.N + 1)
        return z[:n_state].reshape(self.N + 1, 3), z[n_state: self.nx].reshape(self.Nc, 2)

    def pack(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        if self.single:
            return controls[: self.Nc].ravel().copy()
        return np.concatenate([states.ravel(), controls[: self.Nc].ravel()])

    def held(self, controls: np.ndarray) -> np.ndarray:
        """(N_c, 2) inputs -> (N_p, 2): the last input is held to the end of the horizon."""
        return np.vstack([controls, np.repeat(controls[-1:], self.N - self.Nc, axis=0)])


def interaction_progress(config: PlannerConfig, scene: Scene, impact: ImpactSet, lookahead_s: float) -> np.ndarray:
    """(m,) distance [m] the interaction model (this planner's IDM, desired speed and braking limit) lets the
    ego cover in ``lookahead_s`` behind each lane's leader."""
    return lane_progress(scene, impact, lookahead_s=lookahead_s, dt=config.dt, desired_speed=config.desired_speed,
                         params=config.idm, vehicle_length=config.geometry.length, max_decel=config.accel_rate)


class TendencyPlanner:
    """The NMPC of DESIGN.md. Build once (``__init__``), then call :meth:`plan` every control step."""

    def __init__(self, config: PlannerConfig | None = None, n_lanes: int = 3):
        self.config = cfg = config or PlannerConfig()
        self.layout = _Layout(cfg, n_lanes)
        self._nominal = self._build(relaxed=False, max_iter=cfg.max_iter)
        self._retry = self._build(relaxed=False, max_iter=cfg.max_iter_retry)
        self._relaxed = self._build(relaxed=True, max_iter=cfg.max_iter_relaxed)
        self.reset()

    # ------------------------------------------------------------------ build (once)
    def _build(self, relaxed: bool, max_iter: int) -> dict:
        cfg, L = self.config, self.layout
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
        else:
            X = ca.reshape(z[: 3 * (N + 1)], 3, N + 1)  # column k = state k
            U = ca.reshape(z[3 * (N + 1):], 2, Nc)
        # relaxed problem: slack on the following rows (N + 1) and on each (vehicle, step) collision block (K * N)
        n_slack = (N + 1 + K * N) if relaxed else 0
        slack = ca.SX.sym("slack", n_slack) if relaxed else None
        obst = ca.reshape(P["obst"], 3, K * N)  # column (p * N + i) = obstacle p at step i + 1
        targets = ca.reshape(P["targets"], 3, m)
        u_prev = P["u_prev"]

        def u_at(k: int) -> ca.SX:
            return U[:, min(k, Nc - 1)]

        g, lbg, ubg = [], [], []

        def add(expr, lo, hi):
            g.append(expr)
            n = expr.shape[0]
            lbg.extend([lo] * n if np.isscalar(lo) else list(lo))
            ubg.extend([hi] * n if np.isscalar(hi) else list(hi))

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
        along = r_min / (2.0 * geo.circle_radius + cfg.collision_margin_along)
        off = geo.circle_offset
        cost_obstacle = 0
        for i in range(1, N + 1):
            s, d, h = X[0, i], X[1, i], X[2, i]
            ego_c = [(s + sgn * off * ca.cos(h), d + sgn * off * ca.sin(h)) for sgn in (1, -1)]
            for q in range(K):
                o = obst[:, q * N + i - 1]
                obs_c = [(o[0] + sgn * off * ca.cos(o[2]), o[1] + sgn * off * ca.sin(o[2])) for sgn in (1, -1)]
                pairs = ca.vertcat(*[(along * (es - os_)) ** 2 + (ed - od) ** 2 for es, ed in ego_c for os_, od in obs_c])
                if relaxed:
                    pairs = pairs + slack[N + 1 + q * N + i - 1]
                add(pairs, r_min2, ca.inf)
                centre2 = (s - o[0]) ** 2 + (d - o[1]) ** 2
                cost_obstacle += (1.0 / (centre2 + 1.0)) ** 2

        # safety following behind the lead of the ego's lane, and the terminal stopping condition
        follow_gap = cfg.safety_distance + geo.length
        for i in range(1, N + 1):
            expr = X[0, i] - (P["lead_s"][i - 1] - follow_gap)
            if relaxed:
                expr = expr - slack[i - 1]
            add(expr, -ca.inf, 0.0)
        v_N = U[0, Nc - 1]
        stop_expr = (X[0, N] + v_N**2 / (2 * cfg.accel_rate)
                     - (P["lead_s"][N - 1] + P["lead_v"] ** 2 / (2 * cfg.lead_brake_decel) - follow_gap))
        if relaxed:
            stop_expr = stop_expr - slack[N]
        add(stop_expr, -ca.inf, 0.0)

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
        u_scale = np.array([cfg.max_speed, cfg.max_steer])
        cost_input = sum(ca.sumsqr(U[:, k] / u_scale) for k in range(Nc))
        cost_rate = sum(ca.sumsqr((U[:, k] - (u_prev if k == 0 else U[:, k - 1])) / du_max) for k in range(Nc))
        cost_heading = ca.sumsqr(X[2, 1:] / 0.1) / N
        J = (w.terminal * cost_terminal + w.obstacle * cost_obstacle + w.input * cost_input
             + w.input_rate * cost_rate + w.heading * cost_heading)

        lbx = np.full(L.nx, -np.inf)
        ubx = np.full(L.nx, np.inf)
        if not L.single:
            heading_idx = np.arange(N + 1) * 3 + 2
            lbx[heading_idx], ubx[heading_idx] = -cfg.max_heading, cfg.max_heading
        v_idx = (0 if L.single else 3 * (N + 1)) + np.arange(Nc) * 2
        lbx[v_idx], ubx[v_idx] = 0.0, cfg.max_speed
        lbx[v_idx + 1], ubx[v_idx + 1] = -cfg.max_steer, cfg.max_steer

        x_all = z
        if relaxed:
            # resolve the conflict in lane (yield), as a driver would: swerving does not shorten the gap
            J = J + w.relaxed_lane_keeping * ca.sumsqr((X[1, 1:] - P["lane_d"]) / 0.7) / N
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
            # measured on closed-loop dense traffic: adaptive barrier updates halve the iterations of a
            # hot-started solve, and MUMPS' own scaling/permutation costs more than it saves on this KKT size
            "ipopt.mu_strategy": "adaptive", "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0,
        }
        solver = ca.nlpsol("tendency_nmpc" + ("_relaxed" if relaxed else ""), "ipopt",
                           {"x": x_all, "p": p, "f": J, "g": gg}, opts)
        merit = ca.Function("merit", [x_all, p], [J, gg])
        return {"solver": solver, "merit": merit, "lbg": np.array(lbg), "ubg": np.array(ubg),
                "lbx": lbx, "ubx": ubx, "relaxed": relaxed, "n_slack": n_slack}

    # ------------------------------------------------------------------ per step
    def reset(self) -> None:
        """Forget the previous plan (call at the start of an episode)."""
        self._prev_z: np.ndarray | None = None
        self._prev_lam_g: np.ndarray | None = None
        self._prev_lam_x: np.ndarray | None = None

    def lane_targets(self, scene: Scene, impact: ImpactSet) -> LaneTargets:
        """The interaction model (Algorithm 1) with this planner's horizon, desired speed and braking limit."""
        cfg = self.config
        return rollout_lane_targets(scene, impact, horizon=cfg.horizon, dt=cfg.dt, desired_speed=cfg.desired_speed,
                                    params=cfg.idm, vehicle_length=cfg.geometry.length, max_decel=cfg.accel_rate)

    def select(self, scene: Scene) -> ImpactSet:
        cfg = self.config
        return select_potential_impact(scene, vehicle_width=cfg.geometry.width,
                                       ahead_range=cfg.ahead_range, behind_range=cfg.behind_range)

    def plan(self, scene: Scene, objective: Objective, impact: ImpactSet,
             lane_rollout: LaneTargets | None = None) -> PlanResult:
        """One control step. Never raises for numerical trouble: the ladder ends in an emergency plan."""
        t0 = time.perf_counter()
        failures: list[str] = []
        iterations = 0
        p = None
        try:
            p = self._parameters(scene, objective, impact)
            guesses = self._hot_starts(scene, objective, lane_rollout)
            order = self._rank(guesses, p)
            attempts = []
            if self._following_reachable(p):
                attempts.append((Rung.NOMINAL, self._nominal, guesses[order[0]], True))
                if len(order) > 1:
                    attempts.append((Rung.RETRY, self._retry, guesses[order[1]], False))
            else:
                # Even braking at the rate limit from now on breaks the following distance: the hard problem is
                # infeasible, and IPOPT may take its whole iteration budget to say so. Go straight to rung 2.
                failures.append("nominal:following distance unreachable (pre-check)")
            attempts.append((Rung.RELAXED, self._relaxed, guesses[order[0]], False))
            kept_lane = False
            for rung, problem, z0, use_duals in attempts:
                if kept_lane:  # an earlier solution ended where it could not stop: solve for the ego's lane
                    z0 = keep_guesses[0] if rung != Rung.RETRY or len(keep_guesses) < 2 else keep_guesses[1]
                ok, z, status, iters, cost, lam_g, lam_x = self._solve(problem, z0, p, use_duals)
                iterations += iters
                if ok:
                    conflict = self._terminal_conflict(scene, impact, z)
                    if conflict is not None:
                        ok, status = False, f"{status}: ends in lane {conflict} unable to stop behind its leader"
                if ok:
                    hard = not problem["relaxed"]  # only a hard solution's duals fit the next nominal solve
                    self._remember(scene, z[: self.layout.nx], lam_g if hard else None,
                                   lam_x[: self.layout.nx] if hard else None)
                    return self._result(scene, z, rung, status, t0, iterations, cost, objective, failures)
                failures.append(f"{rung.name.lower()}:{status}")
                if not kept_lane and "unable to stop" in status:
                    kept_lane = True
                    objective = self._keep_lane(scene, objective)
                    p = self._parameters(scene, objective, impact)
                    keep_guesses = self._hot_starts(scene, objective, lane_rollout)
                    keep_guesses = [keep_guesses[k] for k in self._rank(keep_guesses, p)]
        except Exception as exc:  # noqa: BLE001 - any numerical failure must end in the emergency plan
            failures.append(f"exception:{type(exc).__name__}: {exc}")
        return self._emergency(scene, objective, t0, iterations, failures, p)

    # ------------------------------------------------------------------ helpers
    def _parameters(self, scene: Scene, objective: Objective, impact: ImpactSet) -> np.ndarray:
        cfg, L = self.config, self.layout
        s0 = scene.ego[S]
        lanes = scene.lane_map
        ego_lane = scene.ego_lane
        t = cfg.dt * np.arange(1, L.N + 1)
        slots = []
        seen: set[int] = set()
        for kind, index, states in (("front", impact.front_index, impact.front_states),
                                    ("rear", impact.rear_index, impact.rear_states)):
            for j in range(L.m):
                idx = int(index[j])
                # The follower in the ego's own lane is left to brake for us (IDM does): constraining against its
                # constant-velocity prediction would make the ego flee into its own leader.
                if idx < 0 or idx in seen or (kind == "rear" and j == ego_lane):
                    slots.append(None)
                    continue
                seen.add(idx)
                slots.append(states[j])
        obst = np.empty((L.K, L.N, 3))
        for q, st in enumerate(slots):
            if st is None:
                obst[q] = (-FAR_AWAY, scene.ego[D], 0.0)
                continue
            vs, vd = st[SPEED] * np.cos(st[HEADING]), st[SPEED] * np.sin(st[HEADING])
            obst[q, :, 0] = st[S] - s0 + vs * t
            obst[q, :, 1] = np.clip(st[D] + vd * t, lanes.right_edge, lanes.left_edge)
            obst[q, :, 2] = st[HEADING]
        lead = int(impact.front_index[ego_lane])
        if lead >= 0:
            ls = impact.front_states[ego_lane]
            lead_s = ls[S] - s0 + ls[SPEED] * np.cos(ls[HEADING]) * t
            lead_v = max(ls[SPEED], 0.0)
        else:
            lead_s = np.full(L.N, 1e4)
            lead_v = 0.0
        x0 = np.array([0.0, scene.ego[D], scene.ego[HEADING]])
        u_prev = np.array([max(scene.ego[SPEED], 0.0), scene.ego_control[1]])
        targets = objective.targets.copy()
        targets[:, 0] -= s0
        p = np.concatenate([x0, u_prev, obst.ravel(),
                            lead_s, [lead_v], targets.ravel(), objective.weights,
                            [lanes.right_edge, lanes.left_edge], [lanes.centres[ego_lane]]])
        return p

    @staticmethod
    def _keep_lane(scene: Scene, objective: Objective) -> Objective:
        """The same targets, all terminal weight on the ego's current lane."""
        weights = np.zeros_like(objective.weights)
        weights[scene.ego_lane] = 1.0
        return Objective(objective.targets, weights)

    def _terminal_conflict(self, scene: Scene, impact: ImpactSet, z: np.ndarray) -> int | None:
        """The lane (other than the ego's) whose leader the plan's end state could not stop behind, or None.

        The NLP's following and stopping rows only know the leader of the lane the ego is in now; a plan that
        changes lane must also end able to stop behind the car it then follows: ``s_N + v_N^2 / (2 a) <=
        s_lead,N + v_lead^2 / (2 a_lead) - gap`` for every lane whose area the terminal box overlaps and whose
        leader's predicted position is ahead of the ego's end (a plan that passes that car has it as a
        follower, which the circles and the follower's own braking handle). This is a check of the solution,
        not a constraint: as a constraint it needs a lane gate with flat regions that stall the solver.
        """
        cfg, L = self.config, self.layout
        lanes = scene.lane_map
        states, controls = L.unpack(z[: L.nx], np.array([0.0, scene.ego[D], scene.ego[HEADING]]))
        s_n, d_n = float(states[-1, 0]), float(states[-1, 1])
        v_n = float(L.held(controls)[-1, 0])
        stop_pos = s_n + v_n**2 / (2 * cfg.accel_rate)
        half_overlap = 0.5 * lanes.lane_width + 0.5 * cfg.geometry.width
        horizon_t = L.N * cfg.dt
        for j in range(lanes.n_lanes):
            if j == scene.ego_lane or int(impact.front_index[j]) < 0:
                continue
            if abs(d_n - lanes.centres[j]) >= half_overlap:
                continue
            fs = impact.front_states[j]
            lead_s = fs[S] - scene.ego[S] + fs[SPEED] * np.cos(fs[HEADING]) * horizon_t
            if s_n >= lead_s + cfg.geometry.length:
                continue
            limit = (lead_s + max(fs[SPEED], 0.0) ** 2 / (2 * cfg.lead_brake_decel)
                     - (cfg.safety_distance + cfg.geometry.length))
            if stop_pos > limit + 1e-3:
                return j
        return None

    def _following_reachable(self, p: np.ndarray) -> bool:
        """Can the ego keep the following distance at all? Brake at the rate limit vs the predicted leader."""
        cfg, L = self.config, self.layout
        lead_s = p[L.p_slices["lead_s"]]
        v = float(p[L.p_slices["u_prev"]][0])
        s, worst = 0.0, np.inf
        for i in range(L.N):
            v = max(v - cfg.accel_rate * cfg.dt, 0.0)
            s += v * cfg.dt * np.cos(float(p[2]))
            worst = min(worst, lead_s[i] - (cfg.safety_distance + cfg.geometry.length) - s)
        return worst >= -1e-3

    def _hot_starts(self, scene: Scene, objective: Objective, lane_rollout: LaneTargets | None) -> list[np.ndarray]:
        """Initial guesses: the shifted previous plan (if any) and the interaction model's roll-out."""
        cfg, L = self.config, self.layout
        guesses = []
        x0 = np.array([0.0, scene.ego[D], scene.ego[HEADING]])
        if not cfg.hot_start:  # reference configuration: hold the current speed, wheels straight
            controls = np.tile([max(scene.ego[SPEED], 0.0), 0.0], (L.N, 1))
            return [L.pack(bicycle_rollout(x0, controls, cfg.dt, cfg.geometry.wheelbase), controls)]
        if self._prev_z is not None:
            _, controls = L.unpack(self._prev_z, x0)
            controls = np.vstack([controls[1:], controls[-1:]])
            held = L.held(controls)
            guesses.append(L.pack(bicycle_rollout(x0, held, cfg.dt, cfg.geometry.wheelbase), controls))
        lane = int(np.argmax(objective.weights))
        v0 = max(scene.ego[SPEED], 0.0)
        if lane_rollout is not None:
            v_plan = lane_rollout.v_rollout[lane, 1:]
        else:
            v_plan = np.full(L.N, v0)
        # limit to what the increment constraint admits, so the guess is close to feasible
        dv = cfg.accel_rate * cfg.dt
        v_lim = np.empty(L.N)
        prev = v0
        for k in range(L.N):
            prev = float(np.clip(v_plan[k], prev - dv, prev + dv))
            v_lim[k] = max(prev, 0.0)
        # steer toward the lane centre with a smooth lateral profile, then roll the model to stay consistent;
        # a second profile moves only in the horizon's second half (first pass or drop behind, then merge)
        d_target = objective.targets[lane, 1]
        s_path = np.concatenate([[0.0], np.cumsum(v_lim * cfg.dt)])
        for start in (0.0, 0.5) if abs(d_target - scene.ego[D]) > 0.5 else (0.0,):
            frac = np.clip((np.linspace(0.0, 1.0, L.N + 1) - start) / (1.0 - start), 0.0, 1.0)
            smooth = frac**3 * (10 - 15 * frac + 6 * frac**2)  # quintic 0 -> 1
            d_path = scene.ego[D] + (d_target - scene.ego[D]) * smooth
            heading = np.arctan2(np.gradient(d_path), np.maximum(np.gradient(s_path), 1e-3))
            heading[0] = scene.ego[HEADING]
            steer = np.arctan(cfg.geometry.wheelbase * np.diff(heading) / np.maximum(v_lim * cfg.dt, 1e-3))
            steer = np.clip(steer, -cfg.max_steer, cfg.max_steer)
            controls = np.stack([v_lim, steer], axis=1)
            states = bicycle_rollout(x0, controls, cfg.dt, cfg.geometry.wheelbase)
            guesses.append(L.pack(states, controls))
        return guesses

    def _rank(self, guesses: list[np.ndarray], p: np.ndarray) -> list[int]:
        """Order hot starts by merit: cost plus a heavy penalty on constraint violation."""
        if len(guesses) == 1:
            return [0]
        prob = self._nominal
        merits = []
        for z in guesses:
            f, g = prob["merit"](z, p)
            g = np.asarray(g).ravel()
            viol = np.maximum(prob["lbg"] - g, 0).sum() + np.maximum(g - prob["ubg"], 0).sum()
            merits.append(float(f) + 1e3 * viol)
        return list(np.argsort(merits))

    def _solve(self, problem: dict, z0: np.ndarray, p: np.ndarray, use_duals: bool):
        n_slack = problem["n_slack"]
        x0 = np.concatenate([z0, np.zeros(n_slack)]) if n_slack else z0
        kwargs = dict(x0=x0, p=p, lbx=problem["lbx"], ubx=problem["ubx"], lbg=problem["lbg"], ubg=problem["ubg"])
        if use_duals and self.config.hot_start and self._prev_lam_g is not None and not problem["relaxed"]:
            kwargs["lam_g0"] = self._prev_lam_g
            kwargs["lam_x0"] = self._prev_lam_x
        sol = problem["solver"](**kwargs)
        stats = problem["solver"].stats()
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", 0))
        z = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        cost = float(sol["f"])
        viol = max(np.max(problem["lbg"] - g, initial=0.0), np.max(g - problem["ubg"], initial=0.0))
        ok = (status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and np.all(np.isfinite(z))
              and np.isfinite(cost) and viol < 1e-3)
        if ok and problem["relaxed"]:
            L = self.layout
            follow = float(np.sum(z[L.nx: L.nx + L.N + 1]))
            collision = float(np.sum(z[L.nx + L.N + 1:]))
            status = f"{status} (follow slack {follow:.2f} m, circle slack {collision:.2f} m^2)"
            if collision > 1e-4:
                # circles were given up somewhere: accept only if the exact boxes keep their distance
                clearance = self._box_clearance(z, p)
                if clearance < self.config.relaxed_min_clearance:
                    ok, status = False, f"{status}: box clearance {clearance:.2f} m below the minimum"
        return ok, z, status, iters, cost, np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()

    def _box_clearance(self, z: np.ndarray, p: np.ndarray) -> float:
        """Smallest exact box-to-box distance [m] between the plan and the predicted selected vehicles."""
        states, _ = self.layout.unpack(z, p[self.layout.p_slices["x0"]])
        return float(np.min(self._clearance_profile(states, p)))

    def _clearance_profile(self, states: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(N_p,) exact box distance [m] at every horizon step between ``states`` (s relative to the ego's, as
        in the NLP) and the step's predicted selected vehicles."""
        L, geo = self.layout, self.config.geometry
        obst = p[L.p_slices["obst"]].reshape(L.K, L.N, 3)
        return np.array([min_box_distance(states[i + 1], obst[:, i], geo.length, geo.width) for i in range(L.N)])

    def _remember(self, scene: Scene, z: np.ndarray, lam_g: np.ndarray | None, lam_x: np.ndarray | None) -> None:
        self._prev_z = z.copy()
        self._prev_lam_g = lam_g
        self._prev_lam_x = lam_x

    def _result(self, scene, z, rung, status, t0, iterations, cost, objective, failures) -> PlanResult:
        L = self.layout
        states, controls = L.unpack(z, np.array([0.0, scene.ego[D], scene.ego[HEADING]]))
        held = L.held(controls)
        states = states.copy()
        states[:, 0] += scene.ego[S]
        return PlanResult(control=held[0].copy(), states=states, controls=held, rung=rung, status=status,
                          solve_ms=(time.perf_counter() - t0) * 1e3, iterations=iterations, cost=cost,
                          lane_weights=objective.weights, targets=objective.targets, failures=tuple(failures))

    def _emergency(self, scene, objective, t0, iterations, failures, p: np.ndarray | None = None) -> PlanResult:
        """The last rung: no optimisation, a fixed manoeuvre toward the current lane's centre.

        Three longitudinal candidates share one lateral law: brake at ``emergency_decel`` (the default),
        hold the speed, or speed up at ``accel_rate``. Braking is right for a threat ahead and wrong for one
        closing in from behind or the side (a car cutting in diagonally alongside the ego); so when the
        predicted traffic of this step is at hand, each candidate is rolled out against it, and another one
        replaces braking only if it meets the predicted traffic at least ``EMERGENCY_SWITCH_STEPS`` steps
        later (a predicted contact is pessimistic: traffic brakes too, and the next step plans again), or,
        when none meets it, keeps ``EMERGENCY_SWITCH_GAIN_M`` more exact box clearance. The status names
        the choice.
        """
        candidates = [("brake", -self.config.emergency_decel), ("hold", 0.0), ("accelerate", self.config.accel_rate)]
        rollouts = [self._emergency_rollout(scene, accel) for _, accel in candidates]
        choice = 0
        clearances = self._emergency_clearances(scene, rollouts, p)
        if clearances is not None:
            contact = [_first_contact(c) for c in clearances]
            lowest = [float(np.min(c)) for c in clearances]
            better = [k for k in range(1, len(candidates))
                      if contact[k] >= contact[0] + EMERGENCY_SWITCH_STEPS
                      or (contact[k] == contact[0] == len(clearances[0]) and lowest[k] > lowest[0] + EMERGENCY_SWITCH_GAIN_M)]
            if better:
                choice = max(better, key=lambda k: (contact[k], lowest[k]))
        controls, states = rollouts[choice]
        self.reset()  # the next step starts from the interaction model again
        return PlanResult(control=controls[0].copy(), states=states, controls=controls, rung=Rung.EMERGENCY,
                          status=f"emergency ({candidates[choice][0]})",
                          solve_ms=(time.perf_counter() - t0) * 1e3, iterations=iterations,
                          cost=float("nan"), lane_weights=objective.weights, targets=objective.targets,
                          failures=tuple(failures))

    def _emergency_rollout(self, scene: Scene, accel: float) -> tuple[np.ndarray, np.ndarray]:
        """Controls and states of one emergency candidate: speed changing at ``accel`` [m/s^2] (within
        ``[0, max_speed]``), steering heading first toward the lane centre.

        Heading first: a car that brakes hard while still pointing out of its lane drifts sideways, so the
        lateral loop asks for at most 0.08 rad toward the centre and the heading loop closes in about 0.5 s,
        with the steering allowed to move at ``emergency_steer_rate``.
        """
        cfg, L = self.config, self.layout
        lane_d = scene.lane_map.centres[scene.ego_lane]
        ego = np.nan_to_num(np.asarray(scene.ego, dtype=float))
        state = np.array([ego[S], ego[D], ego[HEADING]])
        v = max(ego[SPEED], 0.0)
        steer = float(np.nan_to_num(scene.ego_control[1]))
        dsteer = cfg.emergency_steer_rate * cfg.dt
        controls = np.empty((L.N, 2))
        states = np.empty((L.N + 1, 3))
        states[0] = state
        for k in range(L.N):
            v = float(np.clip(v + accel * cfg.dt, 0.0, cfg.max_speed))
            desired_heading = np.clip(-0.25 * (states[k, 1] - lane_d), -0.08, 0.08)
            yaw_rate = 2.0 * (desired_heading - states[k, 2])  # [rad/s]
            wanted = np.clip(np.arctan(cfg.geometry.wheelbase * yaw_rate / max(v, 1.0)),
                             -cfg.max_steer, cfg.max_steer)
            steer = float(np.clip(wanted, steer - dsteer, steer + dsteer))
            controls[k] = (v, steer)
            states[k + 1] = bicycle_rollout(states[k], controls[k:k + 1], cfg.dt, cfg.geometry.wheelbase)[1]
        return controls, states

    def _emergency_clearances(self, scene: Scene, rollouts, p: np.ndarray | None) -> np.ndarray | None:
        """Per candidate, the exact box clearance [m] at every horizon step against this step's predicted
        selected vehicles, or ``None`` when there is no usable prediction (then the emergency plan brakes)."""
        if p is None or not np.all(np.isfinite(p)):
            return None
        try:
            out = []
            for _, states in rollouts:
                rel = states.copy()
                rel[:, 0] -= scene.ego[S]
                out.append(self._clearance_profile(rel, p))
            clear = np.asarray(out, dtype=float)
            return clear if np.all(np.isfinite(clear)) else None
        except Exception:  # noqa: BLE001 - choosing a candidate must never stop the emergency plan
            return None


def _first_contact(clearance: np.ndarray, touching: float = 0.05) -> int:
    """Index of the first horizon step whose clearance is below ``touching`` [m]; ``len`` if none."""
    hit = np.flatnonzero(np.asarray(clearance) < touching)
    return int(hit[0]) if hit.size else len(clearance)


def two_circle_clearance(ego: np.ndarray, other: np.ndarray, offset: float, radius: float) -> np.ndarray:
    """Smallest circle-pair distance minus ``2R`` between two vehicles ``[s, d, heading]`` (broadcasts).

    Negative means the two-circle model reports a conflict. Unlike the centre distance of paper Eq. 23,
    this sees two cars overlapping lengthwise.
    """
    ego, other = np.asarray(ego, float), np.asarray(other, float)

    def circles(v):
        c, s_ = np.cos(v[..., 2]), np.sin(v[..., 2])
        return [(v[..., 0] + k * offset * c, v[..., 1] + k * offset * s_) for k in (1.0, -1.0)]

    dists = [np.hypot(es - os_, ed - od) for es, ed in circles(ego) for os_, od in circles(other)]
    return np.min(np.stack(dists), axis=0) - 2.0 * radius
