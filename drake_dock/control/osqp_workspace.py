"""A persistent OSQP workspace for a quadratic ``MathematicalProgram`` whose sparsity never changes.

Drake's ``OsqpSolver`` converts the program to sparse matrices and runs OSQP's set-up (scaling,
symbolic and numeric factorisation of the KKT matrix) at every ``Solve``. For a program that is
built once and whose coefficients only change in value, :class:`OsqpWorkspace` reads the
program's structure once (:class:`drake_dock.control.qp_workspace.QpWorkspace`, which also has
the layout), sets up one ``osqp.OSQP`` object, and afterwards only writes values: :meth:`solve`
hands OSQP the new P, q, A, l, u values (same sparsity) and an explicit primal-dual warm start.

Determinism: the settings fix rho adaptation to an iteration interval and leave OSQP's time limit
unreachable, so a result depends on the data, the warm start and the rho the previous solves
left, never on wall-clock time.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from drake_dock.control.ocp import require_finite
from drake_dock.control.qp_workspace import QpWorkspace, WorkspaceResult

# OSQP status (osqp.SolverStatus) -> the name of the SolutionResult Drake's OsqpSolver reports.
_STATUS_NAMES = {
    osqp.SolverStatus.OSQP_SOLVED: "kSolutionFound",
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE: "kSolutionFound",
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE: "kInfeasibleConstraints",
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: "kInfeasibleConstraints",
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE: "kDualInfeasible",
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE: "kDualInfeasible",
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED: "kIterationLimit",
}
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)

# Settings that make a solve depend on its data only: rho adapted every so many iterations
# (mode 1; mode 2 adapts on a fraction of the measured set-up time), and OSQP's time limit at its
# default 1e10 s (it must be positive), which no solve reaches.
DETERMINISTIC_SETTINGS = {"adaptive_rho": 1, "time_limit": 1e10}


class OsqpWorkspace(QpWorkspace):
    """OSQP set up once from ``prog``'s structure (:class:`QpWorkspace`); every solve only
    updates values, from an explicit primal-dual warm start.

    Supported: quadratic and linear costs, linear (in)equality constraints and bounding boxes.
    The structure is the set of coefficients that are non-zero when the workspace is built (or
    given in ``structure``, a dict evaluator -> boolean mask of its Q or A, for coefficients that
    are zero at construction but not later).
    """

    def _setup(self, settings: dict) -> None:
        self.settings = {**settings, **DETERMINISTIC_SETTINGS}
        self.solver = osqp.OSQP()
        P = sp.csc_matrix((self.Px, self._P.indices, self._P.indptr), shape=self._P.shape)
        A = sp.csc_matrix((self.Ax, self._A.indices, self._A.indptr), shape=self._A.shape)
        self.solver.setup(P, self.q, A, self.lower, self.upper, **self.settings)
        self._infinity = float(self.solver.constant("OSQP_INFTY"))

    def solve(self, x0: np.ndarray | None = None, y0: np.ndarray | None = None) -> WorkspaceResult:
        """Solve with the current values from the warm start (x0, y0) (zeros when None).

        The extension's update calls are used directly: ``osqp.OSQP.update`` drops their error
        code, and after a failed update (bounds crossing, a KKT matrix that is not
        quasi-definite) OSQP would solve with its previous factorisation and report success."""
        self._assemble()
        x0 = np.zeros(self.n) if x0 is None else np.asarray(x0, dtype=float)
        y0 = np.zeros(self.m) if y0 is None else np.asarray(y0, dtype=float)
        require_finite("the QP warm start", x0, y0)
        ext = self.solver._solver
        lower = np.maximum(self.lower, -self._infinity)
        upper = np.minimum(self.upper, self._infinity)
        failed = ext.update_data_vec(q=self.q, l=lower, u=upper)
        failed = failed or ext.update_data_mat(P_x=self.Px, P_i=None, A_x=self.Ax, A_i=None)
        failed = failed or ext.warm_start(x0, y0)
        if failed:
            return WorkspaceResult(
                np.full(self.n, np.nan), np.zeros(self.m), False, "kInvalidInput", 0, 0
            )
        res = self.solver.solve(raise_error=False)
        status = res.info.status_val
        x = np.array(res.x, dtype=float)
        return WorkspaceResult(
            x=x,
            y=np.array(res.y, dtype=float),
            success=status in _SOLVED and bool(np.all(np.isfinite(x))),
            status=_STATUS_NAMES.get(status, "kSolverSpecificError"),
            iterations=int(res.info.iter),
            rho_updates=int(res.info.rho_updates),
        )
