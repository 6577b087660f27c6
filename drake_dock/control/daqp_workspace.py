"""A persistent DAQP workspace for the dense condensed QP of the RTI (control/mpvs_rti.py).

DAQP (Arnström, Bemporad, Axehill, IEEE TAC 2022) is a dual active-set solver for small dense
QPs, made for embedded MPC: it factorises the Hessian once per solve and updates an LDL' of the
active set by rank-one steps, so a warm start from the previous tick's active set usually ends
in one or two iterations. The condensed QP of the RTI is dense (the command increments couple
through the condensed dynamics), which is where a sparse ADMM solver pays for a refactorisation
of its whole KKT matrix at every tick (OSQP: about 1.1 of its 1.8 ms at N = 25).

:class:`DaqpWorkspace` reads the program's structure like the OSQP workspace
(:class:`~drake_dock.control.qp_workspace.QpWorkspace`: same layout of P, A and the dual y, so
the RTI's warm start shifts one or the other alike) and hands DAQP dense copies into arrays
allocated once: H (both triangles of P), the linear rows of A, and per variable its box as a
simple bound (DAQP's first n bounds). The dual y is translated to DAQP's order (simple bounds,
then linear rows) and back; both use the same signs (> 0: the upper bound holds, < 0: the lower).

Determinism: DAQP has no time limit set (0 = none) and an iteration limit; a result depends on
the data and the warm start only.
"""

from __future__ import annotations

import daqp
import numpy as np

from drake_dock.control.ocp import require_finite
from drake_dock.control.qp_workspace import QpWorkspace, WorkspaceResult

# DAQP exit flags -> the name of the SolutionResult Drake would report.
_STATUS_NAMES = {
    1: "kSolutionFound",
    2: "kSolutionFound",  # optimal with soft constraints (none here)
    -1: "kInfeasibleConstraints",
    -2: "kSolverSpecificError",  # cycling
    -3: "kUnbounded",
    -4: "kIterationLimit",
    -5: "kSolverSpecificError",  # non-convex
    -6: "kSolverSpecificError",  # overdetermined initial working set
}
# DAQP's infinity for bounds.
DAQP_INFINITY = 1e30
# Settings beside the caller's: no time limit (a result never depends on the clock).
DETERMINISTIC_SETTINGS = {"time_limit": 0}


class DaqpWorkspace(QpWorkspace):
    """DAQP on the dense copy of ``prog``'s values (:class:`QpWorkspace`); every solve only
    updates values. ``settings``: DAQP's (``primal_tol``, ``iter_limit``, ...)."""

    def _setup(self, settings: dict) -> None:
        self.settings = {**settings, **DETERMINISTIC_SETTINGS}
        n, m_lin = self.n, self.n_linear_rows
        # (row, column) of each value of the CSC arrays Px and Ax.
        self._p_rows, self._p_cols = _csc_entries(self._P)
        a_rows, a_cols = _csc_entries(self._A)
        linear = a_rows < m_lin
        self._a_linear = np.flatnonzero(linear)
        self._a_rows, self._a_cols = a_rows[linear], a_cols[linear]
        # Each variable's box row in A (-1: no box).
        self._box_of = np.full(n, -1, dtype=np.intp)
        self._box_of[a_cols[~linear]] = a_rows[~linear]
        self._boxed = self._box_of >= 0
        self.H = np.zeros((n, n))
        self.A_linear = np.zeros((m_lin, n))
        self.bu = np.zeros(n + m_lin)
        self.bl = np.zeros(n + m_lin)
        self.sense = np.zeros(n + m_lin, dtype=np.int32)

    def _dense(self) -> None:
        """The assembled values into H, A_linear and DAQP's bounds (simple bounds first)."""
        n, m_lin, boxed = self.n, self.n_linear_rows, self._boxed
        self.H[self._p_rows, self._p_cols] = self.Px
        self.H[self._p_cols, self._p_rows] = self.Px
        self.A_linear[self._a_rows, self._a_cols] = self.Ax[self._a_linear]
        self.bl[:n] = -DAQP_INFINITY
        self.bu[:n] = DAQP_INFINITY
        self.bl[:n][boxed] = self.lower[self._box_of[boxed]]
        self.bu[:n][boxed] = self.upper[self._box_of[boxed]]
        self.bl[n:] = self.lower[:m_lin]
        self.bu[n:] = self.upper[:m_lin]
        np.clip(self.bl, -DAQP_INFINITY, DAQP_INFINITY, out=self.bl)
        np.clip(self.bu, -DAQP_INFINITY, DAQP_INFINITY, out=self.bu)

    def _to_daqp(self, y: np.ndarray) -> np.ndarray:
        n = self.n
        lam = np.zeros(n + self.n_linear_rows)
        boxed = self._boxed
        lam[:n][boxed] = y[self._box_of[boxed]]
        lam[n:] = y[: self.n_linear_rows]
        return lam

    def _from_daqp(self, lam: np.ndarray) -> np.ndarray:
        n = self.n
        y = np.zeros(self.m)
        boxed = self._boxed
        y[self._box_of[boxed]] = lam[:n][boxed]
        y[: self.n_linear_rows] = lam[n:]
        return y

    def solve(self, x0: np.ndarray | None = None, y0: np.ndarray | None = None) -> WorkspaceResult:
        """Solve with the current values, warm-started from the dual y0 (the active set it
        implies; x0 is not used: a dual active-set method starts from a dual point)."""
        self._assemble()
        self._dense()
        start = {}
        if y0 is not None:
            y0 = np.asarray(y0, dtype=float)
            require_finite("the QP warm start", y0)
            start["dual_start"] = self._to_daqp(y0)
        # Equalities (lower = upper) always in the active set (DAQP's sense 5: active, immutable).
        self.sense[:] = np.where(self.bl == self.bu, 5, 0)
        x, _, flag, info = daqp.solve(
            self.H,
            self.q.copy(),
            self.A_linear,
            self.bu,
            self.bl,
            self.sense,
            **self.settings,
            **start,
        )
        x = np.array(x, dtype=float)
        return WorkspaceResult(
            x=x,
            y=self._from_daqp(np.asarray(info["lam"], dtype=float)),
            success=flag in (1, 2) and bool(np.all(np.isfinite(x))),
            status=_STATUS_NAMES.get(int(flag), "kSolverSpecificError"),
            iterations=int(info["iterations"]),
            rho_updates=0,
        )


def _csc_entries(M):
    """(row, column) of each stored value of the CSC matrix M, in its value array's order."""
    columns = np.repeat(np.arange(M.shape[1], dtype=np.intp), np.diff(M.indptr))
    return M.indices.astype(np.intp), columns
