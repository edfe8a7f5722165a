"""``bottleneck-linear-lp``: z* by threshold search, then the sum stage as an LP in cvxpy.

The assignment LP is totally unimodular, so its vertices are integral; HiGHS
returns a vertex (an interior-point solver could return a fractional point on
ties), which is rounded and verified: a permutation of allowed entries whose sum
equals the LP optimum.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np
import scipy.sparse as sp

from blabench.errors import SolverError
from solvers.assignment._matching import bottleneck_threshold
from solvers.assignment.base import AssignmentSolver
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
    requirements = ("cvxpy", "highspy")
    install = "pip install cvxpy highspy"
    summary = "bottleneck-linear with the sum stage as an LP in cvxpy (HiGHS)"

    def solve(self):
        import cvxpy as cp

        cost = self.cost
        m = len(cost)
        z = bottleneck_threshold(cost)[0]
        rows, cols = np.nonzero(cost <= z)
        k = rows.size
        x = cp.Variable(k, nonneg=True)
        by_row = sp.csr_array((np.ones(k), (rows, np.arange(k))), shape=(m, k))
        by_col = sp.csr_array((np.ones(k), (cols, np.arange(k))), shape=(m, k))
        problem = cp.Problem(cp.Minimize(cost[rows, cols] @ x),
                             [by_row @ x == 1, by_col @ x == 1])
        with _native_stdout_silenced():  # keep stdout clean for --json
            problem.solve(solver=cp.HIGHS)
        if problem.status != cp.OPTIMAL:
            raise SolverError(f"HiGHS did not solve the assignment LP (status {problem.status})")
        chosen = x.value > 0.5
        task_of = np.full(m, -1, dtype=np.intp)
        task_of[rows[chosen]] = cols[chosen]
        total = float(cost[rows[chosen], cols[chosen]].sum())
        if (chosen.sum() != m or (task_of < 0).any()
                or abs(total - problem.value) > 1e-7 * max(1.0, abs(problem.value))):
            raise SolverError("the LP solution did not round to an assignment of equal cost")
        return task_of, "optimal", {"bottleneck": z, "lp_objective": float(problem.value)}
