"""The fast RTI path: the persistent OSQP workspace, the compiled condensing and merit, the
shifted warm start, the counted work. Each is checked against the Drake path or the numpy
reference it replaces."""

import dataclasses

import numpy as np
import pytest
from pydrake.solvers import MathematicalProgram, OsqpSolver, SolverOptions

from drake_dock.config.control import ControlConfig
from drake_dock.control.condensing import condense, condense_reference, constraint_rows
from drake_dock.control.daqp_workspace import DaqpWorkspace
from drake_dock.control.feature_dynamics import (
    augmented_state,
    desired_features_px,
    fiducials_W,
    project_points_px,
    rk4_rollout_fast,
)
from drake_dock.control.mpvs_policy import STATUS_OK, STATUS_SOLVER_FAILED, MpvsPolicy
from drake_dock.control.mpvs_rti import (
    DAQP_TICK_COSTS,
    DEFAULT_TICK_COSTS,
    MpvsRti,
    OcpSolution,
    TickCosts,
    estimated_runtime_s,
    shift_plan,
    shift_steps,
)
from drake_dock.control.ocp import (
    CostEvaluator,
    NonFiniteError,
    OcpData,
    fov_cone,
    fov_cone_rows,
    ocp_cost,
)
from drake_dock.control.osqp_workspace import OsqpWorkspace
from drake_dock.control.supervisor_logic import Phase
from drake_dock.control.synthetic_loop import run_synthetic_docking
from drake_dock.vehicle.dynamics import VehicleParams

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
PARAMS = VehicleParams()
STATION = np.zeros(3)
TIGHT = 1e-7


def _data(x6, w_p=0.4, w_s=0.6, reference=(0.458, 0, 0, 0, 0, 0), fov=True):
    s, Z = project_points_px(fiducials_W(STATION), x6, K)
    return OcpData(
        z0=augmented_state(x6, s, Z),
        reference=np.array(reference, dtype=float),
        s_star=desired_features_px(K),
        w_p=w_p,
        w_s=w_s,
        fov_target_xy=fiducials_W(STATION)[:, :2].mean(axis=0) if fov else None,
    )


def _cfg(**kw):
    """N = 10, and OSQP (the workspace most of these tests are about) unless told otherwise."""
    return dataclasses.replace(ControlConfig(), **{"horizon_steps": 10, "solver": "osqp", **kw})


def _random_qp(rng, n=6):
    """A small QP with every kind of term the workspace supports (two overlapping boxes)."""
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n, "x")
    M = rng.normal(size=(n, n))
    cost = prog.AddQuadraticCost(M @ M.T + np.eye(n), rng.normal(size=n), x).evaluator()
    lin_cost = prog.AddLinearCost(rng.normal(size=3), x[[4, 1, 2]]).evaluator()
    A = rng.normal(size=(3, n))
    A[0, 2] = 0.0
    lin = prog.AddLinearConstraint(A, -np.ones(3), np.ones(3), x).evaluator()
    eq = prog.AddLinearEqualityConstraint(rng.normal(size=(1, 2)), [0.3], x[[5, 0]]).evaluator()
    box1 = prog.AddBoundingBoxConstraint(-0.5, 0.8, x[:4]).evaluator()
    box2 = prog.AddBoundingBoxConstraint(-0.7, 0.4, x[2:5]).evaluator()
    return prog, x, (cost, lin_cost, lin, eq, box1, box2)


