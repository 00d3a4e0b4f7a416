"""Gauss-Newton SQP for the NMPC's hard problem (``planner.solver: sqp``), single shooting, daqp QPs.

The NLP of :mod:`tendency.planning.nlp` in single shooting has 30 decision variables (``N_c`` inputs) and about
900 inequality rows, and every term of its cost is a square: ``J(z) = ||r(z)||^2`` (terminal errors, the
obstacle cost ``1 / (dist^2 + 1)``, inputs, input rates, heading). So a Gauss-Newton SQP needs no Hessian of
the Lagrangian: each iteration solves the QP

    min  1/2 dz' (2 Jr'Jr + eps I) dz + (2 Jr'r)' dz
    s.t. lbg - g(z) <= Jg dz <= ubg - g(z),   lbx - z <= dz <= ubx - z

with the dense active-set solver daqp (:mod:`tendency.planning.qp`), then takes the longest step of 1, 1/2, 1/4, ... that decreases the L1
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
solution: the next rung answers); ``Feasible_At_Iteration_Cap`` (the iteration cap reached at a point that meets
every hard row: that point is the answer, as a real-time iteration's would be); ``Maximum_Iterations_Exceeded``
(reached anywhere else); ``Line_Search_Failed``;
``Maximum_WallTime_Exceeded`` / ``Maximum_CpuTime_Exceeded`` (its share of ``planner.step_budget_ms``).
Deterministic: no clock is read unless a time budget is set.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np
import scipy.sparse

from tendency.planning.qp import (ELASTIC_PENALTY, FEAS_TOL, GN_REGULARISATION, QP_WORK, ActiveSet, SoftRows,
                                  SolveWork, elastic_qp, screened_qp, violation, violation_max)

ARMIJO = 1e-4
MIN_STEP = 1.0 / 64
STEP_TOL = 1e-4  # converged when the accepted step moves no input by more than this ...
COST_TOL = 1e-8  # ... or the merit no longer decreases (relative)
ACCEPTABLE_TOL = 1e-4  # acceptable: feasible and the QP step predicts less than this decrease (relative) ...
ACCEPTABLE_ITER = 5  # ... this many iterations in a row (IPOPT's acceptable_tol / acceptable_iter, the same roles)
ACCEPTABLE_FEAS_TOL = 5e-4  # ... no row violated by more than this (row units; a solution must stay below 1e-3)
MAX_ELASTIC_QPS = 3  # elastic QPs per solve; one more needed: the rung fails (each is a larger QP)
SQP_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Feasible_At_Iteration_Cap")
# A solve's work in nominal iterations, what a step's budget counts (planner.step_iterations): ITERATION_WORK per
# SQP iteration (its linearisation, Hessian and line search) plus its QPs' work (qp.QP_WORK per daqp call,
# qp.DAQP_ITERATIONS_PER_WORK daqp iterations to one), from the same fit of a step's time
ITERATION_WORK = 0.4


class GaussNewtonSqp:
    """Callable like an IPOPT ``nlpsol``; see the module docstring."""

    def __init__(self, linearise: ca.Function, merit: ca.Function, *, max_iter: int,
                 max_time_ms: float | None = None, clock: str = "wall", soft: SoftRows | None = None):
        self._n = merit.nnz_in(0)  # inputs; a relaxed problem's x0 / lbx / ubx also carry its slack after them
        self.soft = soft  # the relaxed problem's L1-penalised rows (None: every row is hard)
        # (z, p) -> (dX/dz dense, r, dr/dX, dr/dz, g, dg/dX, dg/dz), the other Jacobians sparse
        self._linearise = Buffered(linearise)
        self._merit = Buffered(merit)  # (z, p) -> (r, g)
        self.max_iter = max_iter
        self.max_time_ms = max_time_ms
        self._clock = time.process_time if clock == "cpu" else time.perf_counter
        self._stats: dict = {}

    def stats(self) -> dict:
        return dict(self._stats)

    def merit(self, z: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """``(cost, rows)`` at ``z`` (ranks hot starts without a CasADi call through DM)."""
        r, g = self._merit(np.asarray(z, dtype=float).ravel()[: self._n], np.asarray(p, dtype=float))
        return float(r @ r), g

    def __call__(self, *, x0, p, lbx, ubx, lbg, ubg, lam_g0=None, lam_x0=None, max_work: float | None = None) -> dict:
        """``max_work``: what is left of a step's budget, in nominal iterations (``ITERATION_WORK`` per iteration
        and its QPs' cost, :class:`~tendency.planning.qp.SolveWork`): an iteration starts only with room for itself
        and a QP, and its QPs stop where they would exceed the budget (a solve overruns it by at most one QP's daqp
        iterations). ``stats()`` has the ``work`` done."""
        n, soft = self._n, self.soft
        work = SolveWork(max_work)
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
            if work.room() < ITERATION_WORK + QP_WORK:  # no room for this iteration in the step's budget
                it -= 1
                break
            H = 2.0 * (Jr.T @ Jr)
            H.flat[:: n + 1] += GN_REGULARISATION  # the diagonal
            grad = 2.0 * (Jr.T @ r)
            penalty_qp = 0.0  # the soft rows' linearised penalty after the step (relaxed problem)
            work.add_iteration(ITERATION_WORK)
            if soft is None:
                dz, lam_qp, ok = screened_qp(H, grad, Jg, lbg - g, ubg - g, lbx - z, ubx - z, active, work)
            else:
                dz, lam_qp, penalty_qp, ok = soft.qp(H, grad, Jg, lbg - g, ubg - g, lbx - z, ubx - z, active,
                                                     work)
            elastic = 0.0  # the linearised violation the step leaves (elastic QP only)
            if not ok and elastic_left > 0 and soft is None and not work.exhausted():
                elastic_left -= 1
                # the linearised rows contradict each other here (a guess through a car): the elastic QP takes
                # the step that best reduces their violation, and the iterations go on from there
                dz, lam_qp, elastic, ok = elastic_qp(H, grad, Jg, lbg - g, ubg - g, lbx - z, ubx - z, work)
                mu = max(mu, ELASTIC_PENALTY)
            if not ok and work.exhausted():
                # the budget ended inside this iteration's QPs: the point reached so far is the answer if it
                # meets every hard row (below), as at any iteration cap
                it -= 1
                break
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
                r_t, g_t = self._merit(z_try, p)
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
            # several iterations in a row. Gauss-Newton can creep along a flat valley where the residuals bend, or
            # meet a curved row's linearisation every step while the row stays slightly violated: both would
            # otherwise run to the iteration cap
            nearly_feasible = worst_row <= ACCEPTABLE_FEAS_TOL
            acceptable = acceptable + 1 if nearly_feasible and -slope <= ACCEPTABLE_TOL * max(1.0, abs(phi0)) else 0
            if acceptable >= ACCEPTABLE_ITER:
                status = "Solved_To_Acceptable_Level"
                break
            if work.room() < ITERATION_WORK + QP_WORK:
                break  # the step's budget has no room for another iteration
            if it < self.max_iter:  # derivatives only where another iteration follows
                r, Jr, g, Jg = self._eval(z, p)
        if status == "Maximum_Iterations_Exceeded" and violation_max(g, lbh, ubh) <= FEAS_TOL:
            status = "Feasible_At_Iteration_Cap"
        self._stats = {"return_status": status, "iter_count": it, "success": status in SQP_SUCCESS,
                       "work": work.iterations + work.qps}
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
        S, r, rX, rz, g, gX, gz = self._linearise(z, p)
        S = np.ascontiguousarray(S)  # the roll-out's sensitivity dX/dz, row-major like the chained products
        return r, rX.chain(S, rz), g, gX.chain(S, gz)


class Buffered:
    """A CasADi function evaluated in place on numpy arrays (``Function.buffer``): no DM conversions, which
    cost more than the evaluation itself at this size. Vector outputs come back as copies; matrix outputs as
    views of the function's output buffer, valid until the next call: a dense one as a column-major ndarray,
    a sparse one (a Jacobian) as a :class:`Sparse`."""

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
            elif sp.is_dense():
                self._out.append(r.reshape(sp.size2(), sp.size1()).T)  # CasADi stores column by column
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
        assert self.matrix.data is data or np.shares_memory(self.matrix.data, data)

    def chain(self, sensitivity: np.ndarray, partial: Sparse) -> np.ndarray:
        """``self @ sensitivity + partial`` as a dense array (the condensed Jacobian)."""
        out = self.matrix @ sensitivity
        out[partial.rows, partial.cols] += partial.data
        return out


def sqp_functions(z: ca.SX, p: ca.SX, X: ca.SX, X_of_z: ca.SX, residuals: ca.SX, g: ca.SX, name: str
                  ) -> tuple[ca.Function, ca.Function]:
    """The SQP's CasADi functions, in :class:`GaussNewtonSqp`'s order: the linearisation ``(z, p) -> (dX/dz,
    r, dr/dX, dr/dz, g, dg/dX, dg/dz)`` and the merit's ``(z, p) -> (r, g)``. ``X``: the free state symbols the
    residuals and rows are written in, ``X_of_z``: the states as the roll-out of the inputs (both column-stacked).

    The Jacobians are taken with respect to the free states (the condensing chains them with the roll-out's
    sensitivity, :meth:`GaussNewtonSqp._eval`); then the roll-out is substituted for the states, so each
    function is one call per evaluation. Substituting and common-subexpression elimination (``cse``) only
    reconnect and merge nodes that apply the same operation to the same operands, so every output has the value
    the separate roll-out and evaluation functions gave, bit for bit, while the virtual machine runs 5-10 %
    fewer instructions (the Jacobians repeat many of the rows' sines, cosines and differences)."""
    opts = {"cse": True}
    linearisation = [residuals, ca.jacobian(residuals, X), ca.jacobian(residuals, z),
                     g, ca.jacobian(g, X), ca.jacobian(g, z)]
    linearisation = ca.substitute(linearisation, [X], [X_of_z])
    merit = ca.substitute([residuals, g], [X], [X_of_z])
    return (ca.Function(f"{name}_linearise", [z, p], [ca.densify(ca.jacobian(X_of_z, z)), *linearisation], opts),
            ca.Function(f"{name}_merit", [z, p], merit, opts))
