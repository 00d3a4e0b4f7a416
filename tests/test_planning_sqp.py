"""planner.solver: sqp — the Gauss-Newton SQP against IPOPT, its condensed derivatives, its failures."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from conftest import make_scene
from test_planning import GOLDEN, golden_scene, plan_for

from tendency.errors import ConfigError
from tendency.planning import checks, qp
from tendency.planning.config import PlannerConfig
from tendency.planning.nlp import solve
from tendency.planning.nmpc import Objective, Rung, TendencyPlanner
from tendency.planning.weights import tendency_lane_weights


@pytest.fixture(scope="module")
def sqp_planner():
    return TendencyPlanner(PlannerConfig(solver="sqp"))


def test_planner_config__solver_takes_ipopt_or_sqp():
    assert PlannerConfig().solver == "sqp"
    with pytest.raises(ConfigError, match=r"planner.solver: 'osqp'; allowed: ipopt, sqp"):
        PlannerConfig(solver="osqp")


def test_sqp__reaches_the_optimum_ipopt_reaches_with_a_tight_tolerance(sqp_planner):
    # The golden plan is IPOPT's at its default tolerance (1e-4), itself 2.5e-3 from the optimum in the inputs;
    # the SQP (converged when no input moves by 1e-4) lands within 2e-4 of the optimum.
    tight = TendencyPlanner(PlannerConfig(solver="ipopt", tol=1e-10, max_iter=200))
    tight.reset()
    reference, _ = plan_for(tight, golden_scene(), 0.7)
    sqp_planner.reset()
    result, _ = plan_for(sqp_planner, golden_scene(), 0.7)
    assert result.rung == Rung.NOMINAL and result.status == "Solve_Succeeded"
    np.testing.assert_allclose(result.controls, reference.controls, atol=2e-4)
    np.testing.assert_allclose(result.states, reference.states, atol=1e-3)
    assert result.cost == pytest.approx(reference.cost, rel=1e-6)
    golden = np.load(GOLDEN)
    np.testing.assert_allclose(result.states, golden["states"], atol=2e-2)
    np.testing.assert_allclose(result.controls, golden["controls"], atol=3e-3)


def test_sqp__condensed_jacobians_equal_casadis_single_shooting_jacobians(sqp_planner):
    """d/dz = d/dX dX/dz + partial d/dz, against the Jacobian of the rolled-out expressions."""
    solver = sqp_planner._nominal.solver
    z_sym = ca.SX.sym("z", sqp_planner.layout.nx)
    p_sym = ca.SX.sym("p", sqp_planner.layout.np)
    r, g = solver._merit.fn(z_sym, p_sym)
    direct = ca.Function("direct", [z_sym, p_sym], [ca.jacobian(r, z_sym), ca.jacobian(g, z_sym)])
    rng = np.random.default_rng(3)
    sqp_planner.reset()
    scene = golden_scene()
    impact = sqp_planner.select(scene)
    lt = sqp_planner.lane_targets(scene, impact)
    step = sqp_planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.7, 3)), impact)
    for _ in range(3):
        z = np.tile([9.0, 0.0], sqp_planner.layout.Nc) + rng.normal(scale=[1.0, 0.05] * sqp_planner.layout.Nc)
        _, Jr, _, Jg = solver._eval(z, step.p)
        Jr_ref, Jg_ref = (np.asarray(m) for m in direct(z, step.p))
        np.testing.assert_allclose(Jr, Jr_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Jg, Jg_ref, rtol=1e-9, atol=1e-9)


def test_sqp__screened_qp_has_the_full_qps_solution():
    """Rows left out of the first QP that its solution breaks are added back: the same step as the full QP."""
    rng = np.random.default_rng(0)
    n = 6
    M = rng.normal(size=(n, n))
    H = M @ M.T + np.eye(n)
    grad = rng.normal(size=n) * 5
    A = rng.normal(size=(40, n))
    lo = np.full(40, -np.inf)
    hi = rng.uniform(0.5, 50.0, size=40)  # most rows far from their bound
    bounds = np.full(n, 10.0)
    dz, _, ok = qp.screened_qp(H, grad, A, lo, hi, -bounds, bounds)
    import daqp

    full, _, flag, _ = daqp.solve(H, grad, A, np.concatenate([bounds, hi]), np.concatenate([-bounds, np.full(40, -1e30)]),
                                  np.zeros(n + 40, dtype=np.int32))
    assert ok and flag == 1
    np.testing.assert_allclose(dz, full, atol=1e-8)


def test_sqp__an_infeasible_problem_goes_down_the_ladder_and_stays_finite(sqp_planner):
    """Closing at 12 m/s on a stopped car 1.5 m ahead, cars alongside: no hard rung has a solution."""
    from tendency.perception.scene import LaneMap, Scene

    traffic = np.array([[6.5, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])
    scene = Scene(time=0.0, ego=np.array([0.0, 3.5, 0.0, 12.0]), traffic=traffic, lane_map=LaneMap(),
                  traffic_ids=np.arange(3), ego_control=np.array([12.0, 0.0]))
    sqp_planner.reset()
    result, _ = plan_for(sqp_planner, scene, 0.0)
    assert result.rung in (Rung.RELAXED, Rung.EMERGENCY)
    assert np.all(np.isfinite(result.control)) and result.control[0] < 12.0
    # the hard problem handed to the SQP directly: it says so instead of returning a plan
    impact = sqp_planner.select(scene)
    lt = sqp_planner.lane_targets(scene, impact)
    step = sqp_planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.0, 3)), impact)
    z0 = np.tile([12.0, 0.0], sqp_planner.layout.Nc)
    attempt = solve(sqp_planner._nominal, sqp_planner.layout, z0, step.p)
    assert not attempt.ok and attempt.status in ("Infeasible_QP", "Line_Search_Failed", "Maximum_Iterations_Exceeded")


def test_sqp__closed_loop_steps_are_deterministic_and_safe(sqp_planner):
    """A few closed-loop steps behind a slower car: every plan from a hard rung, the same twice over."""
    def drive():
        sqp_planner.reset()
        controls = []
        for k in range(5):
            scene = make_scene([100.0 + 1.0 * k, 3.5, 0.0, 10.0], [[125.0 + 0.8 * k, 3.5, 0, 8.0],
                                                                  [105.0, 7.0, 0, 10.0]])
            result, _ = plan_for(sqp_planner, scene, 0.0)
            assert result.rung in (Rung.NOMINAL, Rung.RETRY) and np.all(np.isfinite(result.control))
            controls.append(result.control)
        return np.array(controls)

    np.testing.assert_array_equal(drive(), drive())


def test_sqp_jit__without_a_compiler_falls_back_to_the_uncompiled_functions(tmp_path, monkeypatch, caplog):
    import logging

    from tendency.planning import codegen

    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    monkeypatch.setenv(codegen.COMPILER_ENV, "no-such-c-compiler")
    with caplog.at_level(logging.WARNING, logger=codegen.__name__):
        problem = TendencyPlanner(PlannerConfig(solver="sqp", codegen="jit"))._nominal
    assert problem.kind == "sqp" and not problem.compiled and "uncompiled functions" in caplog.text
    assert not list(tmp_path.glob("*.so"))


def test_sqp__elastic_qp_answers_contradictory_linearised_rows():
    """x <= -1 and x >= 1 cannot both hold: the plain QP fails, the elastic one splits the violation."""
    H, grad = np.eye(1), np.zeros(1)
    A = np.array([[1.0], [1.0]])
    lo, hi = np.array([-np.inf, 1.0]), np.array([-1.0, np.inf])
    bounds = np.array([10.0])
    _, _, ok = qp.screened_qp(H, grad, A, lo, hi, -bounds, bounds)
    assert not ok
    dz, _, leftover, ok = qp.elastic_qp(H, grad, A, lo, hi, -bounds, bounds)
    assert ok and leftover == pytest.approx(2.0, abs=1e-6) and -1.0 - 1e-6 <= dz[0] <= 1.0 + 1e-6


def test_sqp__from_a_guess_through_the_leader_reaches_the_same_plan(sqp_planner):
    """Hot-started at 13 m/s straight into the car ahead (138 rows violated: the linearised rows contradict
    each other, the elastic QP takes over), the SQP still finds the plan it finds from the planner's own hot
    start."""
    sqp_planner.reset()
    scene = golden_scene()
    good, _ = plan_for(sqp_planner, scene, 0.7)
    impact = sqp_planner.select(scene)
    lt = sqp_planner.lane_targets(scene, impact)
    step = sqp_planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.7, 3,
                                                                                    sqp_planner.config.weights.tendency_sigma)),
                                 impact)
    through = np.tile([13.0, 0.0], sqp_planner.layout.Nc)
    attempt = solve(sqp_planner._nominal, sqp_planner.layout, through, step.p)
    assert attempt.ok, attempt.status
    _, controls = sqp_planner.layout.unpack(attempt.z, step.x0)
    np.testing.assert_allclose(controls, good.controls[: sqp_planner.layout.Nc], atol=2e-3)


# ---------------------------------------------------------------- the relaxed rung (soft rows as an L1 penalty)
def closing_on_a_slower_car():
    """Closing at 12 m/s on a car 14 m ahead at 6 m/s, a car alongside on the left: the following rows cannot
    hold (the pre-check sends the step to the relaxed rung), the circles can."""
    return make_scene([100.0, 3.5, 0.0, 12.0], [[114.0, 3.5, 0, 6.0], [100.0, 7.0, 0, 12.0]])


def relaxed_step(planner, scene):
    from tendency.planning.hot_start import hot_starts

    planner.reset()
    impact = planner.select(scene)
    lt = planner.lane_targets(scene, impact)
    step = planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.0, 3)), impact)
    return step, hot_starts(planner.config, planner.layout, step, lt, None)


def test_sqp_relaxed__soft_qp_with_slack_on_demand_has_the_full_sl1qps_solution():
    """Slack only for the violated blocks, more where the multipliers ask: the step and penalty of the Sl1QP
    that gives every block a slack variable."""
    import daqp

    rng = np.random.default_rng(4)
    n, rows, blocks = 5, 36, 9
    M = rng.normal(size=(n, n))
    H, grad = M @ M.T + np.eye(n), rng.normal(size=n)
    A = rng.normal(size=(rows, n))
    slack_of_row = np.r_[np.repeat(np.arange(blocks), 3), np.full(rows - 3 * blocks, -1)]
    lower = rng.random(rows) < 0.5
    lbg = np.where(lower, 0.0, -np.inf)
    ubg = np.where(lower, np.inf, 0.0)
    lbg[slack_of_row < 0], ubg[slack_of_row < 0] = -5.0, 5.0  # hard rows, satisfied at dz = 0
    weights = rng.uniform(0.5, 3.0, size=blocks)
    soft = qp.SoftRows(slack_of_row, lbg, ubg, weights)
    g = rng.normal(scale=1.0, size=rows)  # the rows' values at the linearisation point: some soft ones violated
    g[slack_of_row < 0] = 0.0
    bounds = np.full(n, 3.0)
    dz, _, penalty, ok = soft.qp(H, grad, A, lbg - g, ubg - g, -bounds, bounds)
    assert ok
    # reference: every block with its slack, every row in the QP
    He = np.zeros((n + blocks, n + blocks))
    He[:n, :n] = H
    He[np.arange(n, n + blocks), np.arange(n, n + blocks)] = qp.GN_REGULARISATION
    Aq = np.hstack([A, np.zeros((rows, blocks))])
    soft_rows = np.flatnonzero(slack_of_row >= 0)
    Aq[soft_rows, n + slack_of_row[soft_rows]] = np.where(lower[soft_rows], 1.0, -1.0)
    bu = np.minimum(np.concatenate([bounds, np.full(blocks, 1e30), ubg - g]), 1e30)
    bl = np.maximum(np.concatenate([-bounds, np.zeros(blocks), lbg - g]), -1e30)
    x, _, flag, _ = daqp.solve(He, np.concatenate([grad, weights]), Aq, bu, bl, np.zeros(bu.size, dtype=np.int32))
    assert flag == 1
    np.testing.assert_allclose(dz, x[:n], atol=1e-7)
    assert penalty == pytest.approx(float(weights @ x[n:]), abs=1e-6)


def test_sqp_relaxed__answers_ipopts_relaxed_problem_with_its_cost_and_slack():
    """The SQP's relaxed solution, handed to IPOPT's relaxed problem (states from the roll-out, the SQP's slack):
    IPOPT's cost function gives the SQP's cost and every softened row holds. From IPOPT's optimum the SQP stays
    there (IPOPT's optimum is a solution of the SQP's problem)."""
    ipopt = TendencyPlanner(PlannerConfig(solver="ipopt", tol=1e-10, max_iter_relaxed=300))
    sqp_planner = TendencyPlanner(PlannerConfig(solver="sqp"))
    scene = closing_on_a_slower_car()
    step, guesses = relaxed_step(sqp_planner, scene)
    assert not checks.following_reachable(step, sqp_planner.config)
    relaxed, L = sqp_planner._relaxed, sqp_planner.layout
    assert relaxed.kind == "sqp" and relaxed.relaxed
    attempt = solve(relaxed, L, guesses[0], step.p)
    assert attempt.ok and attempt.iterations <= sqp_planner.config.max_iter_relaxed, attempt.status
    ip_relaxed = ipopt._relaxed
    x_all = np.concatenate([L.convert(attempt.z, step.x0, ip_relaxed.layout), attempt.z[L.nx:]])
    cost, g = (np.asarray(v).ravel() for v in ip_relaxed.merit(x_all, step.p))
    assert float(cost[0]) == pytest.approx(attempt.cost, rel=1e-9)
    assert np.all(g >= ip_relaxed.lbg - 1e-6) and np.all(g <= ip_relaxed.ubg + 1e-6)
    # IPOPT's own optimum (it also steers to shorten the gap, which the Gauss-Newton model cannot see from
    # straight ahead: its plan is the better local solution) is a fixed point of the SQP
    ip_step, ip_guesses = relaxed_step(ipopt, scene)
    best = solve(ip_relaxed, ip_relaxed.layout, ip_guesses[0], ip_step.p)
    assert best.ok and best.cost <= attempt.cost
    again = solve(relaxed, L, ip_relaxed.layout.convert(best.z, step.x0, L), step.p)
    assert again.ok and again.iterations <= 2
    assert again.cost == pytest.approx(best.cost, rel=1e-6)


def test_sqp_relaxed__worst_case_path_answers_within_its_iteration_budget(sqp_planner):
    """Every NLP rung infeasible (closing at 12 m/s on a stopped car 1.5 m ahead, cars alongside): the pre-check
    sees that no plan can keep a stopping gap and the emergency plan brakes at once; without that check the
    relaxed SQP answers within its cap, its plan fails the exact-box check, and the emergency plan brakes. With
    the default every-step stopping rows the nominal pre-check answers first; the rungs after it are exercised
    with the terminal rows."""
    from tendency.perception.scene import LaneMap, Scene

    traffic = np.array([[6.5, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])
    scene = Scene(time=0.0, ego=np.array([0.0, 3.5, 0.0, 12.0]), traffic=traffic, lane_map=LaneMap(),
                  traffic_ids=np.arange(3), ego_control=np.array([12.0, 0.0]))
    sqp_planner.reset()
    result, _ = plan_for(sqp_planner, scene, 0.0)
    assert result.rung == Rung.EMERGENCY and result.iterations == 0
    assert result.failures == ("nominal:stopping distance behind the leader unreachable (pre-check)",)
    sqp_planner = TendencyPlanner(dataclasses.replace(sqp_planner.config, stopping_rows="terminal",
                                                      lead_brake_decel=6.0))
    result, _ = plan_for(sqp_planner, scene, 0.0)
    assert result.rung == Rung.EMERGENCY and np.all(np.isfinite(result.control)) and result.control[0] < 12.0
    assert result.iterations == 0
    assert any(f.startswith("relaxed:stopping gap") and "unreachable (pre-check" in f
               for f in result.failures), result.failures
    loose = TendencyPlanner(dataclasses.replace(sqp_planner.config, relaxed_min_stop_gap=None))
    result, _ = plan_for(loose, scene, 0.0)
    assert result.rung == Rung.EMERGENCY and result.control[0] < 12.0
    assert 0 < result.iterations <= sqp_planner.config.max_iter_relaxed
    assert any(f.startswith("relaxed:") and "box clearance" in f for f in result.failures), result.failures


def test_sqp_ladder__skips_the_retry_after_the_nominal_qp_is_infeasible():
    """The SQP's Infeasible_QP on the nominal rung (inconsistent linearised hard rows) sends the step to the
    relaxed rung without the retry; any other failure still gets the retry."""
    import dataclasses

    class Stub:
        def __init__(self, solver, status=None):
            self.solver, self.status, self.calls = solver, status, 0

        def __call__(self, **kwargs):
            self.calls += 1
            out = self.solver(**kwargs)
            self._stats = dict(self.solver.stats())
            if self.status is not None:
                self._stats.update(return_status=self.status, success=False)
            return out

        def stats(self):
            return self._stats

    for status, retried in (("Infeasible_QP", False), ("Maximum_Iterations_Exceeded", True)):
        planner = TendencyPlanner(PlannerConfig(solver="sqp"))
        planner._nominal = dataclasses.replace(planner._nominal, solver=Stub(planner._nominal.solver, status))
        retry = Stub(planner._retry.solver)
        planner._retry = dataclasses.replace(planner._retry, solver=retry)
        planner.reset()
        result, _ = plan_for(planner, golden_scene(), 0.7)
        assert result.failures[0] == f"nominal:{status}"
        assert retry.calls == (1 if retried else 0)
        assert result.rung == (Rung.RETRY if retried else Rung.RELAXED) and np.all(np.isfinite(result.control))


def test_sqp__stopped_by_its_cap_at_a_point_meeting_every_row_returns_that_point(sqp_planner):
    """A solve capped below its own cap (what is left of a step's budget) stops there; where its point meets every
    hard row it is the answer (``Feasible_At_Iteration_Cap``, a success), elsewhere it is a failure."""
    from tendency.planning.hot_start import hot_starts
    from tendency.planning.sqp import SQP_SUCCESS

    planner, L = sqp_planner, sqp_planner.layout
    planner.reset()
    scene = golden_scene()
    impact = planner.select(scene)
    lt = planner.lane_targets(scene, impact)
    step = planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.7, 3)), impact)
    z0 = hot_starts(planner.config, L, step, lt, None)[0]
    full = solve(planner._nominal, L, z0, step.p)
    assert full.ok and full.iterations > 1
    capped = solve(planner._nominal, L, z0, step.p, max_work=1.5)
    assert capped.iterations == 1 and capped.status == "Feasible_At_Iteration_Cap" and capped.ok
    assert "Feasible_At_Iteration_Cap" in SQP_SUCCESS
    # the point of the worst-case scene's first iteration breaks rows: a cap there is no answer
    from tendency.perception.scene import LaneMap, Scene

    traffic = np.array([[6.5, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])
    worst = Scene(time=0.0, ego=np.array([0.0, 3.5, 0.0, 12.0]), traffic=traffic, lane_map=LaneMap(),
                  traffic_ids=np.arange(3), ego_control=np.array([12.0, 0.0]))
    impact = planner.select(worst)
    lt = planner.lane_targets(worst, impact)
    step = planner.step_data(worst, Objective(lt.target, tendency_lane_weights(0.0, 3)), impact)
    attempt = solve(planner._nominal, L, np.tile([12.0, 0.0], L.Nc), step.p, max_work=1)
    assert not attempt.ok and attempt.status != "Feasible_At_Iteration_Cap"


@pytest.mark.parametrize("budget, reserve", [(16, 6), (4, 2)])
def test_planner__the_rungs_of_a_step_share_its_iteration_budget(budget, reserve):
    """planner.step_iterations bounds the iterations of all NLP rungs of a step together (the step's time, by a
    count): over closed-loop steps of a lane change past a slower car, and on the worst-case scene with the
    terminal rows, where every rung is solved until the budget is spent and the emergency plan answers, saying so."""
    from tendency.perception.scene import LaneMap, Scene

    cfg = PlannerConfig(step_iterations=budget, step_iterations_reserve=reserve)
    planner = TendencyPlanner(cfg)
    planner.reset()
    for k in range(8):
        scene = make_scene([100.0 + 1.0 * k, 3.5, 0.0, 10.0], [[125.0 + 0.8 * k, 3.5, 0, 8.0], [80.0, 0.0, 0, 12.0]])
        result, _ = plan_for(planner, scene, 0.8)
        assert result.iterations <= budget and np.all(np.isfinite(result.control))
    unchecked = TendencyPlanner(dataclasses.replace(cfg, stopping_rows="terminal", lead_brake_decel=6.0,
                                                    relaxed_min_stop_gap=None))
    traffic = np.array([[6.5, 3.5, 0, 0.0], [0.0, 0.0, 0, 12.0], [0.0, 7.0, 0, 12.0]])
    worst = Scene(time=0.0, ego=np.array([0.0, 3.5, 0.0, 12.0]), traffic=traffic, lane_map=LaneMap(),
                  traffic_ids=np.arange(3), ego_control=np.array([12.0, 0.0]))
    unchecked.reset()
    result, _ = plan_for(unchecked, worst, 0.0)
    assert result.rung == Rung.EMERGENCY and result.control[0] < 12.0
    assert result.iterations <= budget
    unbounded = TendencyPlanner(dataclasses.replace(unchecked.config, step_iterations=None))
    unbounded.reset()
    spent = plan_for(unbounded, worst, 0.0)[0].iterations
    if spent > budget:  # the budget is what bounded it: the rung it ran out in, or the one after, says so
        assert any("iteration budget" in f or "At_Iteration_Cap" in f for f in result.failures), result.failures


def test_planner_config__iteration_budget_leaves_the_nominal_rung_some():
    assert PlannerConfig().step_iterations == 16 and PlannerConfig(step_iterations=None).step_iterations is None
    with pytest.raises(ConfigError, match=r"planner.step_iterations_reserve: must be below step_iterations=4, got 4"):
        PlannerConfig(step_iterations=4, step_iterations_reserve=4)


def test_sqp__a_solve_does_no_more_work_than_it_is_given(sqp_planner):
    """``max_work`` (what is left of a step's budget, in nominal iterations) bounds a solve: an iteration and each
    of its QPs count by their cost, the QPs' daqp iterations included. From a guess through the car ahead (the
    linearised rows contradict each other, and the cold elastic QP takes most of the work) every budget bounds
    the work done, and a budget as large as the free solve's work gives the free solve's answer."""
    from tendency.planning.qp import DAQP_ITERATIONS_PER_WORK

    scene = golden_scene()
    impact = sqp_planner.select(scene)
    lt = sqp_planner.lane_targets(scene, impact)
    step = sqp_planner.step_data(scene, Objective(lt.target, tendency_lane_weights(0.7, 3)), impact)
    through = np.tile([13.0, 0.0], sqp_planner.layout.Nc)
    free = solve(sqp_planner._nominal, sqp_planner.layout, through, step.p)
    assert free.ok and free.work > free.iterations  # the elastic QP's daqp iterations
    for budget in (0.5, 2.0, 4.0, free.work - 1.0):
        bounded = solve(sqp_planner._nominal, sqp_planner.layout, through, step.p, max_work=budget)
        # a QP may overrun the budget by one daqp iteration
        assert bounded.work <= budget + 1.0 / DAQP_ITERATIONS_PER_WORK + 1e-9 and bounded.iterations <= budget
        assert bounded.status != "Infeasible_QP"  # running out of budget is no verdict on the rows
    same = solve(sqp_planner._nominal, sqp_planner.layout, through, step.p, max_work=free.work + 1.0)
    assert same.status == free.status and np.array_equal(same.z, free.z)


def test_follower_rows__the_nlp_keeps_the_follower_rule_instead_of_a_second_solve():
    """A faster car 15 m behind in the lane the tendency points at: the follower check turns a plan into that lane
    down. As a check only, the nominal plan enters the lane, is turned down, and the retry solves again in the
    ego's lane; with the rule in the NLP's rows (planner.follower_rows, the default) the nominal plan stays out of
    the lane by itself. A car the rule lets the ego pull in front of (10 m behind, barely faster) does not stop the
    lane change either way."""
    closing = make_scene([100.0, 3.5, 0.0, 10.0], [[85.0, 7.0, 0, 16.0]])
    harmless = make_scene([100.0, 3.5, 0.0, 10.0], [[90.0, 7.0, 0, 12.0]])
    check_only = TendencyPlanner(PlannerConfig(follower_rows=False))
    check_only.reset()
    result, _ = plan_for(check_only, closing, 1.0)
    assert result.rung == Rung.RETRY and "too close ahead of its follower" in result.failures[0]
    rows = TendencyPlanner(PlannerConfig())
    assert rows.config.follower_rows
    rows.reset()
    result, _ = plan_for(rows, closing, 1.0)
    assert result.rung == Rung.NOMINAL and not result.failures
    assert result.states[:, 1].max() < 7.0 - 1.75 - 0.9  # the ego's box never reaches into lane 2
    for planner in (check_only, rows):
        planner.reset()
        result, _ = plan_for(planner, harmless, 1.0)
        assert result.rung == Rung.NOMINAL and result.states[-1, 1] > 6.5