def _drake_osqp(prog, x):
    options = SolverOptions()
    for key, value in {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": 1}.items():
        options.SetOption(OsqpSolver.id(), key, value)
    result = OsqpSolver().Solve(prog, None, options)
    assert result.is_success()
    return result.GetSolution(x)


def test_workspace_solves_a_program_like_drakes_osqp_and_follows_its_updates():
    rng = np.random.default_rng(3)
    prog, x, (cost, lin_cost, lin, eq, box1, box2) = _random_qp(rng)
    settings = {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": 1, "verbose": 0}
    ws = OsqpWorkspace(prog, settings)
    assert ws.m == 3 + 1 + 5  # linear rows, the equality, one row per boxed variable
    np.testing.assert_allclose(ws.solve().x, _drake_osqp(prog, x), atol=1e-6)
    for _ in range(3):  # new values in both, same sparsity
        M = rng.normal(size=(6, 6))
        Q, b = M @ M.T + np.eye(6), rng.normal(size=6)
        A = rng.normal(size=(3, 6))
        A[0, 2] = 0.0
        a = rng.normal(size=3)
        lb, ub = -rng.uniform(0.1, 1.0, 3), rng.uniform(0.1, 1.0, 3)
        cost.UpdateCoefficients(Q, b)
        ws.update_quadratic_cost(cost, Q, b)
        lin_cost.UpdateCoefficients(a)
        ws.update_linear_cost(lin_cost, a)
        lin.UpdateCoefficients(A, lb, ub)
        ws.update_linear_constraint(lin, A, lb, ub)
        box2.set_bounds(-np.full(3, 0.6), np.full(3, 0.3))
        ws.set_bounds(box2, -np.full(3, 0.6), np.full(3, 0.3))
        result = ws.solve()
        assert result.success and result.status == "kSolutionFound" and result.iterations > 0
        np.testing.assert_allclose(result.x, _drake_osqp(prog, x), atol=1e-6)


def test_workspace_refuses_numbers_outside_its_structure_or_not_finite():
    rng = np.random.default_rng(4)
    prog, x, (cost, lin_cost, lin, eq, box1, box2) = _random_qp(rng)
    ws = OsqpWorkspace(prog, {"verbose": 0})
    A = lin.GetDenseA().copy()
    A[0, 2] = 1.0  # structurally zero at set-up
    with pytest.raises(ValueError, match="outside the workspace's sparsity"):
        ws.update_linear_constraint(lin, A, -np.ones(3), np.ones(3))
    A[0, 2] = 0.0
    A[1, 1] = np.nan
    with pytest.raises(NonFiniteError):
        ws.update_linear_constraint(lin, A, -np.ones(3), np.ones(3))
    with pytest.raises(NonFiniteError):
        ws.update_quadratic_cost(cost, np.full((6, 6), np.inf), np.zeros(6))
    with pytest.raises(NonFiniteError):
        ws.set_bounds(box1, np.full(4, np.nan), np.ones(4))


def test_a_failed_workspace_update_is_a_failed_solve_not_the_old_solution():
    rng = np.random.default_rng(5)
    prog, x, (cost, *_rest) = _random_qp(rng)
    ws = OsqpWorkspace(prog, {"verbose": 0})
    assert ws.solve().success
    ws.update_quadratic_cost(cost, -10.0 * np.eye(6), np.zeros(6))  # not quasi-definite
    result = ws.solve()
    assert not result.success and result.status == "kInvalidInput"


def test_condensing_equals_the_dense_reference():
    rng = np.random.default_rng(0)
    x6 = np.array([1.6, 0.2, 0.05, -0.03, 0.01, 0.02])
    s, Z = project_points_px(fiducials_W(STATION), x6, K)
    U = rng.uniform(-0.4, 0.4, (25, 4))
    _, Ad, Bd = rk4_rollout_fast(augmented_state(x6, s, Z), U, 0.2, PARAMS, K, True)
    W = rng.uniform(0.0, 10.0, (26, 18))
    E = rng.normal(size=(26, 18))
    GT, H, g = np.zeros((26, 100, 18)), np.zeros((100, 100)), np.zeros(100)
    condense(Ad, Bd, W, E, GT, H, g)
    G, H_ref, g_ref = condense_reference(Ad, Bd, W, E)
    np.testing.assert_array_equal(GT, G.transpose(0, 2, 1))
    np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-12 * np.abs(H_ref).max())
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
    assert np.array_equal(H, H.T)
    dg = rng.normal(size=(26, 3))
    rows = np.zeros((25 * 3 + 26, 100))
    constraint_rows(GT, dg, rows)
    np.testing.assert_allclose(rows[:75], G[1:, 3:6].reshape(75, 100))
    np.testing.assert_allclose(rows[75:], np.einsum("ki,kia->ka", dg, G[:, :3]), atol=1e-12)


def test_compiled_fov_cone_and_cost_equal_the_numpy_ones():
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(0.4, 2, 30), rng.uniform(-0.5, 0.5, 30), rng.normal(size=30)])
    target = np.array([0.1, -0.05])
    g, grad = fov_cone_rows(X, target, 0.4)
    g_ref, grad_ref = fov_cone(X, target, 0.4)
    np.testing.assert_allclose(g, g_ref, atol=1e-14)
    np.testing.assert_allclose(grad, grad_ref, atol=1e-14)
    cfg = ControlConfig()
    for fov in (True, False):
        data = _data(np.array([1.2, 0.1, 0.3, 0.0, 0.0, 0.0]), fov=fov)
        U = rng.uniform(-1, 1, (25, 4))
        Z = rk4_rollout_fast(data.z0, U, 0.2, PARAMS, K, jacobians=False)
        zeta_ref = np.zeros(26)
        if fov:
            zeta_ref = np.maximum(fov_cone(Z[:, :6], data.fov_target_xy, np.radians(25.0))[0], 0)
            assert zeta_ref.max() > 0  # the slacks are exercised
        J, zeta = CostEvaluator(data, cfg)(Z, U)
        np.testing.assert_allclose(zeta, zeta_ref, atol=1e-14)
        assert J == pytest.approx(ocp_cost(Z, U, zeta_ref, data, cfg), rel=1e-12)


