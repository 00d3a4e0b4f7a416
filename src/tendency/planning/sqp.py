"""Gauss-Newton SQP for the NMPC's hard problem (``planner.solver: sqp``), single shooting, daqp QPs.

The NLP of :mod:`tendency.planning.nlp` in single shooting has 30 decision variables (``N_c`` inputs) and about
900 inequality rows, and every term of its cost is a square: ``J(z) = ||r(z)||^2`` (terminal errors, the
obstacle cost ``1 / (dist^2 + 1)``, inputs, input rates, heading). So a Gauss-Newton SQP needs no Hessian of
the Lagrangian: each iteration solves the QP

    min  1/2 dz' (2 Jr'Jr + eps I) dz + (2 Jr'r)' dz
    s.t. lbg - g(z) <= Jg dz <= ubg - g(z),   lbx - z <= dz <= ubx - z

with the dense active-set solver daqp, then takes the longest step of 1, 1/2, 1/4, ... that decreases the L1
merit ``J + mu * violation`` enough (Armijo). Nearly all circle rows are metres away from their bound, so the
QP holds only the rows whose bound a bounded step can reach (*screening*); its solution is checked against
every other row's linearisation and the rows it breaks are added and the QP solved again, so the screened QP
has the full QP's solution. The residuals, rows and their Jacobians come from CasADi functions written on
free state symbols, condensed with the roll-out's sensitivity (see :meth:`GaussNewtonSqp._eval`; with
``planner.codegen: jit`` compiled like IPOPT's, :mod:`tendency.planning.codegen`).

The solver mimics the call of a CasADi ``nlpsol`` (``solver(x0=, p=, lbx=, ubx=, lbg=, ubg=)`` returning
``x, f, g, lam_g, lam_x``, and ``stats()`` with ``return_status`` and ``iter_count``), so the failure ladder
treats it like IPOPT. Statuses: ``Solve_Succeeded``; ``Solved_To_Acceptable_Level`` (feasible, and the QPs
promise almost no decrease several iterations in a row); ``Infeasible_QP`` (the linearised constraints have no
solution: the next rung answers); ``Maximum_Iterations_Exceeded``; ``Line_Search_Failed``;
``Maximum_WallTime_Exceeded`` / ``Maximum_CpuTime_Exceeded`` (its share of ``planner.step_budget_ms``).
Deterministic: no clock is read unless a time budget is set.
"""
from __future__ import annotations

import time

import casadi as ca
import daqp
import numpy as np
import scipy.sparse

GN_REGULARISATION = 1e-6  # eps of the QP's Hessian (inputs are O(1..20), so this only removes singularity)
SCREEN_STEP = 1.0  # rows a step of at most this size in every input cannot reach are left out of the first QP
MAX_SCREEN_ROUNDS = 6  # QP re-solves with the rows a screened solution broke (each round adds all of them)
ARMIJO = 1e-4
MIN_STEP = 1.0 / 64
STEP_TOL = 1e-4  # converged when the accepted step moves no input by more than this ...
FEAS_TOL = 1e-6  # ... and no row is violated by more than this (row units)
COST_TOL = 1e-8  # ... or the merit no longer decreases (relative)
ACCEPTABLE_TOL = 1e-4  # acceptable: feasible and the QP step predicts less than this decrease (relative) ...
ACCEPTABLE_ITER = 5  # ... this many iterations in a row (IPOPT's acceptable_tol / acceptable_iter, the same roles)
ACCEPTABLE_FEAS_TOL = 5e-4  # ... no row violated by more than this (row units; a solution must stay below 1e-3)
DAQP_OPTIMAL = (1, 2)  # daqp exit flags of a solution (2: soft optimal)
DAQP_INF = 1e30  # daqp's infinite bound
ELASTIC_PENALTY = 1e3  # [cost per row unit] of the elastic QP's row violations (GaussNewtonSqp.__call__)
MAX_ELASTIC_QPS = 3  # elastic QPs per solve; one more needed: the rung fails (each is a larger QP)
# more rows violated at the linearisation point: the rung fails (the next one answers). A guess at 13 m/s through
# the car ahead breaks the following and stopping rows behind both the ego lane's and the target lane's leaders
# (138 of them in tests/test_planning_sqp.py's case)
MAX_ELASTIC_ROWS = 160
MAX_SOFT_ROUNDS = 10  # relaxed problem: QP re-solves with broken rows or more slack blocks (SoftRows.qp)


