"""Real-time iteration (SQP-RTI, like the thesis's acados solver) of the MPVS OCP (5.18)-(5.19).

Each tick: roll the augmented model (RK4, features (5.11)) out from the measured state along the
shifted previous plan, linearise it with analytic Jacobians (A_k, B_k), condense the dynamics
(z_k = zbar_k + G_k du; :mod:`drake_dock.control.condensing`, compiled, into arrays allocated
once), and solve ONE quadratic program in the command increments du and the FOV slacks zeta,
then a backtracking line search on the nonlinear cost.

The QP is a ``pydrake.solvers.MathematicalProgram`` built once; its initial coefficients carry
its structure (which entries can ever be non-zero: G_k is causal). Two interfaces solve it:

* ``"workspace"`` (the default with OSQP): :class:`drake_dock.control.osqp_workspace.OsqpWorkspace`
  reads the program's structure once and sets up one OSQP solver; every tick only its values
  change (P, q, A, l, u; the sparsity never does), warm-started primal and dual from the previous
  solution shifted like the plan. OSQP's rho, adapted over the previous solves, carries over.
* ``"drake"``: the numbers are written into the program (``QuadraticCost.UpdateCoefficients``,
  ``LinearConstraint.UpdateCoefficients``, ``BoundingBoxConstraint.set_bounds``) and Drake's
  solver solves it, set up again at every call: OSQP, Clarabel, SNOPT or Ipopt. It is the
  reference the workspace is tested against (same QP, same solution within the tolerance).

Every number bound for a solver is checked first (:func:`ocp.require_finite`); a failed solve is
reported as ``OcpSolution.success`` False with Drake's ``SolutionResult`` name in
``solver_status`` on both interfaces. Nothing depends on wall-clock time: OSQP's rho adaptation
runs on an iteration interval, its time limit is off. The counted work of a tick
(``qp_iterations``, ``qp_rho_updates``, ``rollouts``) turns into seconds with
:func:`estimated_runtime_s`: what a simulation charges instead of the machine's wall clock.

Condensed QP (nv = 4N + N + 1 variables):
    min  sum_k |zbar_k + G_k du - r_k|^2_{W_k} + |ubar + du|^2_R + sigma(zeta)          (5.19)
    s.t. lo - ubar <= du <= hi - ubar,  zeta >= 0,   (lo, hi = -1, 1 but around a failed thruster)
         |vbar_k + G^v_k du| <= v_max,                      k = 1..N   (velocity limits)
         g(xbar_k) + dg_k G^p_k du - zeta_k <= 0,           k = 0..N   (FOV cone (5.5)-(5.6))
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    IpoptSolver,
    MathematicalProgram,
    OsqpSolver,
    SnoptSolver,
    SolverOptions,
)

from drake_dock.config.control import ControlConfig
from drake_dock.control.condensing import condense, constraint_rows
from drake_dock.control.daqp_workspace import DaqpWorkspace
from drake_dock.control.feature_dynamics import NU, NZ, rk4_rollout_fast
from drake_dock.control.ocp import (
    CostEvaluator,
    OcpData,
    fov_cone_rows,
    ocp_weight_diagonals,
    require_finite,
    require_not_nan,
    stage_errors,
    velocity_limits,
)
from drake_dock.control.osqp_workspace import DETERMINISTIC_SETTINGS, OsqpWorkspace
from drake_dock.vehicle.dynamics import VehicleParams

SOLVERS = {
    "osqp": OsqpSolver,
    "clarabel": ClarabelSolver,
    "snopt": SnoptSolver,
    "ipopt": IpoptSolver,
}
# Solvers with a persistent workspace (set up once, then only given new values): OSQP (sparse
# ADMM) and DAQP (dense dual active set; not a Drake solver, so only through its workspace).
WORKSPACES = {"osqp": OsqpWorkspace, "daqp": DaqpWorkspace}
# How the QP reaches its solver: a persistent workspace, or Drake's Solve on the program.
INTERFACES = ("workspace", "drake")
# OSQP settings of both interfaces beside the configured tolerance and iteration limit. Termination
# is checked every 5 iterations (the default 25 wastes up to 24 iterations of a warm-started solve
# that is done early; a check costs about one iteration); rho adapts every 50 iterations.
OSQP_SETTINGS = {
    "polishing": 0,  # the RTI step needs no polished QP
    "verbose": 0,
    "check_termination": 5,
    "adaptive_rho_interval": 50,
    **DETERMINISTIC_SETTINGS,
}
# DAQP's settings beside the iteration limit: its default primal feasibility tolerance (an
# active-set solution is exact up to it, where OSQP's is within its eps of 1e-3).
DAQP_SETTINGS = {"primal_tol": 1e-6}
# A plan is the shifted previous one if they agree to this much (commands are in [-1, 1]).
_SHIFT_MATCH = 1e-9


def make_solver(name: str):
    """A Drake solver instance by name (osqp, clarabel, snopt, ipopt); raises if unavailable."""
    try:
        solver = SOLVERS[name]()
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; choose one of {sorted(SOLVERS)}") from None
    if not solver.available() or not solver.enabled():
        raise RuntimeError(f"solver {name} is not available in this Drake build")
    return solver


def shift_steps(X: np.ndarray, shift_s: float, dt: float) -> np.ndarray:
    """Per-step values X (leading axis: steps of dt) advanced by shift_s: step k gets the value at
    t_k + shift_s, interpolated linearly between neighbouring steps (the last one repeats)."""
    X = np.asarray(X, dtype=float)
    N = X.shape[0]
    t = np.arange(N) * dt + shift_s
    i0 = np.clip(np.floor(t / dt + 1e-9).astype(int), 0, N - 1)
    i1 = np.clip(i0 + 1, 0, N - 1)
    a = np.clip(t / dt - i0, 0.0, 1.0).reshape((N,) + (1,) * (X.ndim - 1))
    return (1.0 - a) * X[i0] + a * X[i1]


def shift_plan(U: np.ndarray, shift_s: float, dt: float) -> np.ndarray:
    """The plan U (N, 4) (ZOH steps of dt) advanced by shift_s (:func:`shift_steps`)."""
    return shift_steps(U, shift_s, dt)


@dataclass
class OcpSolution:
    """Result of one solve."""

    U: np.ndarray  # (N, 4) commands, in [-1, 1]
    Z: np.ndarray  # (N+1, 18) nonlinear prediction of the plan
    zeta: np.ndarray  # (N+1,) FOV slacks
    success: bool
    solve_time_ms: float  # wall time of the whole tick (linearise + update + solve)
    qp_time_ms: float  # wall time of the solver call only
    cost: float
    solver_status: str = ""
    # Counted work (see estimated_runtime_s). Iterations of the QP solver (OSQP: ADMM iterations,
    # Clarabel: interior-point iterations; 0 where the solver reports none: SNOPT, Ipopt).
    qp_iterations: int = 0
    # OSQP rho adaptations in the persistent workspace (each refactorises the KKT matrix).
    qp_rho_updates: int = 0
    # Nonlinear rollouts (RK4 without Jacobians) after the linearisation: the line search's
    # trial plans, or the prediction of the held plan when the QP failed.
    rollouts: int = 0
    # What one unit of that work costs for this solver (None: nothing counted, e.g. SNOPT).
    tick_costs: TickCosts | None = None


@dataclass(frozen=True)
class TickCosts:
    """Per-unit costs [s] of an RTI tick's counted work (see :func:`estimated_runtime_s`)."""

    tick_s: float  # linearisation, condensing, QP update and factorisation: once per tick
    qp_iteration_s: float
    rho_update_s: float
    rollout_s: float


