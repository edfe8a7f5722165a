"""``linear``: minimum-sum assignment (LSAP, the paper's "GL").

Backends: ``scipy`` (``linear_sum_assignment``, default), ``lap`` (``lap.lapjv``)
and ``ortools`` (``LinearSumAssignment``, integer costs).  Each works on the
matrix scaled by a power of two into its range (``_exact``): scipy's sums stay
finite, lap's costs below its 1e6, OR-Tools' integers exact where the entries
allow.  Every answer is then proved by the LSAP duals, any negative
cycle they meet cancelled first, and checked in exact arithmetic where floats
cannot tell two sums apart (``_duals``; ``info["repaired"]``); a backend that
cannot take the entries, or fails, gives way to scipy, with the reason in
``info["fallback"]``.  The certificate is the duals.
"""

from __future__ import annotations

import numpy as np

from blabench.assignment import Certificate
from blabench.errors import SolverError
from solvers.assignment._duals import lsap_duals_dense
from solvers.assignment._exact import (
    LAP_BITS,
    LAP_LIMIT,
    checked,
    exact_lsap,
    in_range,
    integer_costs,
    may_cancel,
    safe_scaled,
    scipy_lsap,
)
from solvers.assignment.base import AssignmentSolver
from solvers.registry import register

_ORTOOLS_BITS = 40  # scaled sums stay far below int64 overflow inside OR-Tools' cost scaling

LIMITS = {"lap": LAP_LIMIT, "ortools": "OR-Tools' LinearSumAssignment takes integer costs"}


def lap_dense(cost: np.ndarray) -> np.ndarray:
    """``lap.lapjv`` on the matrix scaled below 2**19, forbidden entries made too dear to use.

    Raises
    ------
    OutOfRange
        If the entries do not scale into that range exactly.
    """
    import lap

    m = len(cost)
    bits = LAP_BITS - (4 * m).bit_length()
    c = in_range(cost, bits)
    # |entries| < 2**bits, so an assignment through one forbidden entry costs more
    # than any other: 4m 2**bits - (m - 1) 2**bits > m 2**bits.
    _, x, _ = lap.lapjv(np.where(np.isfinite(c), c, np.ldexp(4.0 * m, bits)))
    return np.asarray(x)


def ortools_lsap(cost: np.ndarray) -> tuple[np.ndarray, dict]:
    """OR-Tools' LSAP on the entries as integers below 2**40 / m (exact when they are)."""
    from ortools.graph.python import linear_sum_assignment as ortools_lsap

    m = len(cost)
    ints, k, exact = integer_costs(cost, _ORTOOLS_BITS - m.bit_length())
    solver = ortools_lsap.SimpleLinearSumAssignment()
    i, j = np.nonzero(np.isfinite(cost))
    solver.add_arcs_with_cost(i, j, ints[i, j])
    if solver.solve() != solver.OPTIMAL:
        raise SolverError("OR-Tools LinearSumAssignment did not report an optimum")
    task_of = np.array([solver.right_mate(r) for r in range(m)])
    return task_of, {"integer_unit": f"2**{k}", "integers_exact": exact}


@register
class Linear(AssignmentSolver):
    """Minimum sum of path lengths (LSAP)."""

    name = "linear"
    objective = "sum"
    parameters = {"backend": ("scipy", "lap", "ortools")}
    parameter_requirements = {("backend", "lap"): ("lap",)}
    summary = "minimum sum (the paper's GL): scipy LSAP; backends lap, ortools"

    def solve(self):
        cost, self._scale = safe_scaled(self.cost, self.cost)
        backend = self.params["backend"]
        info = {"scaled_by": f"2**-{self._scale}"} if self._scale else {}

        def solve():
            if backend == "lap":
                return lap_dense(cost)
            if backend == "ortools":
                task_of, extra = ortools_lsap(cost)
                info.update(extra)
                return task_of
            return scipy_lsap(cost)

        exact = (lambda: exact_lsap(cost)) if may_cancel(cost, len(cost)) else None
        task_of, self._duals = checked(
            backend,
            LIMITS.get(backend, ""),
            solve,
            lambda t: lsap_duals_dense(cost, t),
            lambda: scipy_lsap(cost),
            info,
            exact,
        )
        return task_of, "optimal", info

    def certify(self, task_of):
        u, v = self._duals
        return Certificate(u=u, v=v, scale=self._scale)
