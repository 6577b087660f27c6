"""The structure and values of a quadratic ``MathematicalProgram`` whose sparsity never changes,
for solvers set up once and then only given new values (control/osqp_workspace.py,
control/daqp_workspace.py).

:class:`QpWorkspace` reads the program's structure once (its decision variables, its quadratic
and linear costs, linear constraints and bounding boxes, and which coefficients are structurally
non-zero) and afterwards only writes values: the ``update_*`` methods mirror Drake's
``UpdateCoefficients`` / ``set_bounds`` of the program's evaluators. A subclass sets its solver
up (``_setup``) and solves the assembled values (``solve``).

Layout: the variables in the program's order; P is the upper triangle of the summed cost
Hessians (CSC); the rows of A are the linear constraints in the order they were added, then one
row per decision variable that has a bounding box (the intersection of its boxes); the dual y has
one entry per row of A. A coefficient that is non-zero outside the structure the workspace was
set up with raises ``ValueError`` (it would be dropped silently otherwise); a non-finite
coefficient raises :class:`drake_dock.control.ocp.NonFiniteError` before it reaches a solver.
Statuses are reported with the names of Drake's ``SolutionResult``, as the Drake path reports
them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram

from drake_dock.control.ocp import require_finite, require_not_nan


@dataclass
class WorkspaceResult:
    """One workspace solve."""

    x: np.ndarray  # primal solution in the program's decision-variable order
    y: np.ndarray  # dual solution, one entry per row of the workspace's A
    success: bool
    status: str  # the name of Drake's SolutionResult for this outcome
    iterations: int  # solver iterations of this solve (ADMM; active-set changes)
    rho_updates: int  # OSQP's rho adaptations (each a numeric refactorisation of the KKT matrix)


class _Block:
    """Where one binding's dense coefficient array goes in a CSC value array: ``values[dst] =
    dense.ravel()[src]``; outside ``structure`` (a boolean mask of the array) it must be zero."""

    def __init__(self, src, dst, structure):
        self.src = np.asarray(src, dtype=np.intp)
        self.dst = np.asarray(dst, dtype=np.intp)
        self.off = np.flatnonzero(~np.asarray(structure, dtype=bool))

    def gather(self, dense: np.ndarray, what: str) -> np.ndarray:
        flat = np.asarray(dense, dtype=float).reshape(-1)
        if self.off.size and np.any(flat[self.off]):
            raise ValueError(f"{what} has a non-zero outside the workspace's sparsity")
        return flat[self.src]


def _csc_positions(rows, cols, shape):
    """CSC layout of the pattern (rows, cols) (unique pairs): the sparse matrix of ones and, for
    each input pair, its position in the CSC value array."""
    order = np.lexsort((rows, cols))
    position = np.empty(len(rows), dtype=np.intp)
    position[order] = np.arange(len(rows))
    matrix = sp.csc_matrix(
        (np.ones(len(rows)), (np.asarray(rows)[order], np.asarray(cols)[order])), shape=shape
    )
    matrix.sort_indices()
    return matrix, position


class QpWorkspace:
    """A QP solver set up once from ``prog``'s structure; every solve only updates values.

    Supported: quadratic and linear costs, linear (in)equality constraints and bounding boxes.
    The structure is the set of coefficients that are non-zero when the workspace is built (or
    given in ``structure``, a dict evaluator -> boolean mask of its Q or A, for coefficients that
    are zero at construction but not later).
    """

    def __init__(self, prog: MathematicalProgram, settings: dict, structure: dict | None = None):
        structure = structure or {}
        self.n = prog.num_vars()
        n_costs = len(prog.quadratic_costs()) + len(prog.linear_costs())
        if n_costs != len(prog.GetAllCosts()):
            raise ValueError("OsqpWorkspace supports quadratic and linear costs only")
        linear = list(prog.linear_constraints()) + list(prog.linear_equality_constraints())
        boxes = list(prog.bounding_box_constraints())
        if len(linear) + len(boxes) != len(prog.GetAllConstraints()):
            raise ValueError("OsqpWorkspace supports linear constraints and bounding boxes only")

        def indices(binding):
            idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()), dtype=np.intp)
            if len(set(idx.tolist())) != idx.size:
                raise ValueError("a binding lists a decision variable twice")
            return idx

        # --- P: upper triangle of the summed Hessians ---------------------------------------
        self._costs = {}  # evaluator id -> (evaluator, var indices, block or None)
        p_entries = {}
        cost_pairs = []
        for binding in prog.quadratic_costs():
            ev = binding.evaluator()
            idx = indices(binding)
            mask = np.asarray(structure.get(ev, ev.Q() != 0), dtype=bool)
            mask = mask | mask.T
            i, j = np.nonzero(mask)
            gi, gj = idx[i], idx[j]
            upper = gi <= gj
            pairs = list(zip(gi[upper].tolist(), gj[upper].tolist(), strict=True))
            for pair in pairs:
                p_entries.setdefault(pair, len(p_entries))
            src = np.ravel_multi_index((i[upper], j[upper]), mask.shape)
            cost_pairs.append((ev, idx, src, pairs, mask))
        rows = np.array([p[0] for p in p_entries], dtype=np.intp)
        cols = np.array([p[1] for p in p_entries], dtype=np.intp)
        self._P, position = _csc_positions(rows, cols, (self.n, self.n))
        for ev, idx, src, pairs, mask in cost_pairs:
            # Each global upper-triangle pair occurs once per binding (its variables are distinct).
            dst = position[[p_entries[p] for p in pairs]]
            self._costs[id(ev)] = ("quadratic", ev, idx, _Block(src, dst, mask))
        for binding in prog.linear_costs():
            ev = binding.evaluator()
            self._costs[id(ev)] = ("linear", ev, indices(binding), None)

        # --- A: linear constraint rows, then one row per boxed variable -----------------------
        a_rows, a_cols, a_src = [], [], []
        self._linear = {}
        row = 0
        for binding in linear:
            ev = binding.evaluator()
            idx = indices(binding)
            dense = ev.GetDenseA()
            mask = np.asarray(structure.get(ev, dense != 0), dtype=bool)
            i, j = np.nonzero(mask)
            a_rows.append(row + i)
            a_cols.append(idx[j])
            a_src.append(np.ravel_multi_index((i, j), mask.shape))
            self._linear[id(ev)] = [ev, idx, slice(row, row + dense.shape[0]), None, mask]
            row += dense.shape[0]
        self.n_linear_rows = row
        boxed = sorted({int(v) for b in boxes for v in indices(b)})
        self._box_row = {v: row + r for r, v in enumerate(boxed)}
        self._boxes = {}
        for binding in boxes:
            ev = binding.evaluator()
            idx = indices(binding)
            self._boxes[id(ev)] = (ev, np.array([self._box_row[int(v)] for v in idx], np.intp))
        self.m = row + len(boxed)
        box_rows = np.arange(row, self.m, dtype=np.intp)
        all_rows = np.concatenate(a_rows + [box_rows])
        all_cols = np.concatenate(a_cols + [np.asarray(boxed, dtype=np.intp)])
        self._A, position = _csc_positions(all_rows, all_cols, (self.m, self.n))
        start = 0
        for entry, src in zip(self._linear.values(), a_src, strict=True):
            entry[3] = _Block(src, position[start : start + src.size], entry[4])
            start += src.size
        self._box_positions = position[start:]

        # --- values --------------------------------------------------------------------------
        self.Px = np.zeros(self._P.nnz)
        self.Ax = np.zeros(self._A.nnz)
        self.Ax[self._box_positions] = 1.0
        self.q = np.zeros(self.n)
        self.lower = np.full(self.m, -np.inf)
        self.upper = np.full(self.m, np.inf)
        self._cost_values = {}
        self._cost_linear = {}
        for key, (kind, ev, _, block) in self._costs.items():
            if kind == "quadratic":
                self._cost_values[key] = block.gather(ev.Q(), "the cost Hessian")
                self._cost_linear[key] = np.asarray(ev.b(), dtype=float)
            else:
                self._cost_linear[key] = np.asarray(ev.a(), dtype=float)
        for ev, *_ in self._linear.values():
            self.update_linear_constraint(ev, ev.GetDenseA(), ev.lower_bound(), ev.upper_bound())
        self._box_bounds = {
            key: (ev.lower_bound().copy(), ev.upper_bound().copy())
            for key, (ev, _) in self._boxes.items()
        }
        self._assemble()
        self.nnz_P, self.nnz_A = self._P.nnz, self._A.nnz
        self._setup(settings)

    def _setup(self, settings: dict) -> None:
        """Set the solver up on the assembled values (a subclass's)."""
        raise NotImplementedError

    # ---------------------------------------------------------------------------------------
    def update_quadratic_cost(self, evaluator, Q: np.ndarray, b: np.ndarray) -> None:
        """As ``QuadraticCost.UpdateCoefficients(Q, b)`` (Q symmetric; the constant is unused)."""
        key = id(evaluator)
        _, _, _, block = self._costs[key]
        values = block.gather(Q, "the cost Hessian")  # (outside the structure: zero, else raises)
        require_finite("the QP cost (Hessian and gradient)", values, b)
        self._cost_values[key] = values
        self._cost_linear[key] = np.asarray(b, dtype=float)

    def update_linear_cost(self, evaluator, a: np.ndarray) -> None:
        """As ``LinearCost.UpdateCoefficients(a)`` (the constant is unused)."""
        require_finite("the QP cost (gradient)", a)
        self._cost_linear[id(evaluator)] = np.asarray(a, dtype=float)

    def update_linear_constraint(self, evaluator, A: np.ndarray, lb, ub) -> None:
        """As ``LinearConstraint.UpdateCoefficients(A, lb, ub)``."""
        _, _, rows, block, _ = self._linear[id(evaluator)]
        values = block.gather(A, "the constraint matrix")  # (outside the structure: zero)
        require_finite("the QP constraint matrix", values)
        require_not_nan("the QP constraint bounds", lb, ub)
        self.Ax[block.dst] = values
        self.lower[rows] = lb
        self.upper[rows] = ub

    def set_bounds(self, evaluator, lb, ub) -> None:
        """As ``BoundingBoxConstraint.set_bounds(lb, ub)``."""
        require_not_nan("the QP variable bounds", lb, ub)
        key = id(evaluator)
        ev, _ = self._boxes[key]
        self._box_bounds[key] = (
            np.broadcast_to(np.asarray(lb, dtype=float), ev.lower_bound().shape),
            np.broadcast_to(np.asarray(ub, dtype=float), ev.upper_bound().shape),
        )

    def linear_rows(self, evaluator) -> slice:
        """The rows of A (and of the dual y) of a linear constraint."""
        return self._linear[id(evaluator)][2]

    def box_rows(self, evaluator) -> np.ndarray:
        """The rows of A (and of y) of a bounding box's variables, in the binding's order."""
        return self._boxes[id(evaluator)][1]

    def _assemble(self) -> None:
        self.Px[:] = 0.0
        self.q[:] = 0.0
        for key, (kind, _, idx, block) in self._costs.items():
            if kind == "quadratic":
                self.Px[block.dst] += self._cost_values[key]
            self.q[idx] += self._cost_linear[key]
        box_lo = self.lower[self.n_linear_rows :]
        box_hi = self.upper[self.n_linear_rows :]
        box_lo[:] = -np.inf
        box_hi[:] = np.inf
        offset = self.n_linear_rows
        for key, (_, rows) in self._boxes.items():
            lb, ub = self._box_bounds[key]
            rows = rows - offset
            box_lo[rows] = np.maximum(box_lo[rows], lb)
            box_hi[rows] = np.minimum(box_hi[rows], ub)
