"""The QPs of the Gauss-Newton SQP (:mod:`tendency.planning.sqp`), solved with the dense active-set solver daqp.

- :func:`screened_qp`: the QP of one SQP iteration on the rows a bounded step can reach (*screening*), solved
  again with the rows its solution breaks until none is, so it has the full QP's solution;
- :func:`elastic_qp`: the same QP with a widening of every row the linearisation point violates (a guess
  through a car makes the linearised rows contradict each other), priced at ``ELASTIC_PENALTY``;
- :class:`SoftRows`: the relaxed problem's softened rows (failure-ladder rung 2) as an exact L1 penalty;
- :class:`ActiveSet`: the working set carried from one QP to the next (warm start).
"""
from __future__ import annotations

import daqp
import numpy as np

GN_REGULARISATION = 1e-6  # eps of the QP's Hessian (inputs are O(1..20), so this only removes singularity)
SCREEN_STEP = 1.0  # rows a step of at most this size in every input cannot reach are left out of the first QP
MAX_SCREEN_ROUNDS = 6  # QP re-solves with the rows a screened solution broke (each round adds all of them)
FEAS_TOL = 1e-6  # [row units] a row violated by no more than this holds (the SQP's convergence test too)
DAQP_OPTIMAL = (1, 2)  # daqp exit flags of a solution (2: soft optimal)
DAQP_INF = 1e30  # daqp's infinite bound
ELASTIC_PENALTY = 1e3  # [cost per row unit] of the elastic QP's row violations (tendency.planning.sqp.GaussNewtonSqp)
# more rows violated at the linearisation point: the rung fails (the next one answers). A guess at 13 m/s through
# the car ahead breaks the following and stopping rows behind both the ego lane's and the target lane's leaders
# (138 of them in tests/test_planning_sqp.py's case)
MAX_ELASTIC_ROWS = 160
MAX_SOFT_ROUNDS = 10  # relaxed problem: QP re-solves with broken rows or more slack blocks (SoftRows.qp)
# A QP's work in nominal SQP iterations (SolveWork): fitted on the steps of the paper table's learned tendency, a
# step took 0.12 ms per SQP iteration, 0.17 ms per daqp call and 0.007 ms per daqp iteration, so a nominal
# iteration (one warm-started QP of about 4 daqp iterations, 0.32 ms) is the unit. A cold QP takes far more: an
# elastic QP on a guess through a car 137 daqp iterations on average and up to 350, a relaxed rung's first QP up
# to 1 500. That tail, not the iteration count, was the tail of a step's time
QP_WORK = 0.5
DAQP_ITERATIONS_PER_WORK = 45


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


class SolveWork:
    """A solve's work in nominal SQP iterations, what a step's budget counts (``planner.step_iterations``): the SQP
    adds each iteration's share (:data:`~tendency.planning.sqp.ITERATION_WORK`), every daqp call ``QP_WORK`` and one
    per ``DAQP_ITERATIONS_PER_WORK`` of its iterations; and the most the solve may do (``limit``; None: any). A QP
    that would exceed it stops there and counts as unsolved: the bound is a count, so runs stay reproducible. The
    two shares are kept apart so that the budget's arithmetic (hence where it stops) does not depend on the order
    in which they were added."""

    def __init__(self, limit: float | None = None):
        self.limit = limit
        self.iterations = 0.0  # the SQP iterations' share
        self.qps = 0.0  # the QPs' share

    def room(self) -> float:
        return float("inf") if self.limit is None else self.limit - self.iterations - self.qps

    def add_iteration(self, work: float) -> None:
        self.iterations += work

    def add_qp(self, iterations: int) -> None:
        self.qps += QP_WORK + iterations / DAQP_ITERATIONS_PER_WORK

    def options(self) -> dict:
        """daqp's settings for the next QP: at most the iterations the budget has room for."""
        if self.limit is None:
            return {}
        return {"iter_limit": max(int((self.room() - QP_WORK) * DAQP_ITERATIONS_PER_WORK), 1)}

    def exhausted(self) -> bool:
        """No room for another QP."""
        return self.limit is not None and self.qps + QP_WORK > self.limit - self.iterations