# Fitted by ``scripts/bench_mpvs.py --calibrate`` to the thread CPU time of 1026 ticks (three
# episodes of the synthetic closed loop from the default start, persistent OSQP workspace,
# N = 25), niced, on the 2-core development machine at load ~2.7: the fit's estimate was
# 0.82-1.04 times the CPU time (5-95 %, median 1.02). CPU rather than wall time: a loaded machine
# stretches wall time by whatever else runs (fits under load 7 came out up to 25 % higher). A rho
# update is a numeric refactorisation of the KKT matrix (as every tick's update does once, inside
# tick_s). Other horizons and interfaces scale otherwise.
DEFAULT_TICK_COSTS = TickCosts(
    tick_s=1.75e-3,
    qp_iteration_s=2.8e-5,
    rho_update_s=3.6e-4,
    rollout_s=6.0e-5,
)


# DAQP's per-unit costs (persistent dense workspace, N = 25): the factorisation of H is once per
# tick, in tick_s; an iteration is one rank-one update of the active set's LDL'. Fitted on the
# quiet machine (``scripts/bench_mpvs.py --calibrate --solver daqp``, 3 episodes, 1173 ticks,
# load < 0.4), the median of three fits (tick_s 1.91-2.04e-3, qp_iteration_s 0.88-1.22e-5,
# rollout_s 7.95-9.03e-5); the estimate was 0.95-1.04 times the CPU time (5-95 %, median 1.00).
DAQP_TICK_COSTS = TickCosts(
    tick_s=1.92e-3,
    qp_iteration_s=1.09e-5,
    rho_update_s=0.0,
    rollout_s=8.0e-5,
)
# Each solver's costs (others: OSQP's).
TICK_COSTS = {"osqp": DEFAULT_TICK_COSTS, "daqp": DAQP_TICK_COSTS}


