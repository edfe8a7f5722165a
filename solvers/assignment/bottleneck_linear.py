"""``bottleneck-linear``: the paper's BT — minimum maximum z*, then minimum sum.

Threshold search with Hopcroft–Karp finds z*; the LSAP is then solved on the
entries <= z* only.  That restricted graph is usually sparse, so with ``lap``
installed the sparse Jonker–Volgenant ``lap.lapmod`` solves it (backend
``auto`` or ``lap``); otherwise dense scipy LSAP with the rest forbidden.  The
certificate is the König cover proving z* and the duals proving the sum.
"""

from __future__ import annotations

import importlib.util

import numpy as np
from scipy.optimize import linear_sum_assignment

from blabench.assignment import Certificate
from blabench.errors import SolverError
from solvers.assignment._duals import lsap_duals
from solvers.assignment._matching import bottleneck_threshold
from solvers.assignment.base import AssignmentSolver
from solvers.assignment.bottleneck import bottleneck_certificate
from solvers.registry import register

_HAVE_LAP = importlib.util.find_spec("lap") is not None


def restricted_lsap(cost: np.ndarray, z: float, graph, backend: str) -> np.ndarray:
    """Minimum-sum assignment using only the entries <= z, whose CSR graph is given."""
    indptr, cols = graph
    if backend == "lap":
        import lap

        rows = np.repeat(np.arange(len(cost)), np.diff(indptr))
        values = cost[rows, cols]
        # lapmod wants non-negative costs; a constant shift keeps the optimum.
        _, x, _ = lap.lapmod(len(cost), values - min(values.min(), 0.0), indptr, cols)
        return np.asarray(x)
    return linear_sum_assignment(np.where(cost <= z, cost, np.inf))[1]


@register
class BottleneckLinear(AssignmentSolver):
    """Lexicographic (max, sum): z* by threshold search, then LSAP on entries <= z*."""

    name = "bottleneck-linear"
    parameters = {"backend": ("auto", "scipy", "lap")}
    parameter_requirements = {("backend", "lap"): ("lap",)}
    summary = "the paper's BT: min max, then min sum (threshold + restricted LSAP)"

    def solve(self):
        self._z, _, self._below, self._graph = bottleneck_threshold(self.cost)
        backend = self.params["backend"]
        if backend == "auto":
            backend = "lap" if _HAVE_LAP else "scipy"
        task_of = restricted_lsap(self.cost, self._z, self._graph, backend)
        return task_of, "optimal", {"bottleneck": self._z, "lsap_backend": backend,
                                    "restricted_entries": int(self._graph[1].size)}

    def certify(self, task_of):
        cover = bottleneck_certificate(self._z, self._below)
        try:
            u, v = lsap_duals(self.cost, *self._graph, task_of)
        except SolverError as exc:
            raise SolverError(f"{self.method}: restricted LSAP not optimal ({exc})") from None
        return Certificate(bottleneck=self._z, cover_rows=cover.cover_rows,
                           cover_cols=cover.cover_cols, u=u, v=v, allowed_max=self._z)