def solve_qp(H, f, A, bu, bl, sense: np.ndarray | None, work: SolveWork | None = None):
    """daqp from the working set ``sense`` (None: cold); a warm start that fails is repeated cold, so a stale
    working set can cost time but never the answer; ``work`` counts (and may limit) daqp's iterations. Returns
    daqp's ``(x, flag, info)``."""
    bu, bl = np.minimum(bu, DAQP_INF), np.maximum(bl, -DAQP_INF)
    cold = np.zeros(bu.size, dtype=np.int32)

    def run(start: np.ndarray):
        x, _, flag, info = daqp.solve(H, f, A, bu, bl, start, **({} if work is None else work.options()))
        if work is not None:
            work.add_qp(int(info["iterations"]))
        return x, flag, info

    x, flag, info = run(cold if sense is None else sense.copy())
    if (sense is not None and np.any(sense) and (flag not in DAQP_OPTIMAL or not np.all(np.isfinite(x)))
            and not (work is not None and work.exhausted())):
        x, flag, info = run(cold)
    return x, flag, info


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

    def qp(self, H, grad, A, lo, hi, dlo, dhi, active: ActiveSet | None = None, work: SolveWork | None = None):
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
                                     None if active is None else active.sense(qp_rows, slack_blocks), work)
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


def elastic_qp(H, grad, A, lo, hi, dlo, dhi, work: SolveWork | None = None):
    """The elastic QP: each row the linearisation point violates gets its own widening ``e_i >= 0`` (at most
    ``MAX_ELASTIC_ROWS`` of them, so the QP stays small), every other row stays hard;
    ``min 1/2 dz'H dz + grad'dz + ELASTIC_PENALTY sum(e)``, screened like :func:`screened_qp`.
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
        x, flag, info = solve_qp(He, fe, np.ascontiguousarray(big), bu, bl, None, work)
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


# [relative] bound on how far a matrix-vector product's row sums of |A| (<= 30 terms here) may round away from
# numpy's row-wise reduction of the same rows (a few times n * machine epsilon: generous)
ROW_SUM_ROUNDING = 1e-13


def screened_rows(A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Rows whose linearised bound a step of at most ``SCREEN_STEP`` in every input can reach."""
    abs_a = np.abs(A)
    # |A|'s row sums by a matrix-vector product: numpy's row-wise reduction of a ~900 x 30 array costs several
    # times more (a call of its inner loop per row). The two round differently in the last bits, so the rows
    # whose screening those bits could decide are summed again the reduction's way: every row is screened
    # exactly as by ``SCREEN_STEP * np.abs(A).sum(axis=1)``
    reach = SCREEN_STEP * (abs_a @ np.ones(A.shape[1]))
    close = np.flatnonzero(np.minimum(np.abs(lo + reach), np.abs(hi - reach)) <= ROW_SUM_ROUNDING * reach)
    if close.size:
        reach[close] = SCREEN_STEP * abs_a[close].sum(axis=1)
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


# (the array methods: np.sum / np.max's values without their argument dispatch, which costs as much as the
# reduction of ~900 rows, a few times per SQP iteration)
def violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    """Summed constraint violation (L1, row units)."""
    return float(np.maximum(lbg - g, 0.0).sum() + np.maximum(g - ubg, 0.0).sum())


def violation_max(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    return float(max((lbg - g).max(initial=0.0), (g - ubg).max(initial=0.0)))


def screened_qp(H, grad, A, lo, hi, dlo, dhi, active: ActiveSet | None = None, work: SolveWork | None = None):
    """Solve the QP on the screened rows (warm-started from ``active``, which is updated);
    ``(dz, multipliers (bounds, every row), solved)``."""
    n = grad.size
    rows = screened_rows(A, lo, hi)
    for _ in range(MAX_SCREEN_ROUNDS):
        dz, flag, info = solve_qp(H, grad, np.ascontiguousarray(A[rows]), np.concatenate([dhi, hi[rows]]),
                                  np.concatenate([dlo, lo[rows]]), None if active is None else active.sense(rows), work)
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