def estimated_runtime_s(solution: OcpSolution, costs: TickCosts | None = None) -> float:
    """Seconds the counted work of an RTI tick costs at ``costs`` per unit (default: the
    solution's solver's, else OSQP's): what a simulation charges for a control update instead of
    its wall-clock time (machine- and load-dependent)."""
    costs = costs or solution.tick_costs or DEFAULT_TICK_COSTS
    return (
        costs.tick_s
        + costs.qp_iteration_s * solution.qp_iterations
        + costs.rho_update_s * solution.qp_rho_updates
        + costs.rollout_s * solution.rollouts
    )


def _iterations(result) -> int:
    """Iterations a Drake solver reports (OSQP, Clarabel), else 0."""
    details = result.get_solver_details()
    for name in ("iter", "iterations"):
        if hasattr(details, name):
            return int(getattr(details, name))
    return 0


class MpvsRti:
    """The RTI solver of (5.18)-(5.19). Build once, call :meth:`solve` every tick.

    ``solver``: osqp, clarabel, snopt or ipopt (default ``cfg.solver``); ``interface``:
    ``"workspace"`` (persistent OSQP; the default for osqp) or ``"drake"`` (Drake's Solve; the
    only one for the other solvers).
    """

    def __init__(
        self,
        cfg: ControlConfig,
        vehicle: VehicleParams,
        K: np.ndarray,
        solver: str | None = None,
        interface: str | None = None,
    ):
        self.cfg = cfg
        self.vehicle = vehicle
        self.K = np.asarray(K, dtype=float)
        self.N = int(cfg.horizon_steps)
        self.dt = float(cfg.horizon_step_s)
        N = self.N
        self.nu = NU * N
        self.nv = self.nu + N + 1
        self.solver_name = solver or cfg.solver
        if self.solver_name not in {**SOLVERS, **WORKSPACES}:
            known = sorted({*SOLVERS, *WORKSPACES})
            raise ValueError(f"unknown solver {self.solver_name!r}; choose one of {known}")
        default = "workspace" if self.solver_name in WORKSPACES else "drake"
        self.interface = interface or default
        if self.interface not in INTERFACES:
            raise ValueError(f"unknown interface {self.interface!r}; choose one of {INTERFACES}")
        if self.interface == "workspace" and self.solver_name not in WORKSPACES:
            raise ValueError(f"no persistent workspace for {self.solver_name} (only drake)")
        if self.interface == "drake" and self.solver_name not in SOLVERS:
            raise ValueError(f"{self.solver_name} is not a Drake solver (interface workspace)")
        self.tick_costs = TICK_COSTS.get(self.solver_name, DEFAULT_TICK_COSTS)
        self.osqp_settings = {
            "eps_abs": float(cfg.qp_tolerance),
            "eps_rel": float(cfg.qp_tolerance),
            "max_iter": int(cfg.qp_max_iterations),
            **OSQP_SETTINGS,
        }
        self.daqp_settings = {**DAQP_SETTINGS, "iter_limit": int(cfg.qp_max_iterations)}
        self.options = SolverOptions()
        self.solver = None
        if self.interface == "drake":
            self.solver = make_solver(self.solver_name)
            if self.solver_name == "osqp":
                for key, value in self.osqp_settings.items():
                    self.options.SetOption(OsqpSolver.id(), key, value)
        # --- the QP, built once, its structure in its initial coefficients --------------------
        nu, nv = self.nu, self.nv
        self.n_rows = 3 * N + N + 1
        Q0 = np.zeros((nv, nv))
        Q0[:nu, :nu] = 1.0 + nu * np.eye(nu)  # dense Gauss-Newton block (positive definite)
        Q0[nu:, nu:] = np.eye(N + 1)
        A0 = np.zeros((self.n_rows, nv))
        for k in range(N + 1):  # z_k depends on du_0 .. du_{k-1} only
            if k > 0:
                A0[3 * (k - 1) : 3 * k, : NU * k] = 1.0
            A0[3 * N + k, : NU * k] = 1.0
            A0[3 * N + k, nu + k] = -1.0
        prog = MathematicalProgram()
        self.du = prog.NewContinuousVariables(nu, "du")
        self.zeta = prog.NewContinuousVariables(N + 1, "zeta")
        self.vars = np.concatenate([self.du, self.zeta])
        self.cost = prog.AddQuadraticCost(Q0, np.zeros(nv), self.vars, is_convex=True).evaluator()
        self.du_bounds = prog.AddBoundingBoxConstraint(
            -np.ones(nu), np.ones(nu), self.du
        ).evaluator()
        self.zeta_bounds = prog.AddBoundingBoxConstraint(
            np.zeros(N + 1), np.full(N + 1, np.inf), self.zeta
        ).evaluator()
        self.lin = prog.AddLinearConstraint(
            A0, np.full(self.n_rows, -np.inf), np.full(self.n_rows, np.inf), self.vars
        ).evaluator()
        self.prog = prog
        self.workspace = None
        if self.interface == "workspace":
            settings = self.osqp_settings if self.solver_name == "osqp" else self.daqp_settings
            self.workspace = WORKSPACES[self.solver_name](prog, settings)
            self._rows_lin = self.workspace.linear_rows(self.lin)
            self._rows_du = self.workspace.box_rows(self.du_bounds)
            self._rows_zeta = self.workspace.box_rows(self.zeta_bounds)
            self._shift = self._shift_maps()
        F, m = vehicle.max_thrust_n, vehicle.mass_kg
        self.max_accel = np.array(
            [2 * F / m, 2 * F / m, 4 * F * vehicle.lever_arm_m / vehicle.inertia_kg_m2[2]]
        )
        self.R = np.tile(np.asarray(cfg.r_diag, dtype=float), N)
        self.step_sizes = (1.0, 0.5, 0.25, 0.125)
        self.last_step_size = 1.0
        # --- arrays of the tick, allocated once ---------------------------------------------
        self._W = np.zeros((N + 1, NZ))
        self._GT = np.zeros((N + 1, nu, NZ))
        self._H = np.zeros((nu, nu))
        self._g = np.zeros(nu)
        self._Q = np.zeros((nv, nv))
        self._Q[nu:, nu:] = np.eye(N + 1) * cfg.fov_slack_quadratic
        self._b = np.zeros(nv)
        self._b[nu:] = cfg.fov_slack_linear
        self._A = A0.copy()
        self._A[:, :nu] = 0.0
        self._dg = np.zeros((N + 1, 3))
        self._lb = np.full(self.n_rows, -np.inf)
        self._ub = np.full(self.n_rows, np.inf)
        self._times = np.arange(1, N + 1) * self.dt
        self._diag = np.arange(nu)
        # (U out, [U of the QP step, zeta], y) of the last successful workspace solve.
        self._warm = None
        self._warm_up()

    def _warm_up(self):
        """One throw-away solve so one-time costs (JIT, solver set-up) are not in the first tick."""
        z0 = np.zeros(NZ)
        z0[0] = 1.0
        z0[6:14] = np.tile([self.K[0, 2], self.K[1, 2]], 4)
        z0[14:] = 1.0
        # With a FOV target, so that every compiled function is compiled (or loaded) here.
        data = OcpData(
            z0=z0, reference=np.zeros(6), s_star=z0[6:14].copy(), fov_target_xy=np.zeros(2)
        )
        self.solve(data, np.zeros((self.N, NU)))
        self._warm = None

    # ------------------------------------------------------------------------------------------
    def linearize(self, z0: np.ndarray, U_guess: np.ndarray):
        """Rollout zbar (N+1, 18) and condensed sensitivities G (N+1, 18, 4N) of the guess."""
        Zb, Ad, Bd = rk4_rollout_fast(
            z0, U_guess, self.dt, self.vehicle, self.K, self.cfg.propagate_depths, jacobians=True
        )
        zero = np.zeros((self.N + 1, NZ))
        condense(Ad, Bd, zero, zero, self._GT, self._H, self._g)
        return Zb, self._GT.transpose(0, 2, 1).copy()

    def update_qp(self, data: OcpData, U_guess: np.ndarray) -> np.ndarray:
        """Linearise along U_guess and write the QP's numbers into the interface; returns the
        rollout zbar (N+1, 18) of U_guess."""
        cfg, N, nu = self.cfg, self.N, self.nu
        ta = time.perf_counter()
        require_finite("the OCP's initial state z0", data.z0)
        ubar = self._ubar = U_guess.reshape(-1)
        lower, upper = data.command_bounds(self.N)
        self._u_lower, self._u_upper = lower.reshape(-1), upper.reshape(-1)
        require_finite("the linearisation point (shifted plan)", ubar)
        Zb, Ad, Bd = rk4_rollout_fast(
            data.z0, U_guess, self.dt, self.vehicle, self.K, cfg.propagate_depths, jacobians=True
        )
        require_finite(
            "the linearisation (rollout and sensitivities of the shifted plan)", Zb, Ad, Bd
        )
        stage, terminal = self._weights = ocp_weight_diagonals(cfg, data)
        W = self._W
        W[:] = stage
        W[-1] = terminal
        E = stage_errors(Zb, data)
        condense(Ad, Bd, W, E, self._GT, self._H, self._g)
        self.last_linearize_ms = (time.perf_counter() - ta) * 1e3
        # Cost: 0.5 du' 2(H + R) du + 2(g + R ubar)' du, slacks' 0.5 Z zeta^2 + z zeta (fixed).
        Q, b = self._Q, self._b
        np.multiply(self._H, 2.0, out=Q[:nu, :nu])
        Q[self._diag, self._diag] += 2.0 * self.R
        b[:nu] = 2.0 * (self._g + self.R * ubar)
        require_finite("the QP cost (Hessian and gradient)", Q, b)
        # Linear rows: velocity limits k = 1..N, then FOV k = 0..N.
        vlim = velocity_limits(cfg, data.z0[3:6], self._times, self.max_accel, data.max_speed)
        vb = Zb[1:, 3:6].reshape(-1)
        lb, ub = self._lb, self._ub
        lb[: 3 * N] = -vlim.reshape(-1) - vb
        ub[: 3 * N] = vlim.reshape(-1) - vb
        if data.fov_target_xy is not None:
            gk, _ = fov_cone_rows(
                Zb, data.fov_target_xy, np.radians(cfg.fov_half_angle_deg), grad=self._dg
            )
            ub[3 * N :] = -gk
        else:
            self._dg[:] = 0.0
            ub[3 * N :] = np.inf
        constraint_rows(self._GT, self._dg, self._A)
        require_finite("the QP constraint matrix (velocity and FOV rows)", self._A)
        require_not_nan("the QP constraint bounds", lb, ub)
        if self.workspace is not None:
            self.workspace.update_quadratic_cost(self.cost, Q, b)
            self.workspace.set_bounds(self.du_bounds, self._u_lower - ubar, self._u_upper - ubar)
            self.workspace.update_linear_constraint(self.lin, self._A, lb, ub)
        else:
            self.write_program()
        return Zb

    def write_program(self) -> None:
        """Write the QP numbers of the last :meth:`update_qp` into the MathematicalProgram (what
        the Drake interface solves; with the workspace, to inspect the program or solve it with
        Drake)."""
        self.cost.UpdateCoefficients(self._Q, self._b, 0.0, is_convex=True)
        self.du_bounds.set_bounds(self._u_lower - self._ubar, self._u_upper - self._ubar)
        self.lin.UpdateCoefficients(self._A, self._lb, self._ub)

    # ------------------------------------------------------------------------------------------
    def _shift_maps(self):
        """Linear maps of one control period's shift (:func:`shift_steps`) on the QP's primal
        vector [du, zeta] and on the workspace's dual vector (rows per step: velocity k = 1..N,
        FOV k = 0..N, the command and slack bounds), built once."""
        N, nu, nv, s, dt = self.N, self.nu, self.nv, self.cfg.period_s, self.dt
        S_N = shift_steps(np.eye(N), s, dt)
        S_N1 = shift_steps(np.eye(N + 1), s, dt)
        X = np.zeros((nv, nv))
        X[:nu, :nu] = np.kron(S_N, np.eye(NU))
        X[nu:, nu:] = S_N1
        m = self.workspace.m
        Y = np.zeros((m, m))
        lin = np.arange(self._rows_lin.start, self._rows_lin.stop)
        for rows, S in (
            (lin[: 3 * N], np.kron(S_N, np.eye(3))),
            (lin[3 * N :], S_N1),
            (self._rows_du, np.kron(S_N, np.eye(NU))),
            (self._rows_zeta, S_N1),
        ):
            Y[np.ix_(rows, rows)] = S
        return S_N, X, Y

    def _warm_start(self, U_guess: np.ndarray):
        """Primal and dual start of the workspace (None: zeros). If U_guess is the previous plan
        held (shift 0) or shifted by one control period, the previous solution shifted like the
        plan; otherwise (another shift, a reset) the previous dual alone, unshifted: which limits
        are active changes slowly (measured: as few iterations as the shifted start), whereas an
        unshifted primal start costs iterations."""
        if self._warm is None:
            return None, None
        U_out, x_plan, y = self._warm
        S_N, X, Y = self._shift
        if np.max(np.abs(U_out - U_guess)) <= _SHIFT_MATCH:
            x0, y0 = x_plan.copy(), y.copy()
        elif np.max(np.abs(S_N @ U_out - U_guess)) <= _SHIFT_MATCH:
            x0, y0 = X @ x_plan, Y @ y
        else:
            return None, y.copy()
        ubar = U_guess.reshape(-1)
        nu = self.nu
        # [U of the QP step, zeta] shifted, as an increment on the new linearisation point.
        x0[:nu] = np.clip(x0[:nu] - ubar, self._u_lower - ubar, self._u_upper - ubar)
        np.maximum(x0[nu:], 0.0, out=x0[nu:])
        return x0, y0

    def _rollout(self, data: OcpData, U: np.ndarray) -> np.ndarray:
        self.rollouts += 1
        return rk4_rollout_fast(
            data.z0, U, self.dt, self.vehicle, self.K, self.cfg.propagate_depths, jacobians=False
        )

    def _cost(self, U: np.ndarray, Z: np.ndarray):
        """(J, zeta) of the tick's instance (self._evaluate, set in solve)."""
        if not np.all(np.isfinite(Z)):
            return np.inf, np.zeros(Z.shape[0])
        return self._evaluate(Z, U)

    def merit(self, data: OcpData, U: np.ndarray):
        """Nonlinear cost (5.19) of a plan with its exact FOV slacks: (cost, Z)."""
        self._evaluate = CostEvaluator(data, self.cfg)
        Z = self._rollout(data, U)
        return self._cost(U, Z)[0], Z

    def _line_search(self, data: OcpData, U_guess, Z_guess, dU):
        """Backtracking on the nonlinear merit along the QP step (globalises the Gauss-Newton
        step; the full step is taken whenever it does not increase the merit). Z_guess is the
        rollout of U_guess (the linearisation's)."""
        J0, zeta0 = self._cost(U_guess, Z_guess)
        best = (J0, U_guess, Z_guess, zeta0, 0.0)
        for alpha in self.step_sizes:
            U = np.clip(U_guess + alpha * dU, *data.command_bounds(self.N))
            Z = self._rollout(data, U)
            J, zeta = self._cost(U, Z)
            if J <= J0:
                return U, Z, J, zeta, alpha
            if J < best[0]:
                best = (J, U, Z, zeta, alpha)
        J, U, Z, zeta, alpha = best
        if alpha == 0.0:  # no decrease at all: take the smallest step (the model is local)
            U = np.clip(U_guess + self.step_sizes[-1] * dU, *data.command_bounds(self.N))
            Z = self._rollout(data, U)
            J, zeta = self._cost(U, Z)
            alpha = self.step_sizes[-1]
        return U, Z, J, zeta, alpha

    def solve(self, data: OcpData, U_guess: np.ndarray) -> OcpSolution:
        """One SQP step from U_guess (the shifted previous plan) at the measured state data.z0."""
        t0 = time.perf_counter()
        self.rollouts = 0
        U_guess = np.asarray(U_guess, dtype=float).reshape(self.N, NU)
        U_guess = np.clip(U_guess, *data.command_bounds(self.N))
        Zb = self.update_qp(data, U_guess)
        iterations = rho_updates = 0
        if self.workspace is not None:
            x0, y0 = self._warm_start(U_guess)
            t1 = time.perf_counter()
            res = self.workspace.solve(x0, y0)
            t2 = time.perf_counter()
            ok, sol, status = res.success, res.x, res.status
            iterations, rho_updates = res.iterations, res.rho_updates
        else:
            t1 = time.perf_counter()
            result = self.solver.Solve(self.prog, np.zeros(self.nv), self.options)
            t2 = time.perf_counter()
            ok = bool(result.is_success())
            sol = result.GetSolution(self.vars) if ok else np.full(self.nv, np.nan)
            status = result.get_solution_result().name
            iterations = _iterations(result)
        # The work is counted on the workspaces; through Drake only where the solver reports it.
        counted = self.workspace is not None or iterations > 0
        ok = ok and bool(np.all(np.isfinite(sol)))
        self._evaluate = CostEvaluator(data, self.cfg, self._weights)
        if ok:
            dU = sol[: self.nu].reshape(self.N, NU)
            U, Z, cost, zeta, alpha = self._line_search(data, U_guess, Zb, dU)
        else:
            U, alpha = U_guess, 0.0
            Z = self._rollout(data, U)
            cost = float("nan")
            zeta = self._cost(U, Z)[1]
        self.last_step_size = alpha
        self._warm = None
        if ok and self.workspace is not None:
            x_plan = sol.copy()
            x_plan[: self.nu] += U_guess.reshape(-1)
            self._warm = (U.copy(), x_plan, res.y)
        t3 = time.perf_counter()
        # Where this tick's time went [ms]: linearise + condense + update, solver, line search.
        self.last_timing = {
            "linearize_update": (t1 - t0) * 1e3,
            "solver": (t2 - t1) * 1e3,
            "line_search": (t3 - t2) * 1e3,
        }
        return OcpSolution(
            U=U,
            Z=Z,
            zeta=zeta,
            success=ok,
            solve_time_ms=(t3 - t0) * 1e3,
            qp_time_ms=(t2 - t1) * 1e3,
            cost=cost,
            solver_status=status,
            qp_iterations=iterations,
            qp_rho_updates=rho_updates,
            rollouts=self.rollouts,
            tick_costs=self.tick_costs if counted else None,
        )