class GaussNewtonSqp:
    """Callable like an IPOPT ``nlpsol``; see the module docstring."""

    def __init__(self, rollout: ca.Function, rollout_sensitivity: ca.Function, evaluate: ca.Function,
                 merit: ca.Function, *, max_iter: int, max_time_ms: float | None = None, clock: str = "wall",
                 soft: SoftRows | None = None):
        self._n = rollout.nnz_in(0)  # inputs; a relaxed problem's x0 / lbx / ubx also carry its slack after them
        self.soft = soft  # the relaxed problem's L1-penalised rows (None: every row is hard)
        self._rollout = Buffered(rollout)  # (z, p) -> X
        self._rollout_sensitivity = Buffered(rollout_sensitivity)  # (z, p) -> (X, dX/dz)
        self._evaluate = Buffered(evaluate)  # (X, z, p) -> (r, dr/dX, dr/dz, g, dg/dX, dg/dz), sparse Jacobians
        self._merit = Buffered(merit)  # (X, z, p) -> (r, g)
        self.max_iter = max_iter
        self.max_time_ms = max_time_ms
        self._clock = time.process_time if clock == "cpu" else time.perf_counter
        self._stats: dict = {}

    def stats(self) -> dict:
        return dict(self._stats)

    def merit(self, z: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """``(cost, rows)`` at ``z`` (ranks hot starts without a CasADi call through DM)."""
        r, g = self._merit_eval(np.asarray(z, dtype=float).ravel()[: self._n], np.asarray(p, dtype=float))
        return float(r @ r), g

    def __call__(self, *, x0, p, lbx, ubx, lbg, ubg, lam_g0=None, lam_x0=None) -> dict:
        n, soft = self._n, self.soft
        z = np.array(x0, dtype=float).ravel()[:n]
        p = np.asarray(p, dtype=float).ravel()
        lbx, ubx = np.asarray(lbx, dtype=float)[:n], np.asarray(ubx, dtype=float)[:n]
        lbg, ubg = np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float)
        # the hard rows' bounds: a relaxed problem's soft rows count in its penalty, not in the violation
        lbh, ubh = (lbg, ubg) if soft is None else soft.hard_bounds(lbg, ubg)
        penalty = (lambda g: 0.0) if soft is None else (lambda g: soft.penalty(g, lbg, ubg))
        z = np.clip(z, lbx, ubx)
        t0 = self._clock() if self.max_time_ms is not None else 0.0
        mu = 10.0
        lam = np.zeros(n + lbg.size)
        status, it = "Maximum_Iterations_Exceeded", 0
        elastic_left = MAX_ELASTIC_QPS
        acceptable = 0  # acceptable iterations in a row
        active = ActiveSet(n, lbg.size, 0 if soft is None else soft.weights.size)
        r, Jr, g, Jg = self._eval(z, p)
        for it in range(1, self.max_iter + 1):
            if self.max_time_ms is not None and (self._clock() - t0) * 1e3 > self.max_time_ms:
                status = "Maximum_CpuTime_Exceeded" if self._clock is time.process_time else "Maximum_WallTime_Exceeded"
                it -= 1
                break
            H = 2.0 * (Jr.T @ Jr)
            H[np.diag_indices(n)] += GN_REGULARISATION
            grad = 2.0 * (Jr.T @ r)
            penalty_qp = 0.0  # the soft rows' linearised penalty after the step (relaxed problem)
            if soft is None:
                dz, lam_qp, ok = self._qp(H, grad, Jg, lbg - g, ubg - g, lbx - z, ubx - z, active)
            else:
                dz, lam_qp, penalty_qp, ok = soft.qp(H, grad, Jg, lbg - g, ubg - g, lbx - z, ubx - z, active)
            elastic = 0.0  # the linearised violation the step leaves (elastic QP only)
            if not ok and elastic_left > 0 and soft is None:
                elastic_left -= 1
                # the linearised rows contradict each other here (a guess through a car): the elastic QP takes
                # the step that best reduces their violation, and the iterations go on from there
                dz, lam_qp, elastic, ok = self._elastic_qp(H, grad, Jg, lbg - g, ubg - g, lbx - z, ubx - z)
                mu = max(mu, ELASTIC_PENALTY)
            if not ok:
                status = "Infeasible_QP"
                break
            lam = lam_qp
            viol0 = violation(g, lbh, ubh)
            if float(np.max(np.abs(dz), initial=0.0)) < STEP_TOL and violation_max(g, lbh, ubh) <= FEAS_TOL:
                # the QP's step is nil at a feasible point: a KKT point already (a line search along it would
                # only compare rounding errors)
                status = "Solve_Succeeded"
                break
            mu = max(mu, 2.0 * float(np.max(np.abs(lam_qp), initial=0.0)))
            penalty0 = penalty(g)
            phi0 = float(r @ r) + penalty0 + mu * viol0
            # predicted change of the merit along dz
            slope = float(grad @ dz) + (penalty_qp - penalty0 if soft is not None else 0.0) - mu * (viol0 - elastic)
            alpha, accepted = 1.0, False
            while alpha >= MIN_STEP:
                z_try = z + alpha * dz
                r_t, g_t = self._merit_eval(z_try, p)
                phi = float(r_t @ r_t) + penalty(g_t) + mu * violation(g_t, lbh, ubh)
                if np.isfinite(phi) and phi <= phi0 + ARMIJO * alpha * min(slope, 0.0):
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                status = "Line_Search_Failed"
                break
            z, r, g = z_try, r_t, g_t
            small_step = float(np.max(np.abs(alpha * dz), initial=0.0)) < STEP_TOL
            stalled = abs(phi0 - phi) <= COST_TOL * max(1.0, abs(phi0))
            worst_row = violation_max(g, lbh, ubh)
            if (small_step or stalled) and worst_row <= FEAS_TOL:
                status = "Solve_Succeeded"
                break
            # IPOPT's "acceptable level", the SQP's way: (nearly) feasible, and the model promised almost nothing,
            # several iterations in a row. Gauss-Newton creeps along a flat valley where the residuals bend (seen:
            # 42 iterations of full steps, each 4e-6 of the cost), and on a curved row whose linearisation each
            # step meets while the row stays violated by a shrinking 1e-4 (50 iterations, the cap)
            nearly_feasible = worst_row <= ACCEPTABLE_FEAS_TOL
            acceptable = acceptable + 1 if nearly_feasible and -slope <= ACCEPTABLE_TOL * max(1.0, abs(phi0)) else 0
            if acceptable >= ACCEPTABLE_ITER:
                status = "Solved_To_Acceptable_Level"
                break
            if it < self.max_iter:  # derivatives only where another iteration follows
                r, Jr, g, Jg = self._eval(z, p)
        self._stats = {"return_status": status, "iter_count": it,
                       "success": status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")}
        # multipliers in CasADi's sign convention (positive at an upper bound): daqp's are the same
        if soft is None:
            return {"x": z, "f": float(r @ r), "g": g, "lam_g": lam[n:], "lam_x": lam[:n]}
        # a relaxed problem answers like IPOPT's: its slack (each block's largest violation) after the inputs,
        # the rows with that slack applied, the cost with the slack's penalty
        slack = soft.slack(g, lbg, ubg)
        return {"x": np.concatenate([z, slack]), "f": float(r @ r) + float(soft.weights @ slack),
                "g": soft.soften(g, slack), "lam_g": lam[n:], "lam_x": np.concatenate([lam[:n], np.zeros(slack.size)])}

    # ------------------------------------------------------------------ pieces
    def _eval(self, z, p):
        """Residuals, rows and their Jacobians at ``z``, condensed: d/dz = d/dX dX/dz + partial d/dz."""
        X, S = self._rollout_sensitivity(z, p)
        S = S.dense()
        r, rX, rz, g, gX, gz = self._evaluate(X, z, p)
        return r, rX.chain(S, rz), g, gX.chain(S, gz)

    def _merit_eval(self, z, p):
        (X,) = self._rollout(z, p)
        return self._merit(X, z, p)

    @staticmethod
    def _elastic_qp(H, grad, A, lo, hi, dlo, dhi):
        return _elastic_qp_solve(H, grad, A, lo, hi, dlo, dhi)

    @staticmethod
    def _qp(H, grad, A, lo, hi, dlo, dhi, active: ActiveSet | None = None):
        """Solve the QP on the screened rows (warm-started from ``active``, which is updated);
        ``(dz, multipliers (bounds, every row), solved)``."""
        n = grad.size
        rows = screened_rows(A, lo, hi)
        for _ in range(MAX_SCREEN_ROUNDS):
            dz, flag, info = solve_qp(H, grad, np.ascontiguousarray(A[rows]), np.concatenate([dhi, hi[rows]]),
                                      np.concatenate([dlo, lo[rows]]), None if active is None else active.sense(rows))
            if flag not in DAQP_OPTIMAL or not np.all(np.isfinite(dz)):
                return None, None, False
            if active is not None:
                active.record(info["lam"], rows)
            broken = broken_rows(A, dz, lo, hi, rows)
            if broken.size == 0:
                lam = np.zeros(n + A.shape[0])
                lam[:n] = info["lam"][:n]
                lam[n + rows] = info["lam"][n:]
                return dz, lam, True
            rows = np.union1d(rows, broken)
        return None, None, False


class ActiveSet:
    """The QPs' last active set, kept across one solve's QPs (screening rounds and SQP iterations) to warm-start
    daqp: consecutive QPs differ little, and a dual active-set solver started on the last working set needs a
    few iterations where a cold start needs tens (nominal) to hundreds (relaxed). Kept per constraint of the NLP
    (input bound, row, slack block), so QPs that hold different rows still share it. Entries are daqp sense flags (0: inactive,
    ``ACTIVE``: at the upper bound, ``ACTIVE | LOWER``: at the lower one)."""

    ACTIVE, LOWER = 1, 2  # daqp's sense bits

    def __init__(self, n: int, m: int, n_slack: int = 0):
        self.bound = np.zeros(n, dtype=np.int32)
        self.row = np.zeros(m, dtype=np.int32)
        self.slack = np.zeros(n_slack, dtype=np.int32)

    def sense(self, rows: np.ndarray, blocks: np.ndarray | None = None) -> np.ndarray:
        """The working set of a QP whose constraints are ``[input bounds, slack bounds of blocks, rows]``."""
        slack = self.slack[blocks] if blocks is not None else self.slack[:0]
        return np.concatenate([self.bound, slack, self.row[rows]])

    def record(self, lam: np.ndarray, rows: np.ndarray, blocks: np.ndarray | None = None) -> None:
        """Keep the active set of that QP's multipliers ``lam`` (the same constraint order as :meth:`sense`)."""
        flags = np.where(lam != 0.0, self.ACTIVE, 0).astype(np.int32)
        flags[lam < 0.0] |= self.LOWER
        n, k = self.bound.size, 0 if blocks is None else blocks.size
        self.bound[:] = flags[:n]
        self.slack[:] = 0
        if blocks is not None:
            self.slack[blocks] = flags[n: n + k]
        self.row[:] = 0
        self.row[rows] = flags[n + k:]


def solve_qp(H, f, A, bu, bl, sense: np.ndarray | None):
    """daqp from the working set ``sense`` (None: cold); a warm start that fails is repeated cold, so a stale
    working set can cost time but never the answer. Returns daqp's ``(x, flag, info)``."""
    bu, bl = np.minimum(bu, DAQP_INF), np.maximum(bl, -DAQP_INF)
    cold = np.zeros(bu.size, dtype=np.int32)
    x, _, flag, info = daqp.solve(H, f, A, bu, bl, cold if sense is None else sense.copy())
    if sense is not None and np.any(sense) and (flag not in DAQP_OPTIMAL or not np.all(np.isfinite(x))):
        x, _, flag, info = daqp.solve(H, f, A, bu, bl, cold)
    return x, flag, info


class Buffered:
    """A CasADi function evaluated in place on numpy arrays (``Function.buffer``): no DM conversions, which
    cost more than the evaluation itself at this size. Vector outputs come back as copies; matrix outputs
    (sparse Jacobians) as :class:`Sparse` views of the function's output buffer, valid until the next call."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._buf, self._call = fn.buffer()
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._out = []
        for i, r in enumerate(self._res):
            sp = fn.sparsity_out(i)
            if sp.size2() == 1:
                if not sp.is_dense():
                    raise ValueError(f"{fn.name()}: vector output {i} must be dense")
                self._out.append(None)
            else:
                self._out.append(Sparse(sp, r))
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args: np.ndarray) -> tuple:
        for dst, src in zip(self._args, args):
            dst[:] = src
        self._call()
        return tuple(r.copy() if out is None else out for r, out in zip(self._res, self._out))


class Sparse:
    """A CasADi sparse matrix output as a scipy CSC matrix whose data is the output buffer (no copy)."""

    def __init__(self, sp: ca.Sparsity, data: np.ndarray):
        rows, cols = sp.get_triplet()
        self.rows, self.cols = np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)
        self.shape = (sp.size1(), sp.size2())
        self.matrix = scipy.sparse.csc_matrix((data, np.asarray(sp.row()), np.asarray(sp.colind())),
                                              shape=self.shape, copy=False)
        self.data = data
        self._dense = np.zeros(self.shape)
        assert self.matrix.data is data or np.shares_memory(self.matrix.data, data)

    def chain(self, sensitivity: np.ndarray, partial: Sparse) -> np.ndarray:
        """``self @ sensitivity + partial`` as a dense array (the condensed Jacobian)."""
        out = self.matrix @ sensitivity
        out[partial.rows, partial.cols] += partial.data
        return out

    def dense(self) -> np.ndarray:
        """The matrix as a dense array: a buffer of this object's, valid until the next call (the entries
        outside the sparsity stay zero, so only the nonzeros are written)."""
        self._dense[self.rows, self.cols] = self.data
        return self._dense


class SoftRows:
    """The relaxed problem's softened rows (failure-ladder rung 2) as an exact L1 penalty.

    IPOPT's relaxed problem gives each block of rows (one per step for the following rows, one per (vehicle, step)
    for the circle rows) a slack variable ``t_b >= 0`` that every row of the block may use, at a cost
    ``w_b t_b``. At its optimum ``t_b`` is the block's largest violation, so the same problem on the inputs alone
    is ``min J(z) + sum_b w_b max(0, max_{i in b} violation_i(z))`` s.t. the hard rows — an exact penalty, which
    the SQP solves with the slack of the blocks its QP holds as QP variables (Sl1QP):

        min  1/2 dz'H dz + grad'dz + sum_b w_b t_b
        s.t. lo_i <= A_i dz + sign_i t_b(i) <= hi_i  (soft rows),  hard rows as before,  t >= 0

    Each soft row has one finite bound: lower-bounded (circle) rows take ``+ t``, upper-bounded (following) ``- t``.
    """

    def __init__(self, slack_of_row: np.ndarray, lbg: np.ndarray, ubg: np.ndarray, weights: np.ndarray):
        self.slack_of_row = np.asarray(slack_of_row, dtype=np.intp)  # per row: its slack block, -1 for a hard row
        self.rows = np.flatnonzero(self.slack_of_row >= 0)
        self.block = self.slack_of_row[self.rows]
        lower = np.isfinite(lbg[self.rows])
        if np.any(lower == np.isfinite(ubg[self.rows])):
            raise ValueError("a soft row needs exactly one finite bound")
        self.sign_of_row = np.zeros(self.slack_of_row.size)
        self.sign_of_row[self.rows] = np.where(lower, 1.0, -1.0)
        self.is_soft = self.slack_of_row >= 0
        self.weights = np.asarray(weights, dtype=float)

    def hard_bounds(self, lbg: np.ndarray, ubg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds with every soft row unbounded (what the hard violation reads)."""
        lbh, ubh = lbg.copy(), ubg.copy()
        lbh[self.rows], ubh[self.rows] = -np.inf, np.inf
        return lbh, ubh

    def slack(self, g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> np.ndarray:
        """Each block's largest row violation (the slack IPOPT's relaxed problem would take)."""
        rows = self.rows
        need = np.maximum(np.maximum(lbg[rows] - g[rows], g[rows] - ubg[rows]), 0.0)
        out = np.zeros(self.weights.size)
        np.maximum.at(out, self.block, need)
        return out

    def penalty(self, g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
        return float(self.weights @ self.slack(g, lbg, ubg))

    def soften(self, g: np.ndarray, slack: np.ndarray) -> np.ndarray:
        """The rows as the relaxed problem writes them: each soft row with its block's slack applied."""
        out = g.copy()
        out[self.rows] += self.sign_of_row[self.rows] * slack[self.block]
        return out

    def qp(self, H, grad, A, lo, hi, dlo, dhi, active: ActiveSet | None = None):
        """The Sl1QP (class docstring) on screened rows. Only the blocks the linearisation point violates start
        with a slack variable (a third of the screened blocks in a typical relaxed solve, and daqp's work grows
        with the square of the variables); a block without one is held at zero slack, which is the Sl1QP's
        solution as long as its rows' multipliers sum to no more than its weight. The QP is re-solved with every
        row the solution breaks and a slack for every block whose multipliers say so, until neither is left.
        Returns ``(dz, multipliers (bounds, every hard row), sum_b w_b t_b, solved)``."""
        n = grad.size
        held = screened_rows(A, lo, hi)  # a violated soft row is always held (its bound is within reach)
        violated = (lo[self.rows] > 0.0) | (hi[self.rows] < 0.0)
        slack_blocks = np.unique(self.block[violated])
        for _ in range(MAX_SOFT_ROUNDS):
            held_hard, held_soft = held[~self.is_soft[held]], held[self.is_soft[held]]
            row_block = self.slack_of_row[held_soft]
            with_slack = np.isin(row_block, slack_blocks, assume_unique=False)
            k, mh, ms = slack_blocks.size, held_hard.size, held_soft.size
            He = np.zeros((n + k, n + k))
            He[:n, :n] = H
            He[np.arange(n, n + k), np.arange(n, n + k)] = GN_REGULARISATION
            fe = np.concatenate([grad, self.weights[slack_blocks]])
            Aq = np.zeros((mh + ms, n + k))
            Aq[:mh, :n] = A[held_hard]
            Aq[mh:, :n] = A[held_soft]
            slack_rows = np.flatnonzero(with_slack)
            Aq[mh + slack_rows, n + np.searchsorted(slack_blocks, row_block[slack_rows])] = \
                self.sign_of_row[held_soft[slack_rows]]
            bu = np.concatenate([dhi, np.full(k, DAQP_INF), hi[held_hard], hi[held_soft]])
            bl = np.concatenate([dlo, np.zeros(k), lo[held_hard], lo[held_soft]])
            qp_rows = np.concatenate([held_hard, held_soft])  # the QP's rows, in its order
            x, flag, info = solve_qp(He, fe, Aq, bu, bl,
                                     None if active is None else active.sense(qp_rows, slack_blocks))
            if flag not in DAQP_OPTIMAL or not np.all(np.isfinite(x)):
                return None, None, 0.0, False
            if active is not None:
                active.record(info["lam"], qp_rows, slack_blocks)
            dz, t = x[:n], np.zeros(self.weights.size)
            t[slack_blocks] = x[n:]
            # every row's linearisation after the step, the soft ones with their block's slack
            lin = A @ dz
            lin[self.rows] += self.sign_of_row[self.rows] * t[self.block]
            broken = outside(np.flatnonzero((lin < lo - FEAS_TOL) | (lin > hi + FEAS_TOL)), held, A.shape[0])
            # blocks held at zero slack whose rows' multipliers outweigh the slack's price
            lam_rows = np.abs(info["lam"][n + k + mh:])
            price = np.zeros(self.weights.size)
            np.add.at(price, row_block[~with_slack], lam_rows[~with_slack])
            dear = np.flatnonzero(price > self.weights * (1.0 + 1e-9))
            if broken.size == 0 and dear.size == 0:
                lam = np.zeros(n + A.shape[0])
                lam[:n] = info["lam"][:n]
                lam[n + held_hard] = info["lam"][n + k: n + k + mh]
                return dz, lam, float(self.weights @ t), True
            held = np.union1d(held, broken)
            slack_blocks = np.union1d(slack_blocks, dear)
        return None, None, 0.0, False


def _elastic_qp_solve(H, grad, A, lo, hi, dlo, dhi):
    """The elastic QP: each row the linearisation point violates gets its own widening ``e_i >= 0`` (at most
    ``MAX_ELASTIC_ROWS`` of them, so the QP stays small), every other row stays hard;
    ``min 1/2 dz'H dz + grad'dz + ELASTIC_PENALTY sum(e)``, screened like :meth:`GaussNewtonSqp._qp`.
    Returns ``(dz, multipliers, sum(e): the linearised violation left, solved)``."""
    n = grad.size
    soft = np.flatnonzero((lo > 0.0) | (hi < 0.0))
    if soft.size == 0 or soft.size > MAX_ELASTIC_ROWS:
        return None, None, 0.0, False
    k = soft.size
    hard = outside(screened_rows(A, lo, hi), soft, A.shape[0])
    He = np.zeros((n + k, n + k))
    He[:n, :n] = H
    He[np.arange(n, n + k), np.arange(n, n + k)] = GN_REGULARISATION
    fe = np.concatenate([grad, np.full(k, ELASTIC_PENALTY)])
    As, eye = A[soft], np.eye(k)
    for _ in range(MAX_SCREEN_ROUNDS):
        m = hard.size
        big = np.vstack([np.hstack([As, -eye]), np.hstack([As, eye]), np.hstack([A[hard], np.zeros((m, k))])])
        bu = np.concatenate([dhi, np.full(k, DAQP_INF), hi[soft], np.full(k, DAQP_INF), hi[hard]])
        bl = np.concatenate([dlo, np.zeros(k), np.full(k, -DAQP_INF), lo[soft], lo[hard]])
        x, flag, info = solve_qp(He, fe, np.ascontiguousarray(big), bu, bl, None)
        if flag not in DAQP_OPTIMAL or not np.all(np.isfinite(x)):
            return None, None, 0.0, False
        dz, e = x[:n], x[n:]
        broken = outside(broken_rows(A, dz, lo, hi, hard), soft, A.shape[0])
        if broken.size == 0:
            lam = np.zeros(n + A.shape[0])
            lam[:n] = info["lam"][:n]
            lam[n + soft] = info["lam"][n + k: n + 2 * k] + info["lam"][n + 2 * k: n + 3 * k]
            lam[n + hard] = info["lam"][n + 3 * k:]
            return dz, lam, float(np.sum(e)), True
        hard = np.union1d(hard, broken)
    return None, None, 0.0, False


def screened_rows(A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Rows whose linearised bound a step of at most ``SCREEN_STEP`` in every input can reach."""
    reach = SCREEN_STEP * np.abs(A).sum(axis=1)
    return np.flatnonzero((lo > -reach) | (hi < reach))


def broken_rows(A: np.ndarray, dz: np.ndarray, lo: np.ndarray, hi: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Rows outside ``held`` (the QP's) whose linearisation the step ``dz`` breaks."""
    lin = A @ dz
    return outside(np.flatnonzero((lin < lo - FEAS_TOL) | (lin > hi + FEAS_TOL)), held, A.shape[0])


def outside(rows: np.ndarray, held: np.ndarray, m: int) -> np.ndarray:
    """The entries of ``rows`` not in ``held`` (both row indices below ``m``), in their order: ``np.setdiff1d``
    of two sorted index sets, by a mask instead of a sort."""
    mask = np.zeros(m, dtype=bool)
    mask[held] = True
    return rows[~mask[rows]]


def violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    """Summed constraint violation (L1, row units)."""
    return float(np.sum(np.maximum(lbg - g, 0.0)) + np.sum(np.maximum(g - ubg, 0.0)))


def violation_max(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    return float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))


def sqp_functions(z: ca.SX, p: ca.SX, X: ca.SX, X_of_z: ca.SX, residuals: ca.SX, g: ca.SX, name: str
                  ) -> tuple[ca.Function, ...]:
    """The SQP's CasADi functions, in :class:`GaussNewtonSqp`'s order. ``X``: the free state symbols the residuals
    and rows are written in, ``X_of_z``: the states as the roll-out of the inputs (both column-stacked)."""
    return (ca.Function(f"{name}_rollout", [z, p], [X_of_z]),
            ca.Function(f"{name}_rollout_sens", [z, p], [X_of_z, ca.jacobian(X_of_z, z)]),
            ca.Function(f"{name}_eval", [X, z, p], [residuals, ca.jacobian(residuals, X), ca.jacobian(residuals, z),
                                                   g, ca.jacobian(g, X), ca.jacobian(g, z)]),
            ca.Function(f"{name}_merit", [X, z, p], [residuals, g]))
