"""``linear``: minimum-sum assignment (LSAP, the paper's "GL").

Backends: ``scipy`` (``linear_sum_assignment``, default), ``lap`` (``lap.lapjv``)
and ``ortools`` (``LinearSumAssignment``, integer costs: each cost is rounded to
a multiple of 1/scale, so the sum found is within m/scale of the optimum; the
scale is reported in ``info``).  The certificate is the LSAP duals.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from blabench.assignment import Certificate
from blabench.errors import SolverError
from solvers.assignment._duals import lsap_duals_dense
from solvers.assignment.base import AssignmentSolver
from solvers.registry import register

_ORTOOLS_MAX_COST = 2**40  # scaled costs stay far below int64 overflow inside its cost scaling


def solve_lsap(cost: np.ndarray, backend: str = "scipy") -> tuple[np.ndarray, dict]:
    """Minimum-sum assignment of a matrix with forbidden (inf) entries, by one backend."""
    m = len(cost)
    if backend == "scipy":
        rows, cols = linear_sum_assignment(cost)
        return cols[np.argsort(rows)], {}
    if backend == "lap":
        import lap

        # lapjv wants finite costs: a forbidden entry costs more than any assignment.
        big = (np.abs(cost[np.isfinite(cost)]).max() + 1) * (m + 1)
        _, x, _ = lap.lapjv(np.where(np.isfinite(cost), cost, big))
        return np.asarray(x), {}
    if backend == "ortools":
        from ortools.graph.python import linear_sum_assignment as ortools_lsap

        top = float(np.abs(cost[np.isfinite(cost)]).max()) or 1.0
        scale = _ORTOOLS_MAX_COST / (top * m)
        solver = ortools_lsap.SimpleLinearSumAssignment()
        i, j = np.nonzero(np.isfinite(cost))
        solver.add_arcs_with_cost(i, j, np.rint(cost[i, j] * scale).astype(np.int64))
        if solver.solve() != solver.OPTIMAL:
            raise SolverError("OR-Tools LinearSumAssignment did not report an optimum")
        task_of = np.array([solver.right_mate(r) for r in range(m)])
        return task_of, {"scale": scale, "sum_error_bound": m / scale}
    raise AssertionError(backend)  # pragma: no cover - the parameter grid forbids it


@register
class Linear(AssignmentSolver):
    """Minimum sum of path lengths (LSAP)."""

    name = "linear"
    parameters = {"backend": ("scipy", "lap", "ortools")}
    parameter_requirements = {("backend", "lap"): ("lap",)}
    summary = "minimum sum (the paper's GL): scipy LSAP; backends lap, ortools"

    def solve(self):
        task_of, info = solve_lsap(self.cost, self.params["backend"])
        return task_of, "optimal", info

    def certify(self, task_of):
        try:
            u, v = lsap_duals_dense(self.cost, task_of)
        except SolverError:
            if self.params["backend"] == "ortools":  # optimal only up to its integer scaling
                return None
            raise
        return Certificate(u=u, v=v)