def test_fast_path_equals_the_drake_path_on_one_tick():
    """Same QP (built from the same MathematicalProgram), same solution: the workspace against
    Drake's OSQP and against Clarabel, cold, with the FOV cone on and off."""
    cfg = _cfg(qp_tolerance=TIGHT)
    fast = MpvsRti(cfg, PARAMS, K)
    assert fast.interface == "workspace"
    drake_osqp = MpvsRti(cfg, PARAMS, K, interface="drake")
    clarabel = MpvsRti(cfg, PARAMS, K, solver="clarabel")
    rng = np.random.default_rng(2)
    for fov in (True, False):
        data = _data(np.array([1.5, 0.2, np.radians(10.0), -0.02, 0.01, 0.0]), fov=fov)
        U = np.clip(rng.normal(0.0, 0.3, (10, 4)), -1, 1)
        a = fast.solve(data, U)
        b = drake_osqp.solve(data, U)
        c = clarabel.solve(data, U)
        for other in (b, c):
            assert a.success and other.success and a.solver_status == other.solver_status
            # 1e-4 of the command range [-1, 1]: measured 1e-5 (Drake's OSQP, which starts from
            # its default rho) and 5e-5 (Clarabel's own tolerances).
            np.testing.assert_allclose(a.U, other.U, atol=1e-4)
            np.testing.assert_allclose(a.Z, other.Z, atol=1e-3)
            assert a.cost == pytest.approx(other.cost, rel=1e-6)
        assert a.qp_iterations > 0 and b.qp_iterations > 0 and c.qp_iterations > 0


def test_the_program_holds_what_the_workspace_solves():
    """After a fast-path update, the numbers written into the MathematicalProgram solve (with
    Drake's OSQP) to the workspace's QP solution."""
    cfg = _cfg(qp_tolerance=TIGHT)
    rti = MpvsRti(cfg, PARAMS, K)
    data = _data(np.array([1.3, -0.1, np.radians(-6.0), 0.0, 0.02, 0.01]))
    U = np.full((10, 4), 0.1)
    rti.update_qp(data, U)
    ours = rti.workspace.solve()
    rti.write_program()
    theirs = _drake_osqp(rti.prog, rti.vars)
    np.testing.assert_allclose(ours.x, theirs, atol=1e-5)


def test_fast_path_follows_the_drake_path_through_a_closed_loop():
    """Every tick of a warm-started closed loop (the fast path drives), solved again by the
    Drake path from the same data and guess: the same plan within the tolerance. Then, at the
    default tolerance, both dock alike."""
    cfg = dataclasses.replace(ControlConfig(), qp_tolerance=1e-6, solver="osqp")
    fast = MpvsRti(cfg, PARAMS, K)
    drake = MpvsRti(cfg, PARAMS, K, interface="drake")
    worst = []

    class Both:
        def solve(self, data, U_guess):
            a = fast.solve(data, U_guess)
            b = drake.solve(data, U_guess)
            assert a.success and b.success
            worst.append(np.abs(a.U - b.U).max())
            return a

    policy = MpvsPolicy(cfg, PARAMS, K, solver=Both())
    run_synthetic_docking("softmax", control=cfg, policy=policy, max_time_s=8.0)
    assert len(worst) > 100 and max(worst) < 1e-3, max(worst)
    durations = []
    for interface in ("workspace", "drake"):
        cfg = dataclasses.replace(ControlConfig(), solver="osqp")
        policy = MpvsPolicy(cfg, PARAMS, K, solver=MpvsRti(cfg, PARAMS, K, interface=interface))
        result = run_synthetic_docking("softmax", control=cfg, policy=policy, max_time_s=60.0)
        assert result.success
        durations.append(result.docking_duration_s)
    assert abs(durations[0] - durations[1]) <= 2 * ControlConfig().period_s + 1e-9


