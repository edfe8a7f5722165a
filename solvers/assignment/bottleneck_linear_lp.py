"""``bottleneck-linear-lp``: z* by threshold search, then the sum stage as an LP in cvxpy.

The assignment LP is totally unimodular, so its vertices are integral; HiGHS
returns a vertex (an interior-point solver could return a fractional point on
ties), which is rounded; the costs are scaled by a power of two near 1 (HiGHS
works to absolute tolerances) and the rounded vertex is proved by the LSAP
duals, negative cycles cancelled (also those within HiGHS' tolerance, found
in exact arithmetic: ``info["repaired"]``), or scipy takes over (``_exact``;
``info`` says so).
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np
import scipy.sparse as sp

from blabench.errors import SolverError
from solvers.assignment._exact import in_range
from solvers.assignment._matching import bottleneck_threshold
from solvers.assignment.base import AssignmentSolver
from solvers.assignment.bottleneck_linear import restricted_lsap, sum_certificate
from solvers.registry import register


@contextlib.contextmanager
def _native_stdout_silenced():
    """Silence file descriptor 1: HiGHS prints its banner from C++ whatever its options say."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@register
class BottleneckLinearLp(AssignmentSolver):
    """Threshold search for z*, then min sum over entries <= z* as a cvxpy LP (HiGHS)."""

    name = "bottleneck-linear-lp"
    objective = "max-then-sum"
    requirements = ("cvxpy", "highspy")
    install = "pip install cvxpy highspy"
    summary = "bottleneck-linear with the sum stage as an LP in cvxpy (HiGHS)"

    def solve(self):
        cost = self.cost
        self._z, _, _, graph = bottleneck_threshold(cost)
        info = {"bottleneck": self._z}
        task_of, self._duals, self._scale = restricted_lsap(
            cost, self._z, graph, "HiGHS", info, lambda scaled: self._lp(scaled, graph, info)
        )
        return task_of, "optimal", info

    certify = sum_certificate

    @staticmethod
    def _lp(cost, graph, info):
        import cvxpy as cp

        m = len(cost)
        indptr, cols = graph
        rows = np.repeat(np.arange(m), np.diff(indptr))
        k = rows.size
        # HiGHS takes |costs| below its infinity 1e20 and works to absolute tolerances.
        c = in_range(cost[rows, cols], 0)
        x = cp.Variable(k, nonneg=True)
        by_row = sp.csr_array((np.ones(k), (rows, np.arange(k))), shape=(m, k))
        by_col = sp.csr_array((np.ones(k), (cols, np.arange(k))), shape=(m, k))
        problem = cp.Problem(cp.Minimize(c @ x), [by_row @ x == 1, by_col @ x == 1])
        with _native_stdout_silenced():  # keep stdout clean for --json
            problem.solve(solver=cp.HIGHS)
        if problem.status != cp.OPTIMAL:
            raise SolverError(f"HiGHS did not solve the assignment LP (status {problem.status})")
        info["lp_objective_scaled"] = float(problem.value)
        chosen = x.value > 0.5
        task_of = np.full(m, -1, dtype=np.intp)
        task_of[rows[chosen]] = cols[chosen]
        return task_of  # the duals check it is an assignment, and optimal