def test_the_shifted_warm_start_saves_iterations_and_results_are_deterministic():
    cfg = _cfg()
    data = _data(np.array([1.4, 0.1, np.radians(5.0), -0.03, 0.0, 0.0]))

    def run(warm: bool):
        rti = MpvsRti(cfg, PARAMS, K)
        U, out = np.zeros((10, 4)), []
        for _ in range(8):
            if not warm:
                rti._warm = None
            sol = rti.solve(data, U)
            out.append(sol)
            U = shift_plan(sol.U, cfg.period_s, cfg.horizon_step_s)
        return out

    warm, again, cold = run(True), run(True), run(False)
    assert sum(s.qp_iterations for s in warm[1:]) < sum(s.qp_iterations for s in cold[1:])
    for a, b in zip(warm, again, strict=True):  # no wall clock in any decision
        np.testing.assert_array_equal(a.U, b.U)
        assert (a.qp_iterations, a.qp_rho_updates, a.rollouts) == (
            b.qp_iterations,
            b.qp_rho_updates,
            b.rollouts,
        )


def test_shift_steps_generalises_shift_plan():
    X = np.arange(6, dtype=float)
    np.testing.assert_allclose(shift_steps(X, 0.1, 0.2), [0.5, 1.5, 2.5, 3.5, 4.5, 5.0])
    U = np.random.default_rng(0).normal(size=(5, 4))
    np.testing.assert_array_equal(shift_steps(U, 0.3, 0.2), shift_plan(U, 0.3, 0.2))


def test_counted_work_and_the_runtime_estimate():
    cfg = _cfg()
    rti = MpvsRti(cfg, PARAMS, K)
    sol = rti.solve(_data(np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0])), np.zeros((10, 4)))
    assert sol.success and sol.qp_iterations > 0 and 1 <= sol.rollouts <= 5
    t = estimated_runtime_s(sol)
    assert t > DEFAULT_TICK_COSTS.tick_s
    more = dataclasses.replace(
        sol, qp_iterations=sol.qp_iterations + 100, rollouts=sol.rollouts + 1
    )
    assert estimated_runtime_s(more) == pytest.approx(
        t + 100 * DEFAULT_TICK_COSTS.qp_iteration_s + DEFAULT_TICK_COSTS.rollout_s
    )
    unit = TickCosts(tick_s=0.0, qp_iteration_s=1.0, rho_update_s=0.0, rollout_s=0.0)
    assert estimated_runtime_s(sol, unit) == sol.qp_iterations
    assert OcpSolution(sol.U, sol.Z, sol.zeta, True, 0.0, 0.0, 0.0).qp_iterations == 0


def test_a_failed_workspace_solve_is_reported_as_on_the_drake_path():
    cfg = _cfg(qp_max_iterations=1, qp_tolerance=1e-9)
    data = _data(np.array([1.5, 0.2, 0.1, 0.0, 0.0, 0.0]))
    U = np.zeros((10, 4))
    fast = MpvsRti(cfg, PARAMS, K).solve(data, U)
    drake = MpvsRti(cfg, PARAMS, K, interface="drake").solve(data, U)
    for sol in (fast, drake):
        assert not sol.success and sol.solver_status == "kIterationLimit"
        np.testing.assert_array_equal(sol.U, U)  # the guess held
        assert np.all(np.isfinite(sol.Z)) and sol.rollouts == 1
    x6 = np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    s, Z = project_points_px(fiducials_W(STATION), x6, K)
    args = (x6, STATION, s.reshape(-1), Z, np.ones(4, bool), [1.0, 0.0], np.zeros(6), Phase.ALIGN)
    assert MpvsPolicy(cfg, PARAMS, K).step(0.0, *args).status == STATUS_SOLVER_FAILED
    assert MpvsPolicy(_cfg(), PARAMS, K).step(0.0, *args).status == STATUS_OK


def test_interface_choices_are_checked():
    with pytest.raises(ValueError, match="no persistent workspace for clarabel"):
        MpvsRti(_cfg(), PARAMS, K, solver="clarabel", interface="workspace")
    with pytest.raises(ValueError, match="unknown interface"):
        MpvsRti(_cfg(), PARAMS, K, interface="cvxpy")
    assert MpvsRti(_cfg(solver="clarabel"), PARAMS, K).interface == "drake"
    assert MpvsRti(_cfg(solver="daqp"), PARAMS, K).interface == "workspace"
    with pytest.raises(ValueError, match="not a Drake solver"):
        MpvsRti(_cfg(), PARAMS, K, solver="daqp", interface="drake")


def test_daqp_workspace_solves_a_program_like_drakes_osqp_with_osqps_duals():
    """The dense active-set workspace on the random program (linear rows, an equality, two
    overlapping boxes, an unboxed variable) and its updates: the primal of Drake's OSQP at a
    tight tolerance, and the dual in the OSQP workspace's layout and signs; warm-started from
    that dual it needs no more iterations than cold."""
    rng = np.random.default_rng(5)
    prog, x, (cost, lin_cost, lin, eq, box1, box2) = _random_qp(rng)
    tight = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": 1, "verbose": 0}
    osqp_ws = OsqpWorkspace(prog, tight)
    daqp_ws = DaqpWorkspace(prog, {"primal_tol": 1e-9})
    assert (daqp_ws.m, daqp_ws.n) == (osqp_ws.m, osqp_ws.n)
    for _ in range(4):
        ours, theirs = daqp_ws.solve(), osqp_ws.solve()
        assert ours.success and ours.status == "kSolutionFound"
        np.testing.assert_allclose(ours.x, _drake_osqp(prog, x), atol=1e-6)
        np.testing.assert_allclose(ours.y, theirs.y, atol=1e-5)
        assert np.any(np.abs(ours.y) > 1e-3), "some constraint must be active"
        warm = daqp_ws.solve(y0=ours.y)
        np.testing.assert_allclose(warm.x, ours.x, atol=1e-9)
        assert warm.iterations <= ours.iterations
        M = rng.normal(size=(6, 6))
        Q, b = M @ M.T + np.eye(6), rng.normal(size=6)
        for ws in (osqp_ws, daqp_ws):
            ws.update_quadratic_cost(cost, Q, b)
            ws.set_bounds(box2, -np.full(3, 0.6), np.full(3, 0.3))
        cost.UpdateCoefficients(Q, b)
        box2.set_bounds(-np.full(3, 0.6), np.full(3, 0.3))


def test_daqp_rti_equals_the_drake_path_and_docks_with_bounded_iterations():
    """The RTI with solver daqp: one tick equals Drake's OSQP at a tight tolerance (cold, FOV
    cone on); through a closed loop every tick succeeds, the warm-started active set changes
    in a few iterations, and the robot docks about as the OSQP workspace docks it."""
    cfg = _cfg(qp_tolerance=TIGHT)
    daqp_rti = MpvsRti(cfg, PARAMS, K, solver="daqp")
    drake_osqp = MpvsRti(cfg, PARAMS, K, interface="drake")
    data = _data(np.array([1.5, 0.2, np.radians(10.0), -0.02, 0.01, 0.0]))
    U = np.clip(np.random.default_rng(2).normal(0.0, 0.3, (10, 4)), -1, 1)
    a, b = daqp_rti.solve(data, U), drake_osqp.solve(data, U)
    assert a.success and b.success and a.solver_status == b.solver_status
    np.testing.assert_allclose(a.U, b.U, atol=1e-4)
    assert a.cost == pytest.approx(b.cost, rel=1e-6)
    assert a.tick_costs is DAQP_TICK_COSTS
    durations, iterations = [], []
    for solver in ("daqp", "osqp"):
        cfg = dataclasses.replace(ControlConfig(), solver=solver)
        rti = MpvsRti(cfg, PARAMS, K)
        solve = rti.solve

        def counted(data, U_guess, solve=solve, solver=solver):
            sol = solve(data, U_guess)
            assert sol.success
            if solver == "daqp":
                iterations.append(sol.qp_iterations)
            return sol

        rti.solve = counted
        policy = MpvsPolicy(cfg, PARAMS, K, solver=rti)
        result = run_synthetic_docking("softmax", control=cfg, policy=policy, max_time_s=60.0)
        assert result.success
        durations.append(result.docking_duration_s)
    assert np.median(iterations) <= 3 and max(iterations) <= 60
    assert abs(durations[0] - durations[1]) <= 1.0
