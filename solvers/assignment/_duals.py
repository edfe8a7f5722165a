"""LSAP dual potentials for an optimal assignment: the certificate of its sum.

Given an optimal assignment on the allowed entries, potentials come from
shortest paths in its residual graph, taken over columns: moving row i from
its column j to column k costs ``cost[i, k] - cost[i, j]``.  With ``delta`` the
shortest distances from a virtual source joined to every column by 0,
``v = delta`` and ``u[i] = cost[i, task_of[i]] - delta[task_of[i]]`` satisfy
``u[i] + v[k] <= cost[i, k]`` on every allowed entry, with equality on the
chosen ones.  A negative cycle would mean the assignment is not optimal.
"""

from __future__ import annotations

import numba
import numpy as np

from blabench.errors import SolverError


@numba.njit(cache=True)
def _column_potentials(cost, indptr, cols, task_of, tol):  # pragma: no cover - compiled
    m = task_of.size
    row_of = np.empty(m, dtype=np.int64)
    for i in range(m):
        row_of[task_of[i]] = i
    delta = np.zeros(m)
    in_queue = np.ones(m, dtype=np.bool_)
    queue = np.empty(m + 1, dtype=np.int64)
    for j in range(m):
        queue[j] = j
    head, tail, size = 0, m, m
    hops = np.zeros(m, dtype=np.int64)  # edges on the current shortest path to each column
    while size > 0:
        j = queue[head]
        head = (head + 1) % (m + 1)
        size -= 1
        in_queue[j] = False
        i = row_of[j]
        base = delta[j] - cost[i, j]
        for e in range(indptr[i], indptr[i + 1]):
            k = cols[e]
            d = base + cost[i, k]
            if d < delta[k] - tol:
                delta[k] = d
                hops[k] = hops[j] + 1
                if hops[k] > m:
                    return delta, False  # a path longer than m columns: a negative cycle
                if not in_queue[k]:
                    in_queue[k] = True
                    queue[tail] = k
                    tail = (tail + 1) % (m + 1)
                    size += 1
    return delta, True


def _tolerance(cost: np.ndarray) -> float:
    finite = np.abs(cost[np.isfinite(cost)])
    return 1e-12 * max(1.0, float(finite.max()) if finite.size else 1.0)


def lsap_duals(cost: np.ndarray, indptr: np.ndarray, cols: np.ndarray, task_of: np.ndarray,
               tol: float | None = None):
    """Dual potentials (u, v) proving ``task_of`` minimal on the allowed entries (CSR).

    Raises
    ------
    SolverError
        If the assignment is not optimal (the residual graph has a negative cycle).
    """
    tol = _tolerance(cost) if tol is None else tol
    delta, ok = _column_potentials(cost, indptr, cols, np.asarray(task_of, np.int64), tol)
    if not ok:
        raise SolverError("the assignment is not optimal: its residual graph has a negative cycle")
    u = cost[np.arange(len(cost)), task_of] - delta[task_of]
    return u, delta


def lsap_duals_dense(cost: np.ndarray, task_of: np.ndarray, k: int = 32):
    """Dual potentials for a dense matrix, from a sparse start.

    Shortest paths over all m**2 entries cost passes × m**2; instead they run over
    each row's k cheapest entries (and the chosen one), and entries whose reduced
    cost comes out negative are added until none is left.  The result satisfies
    the duals' conditions on every finite entry, exactly as the dense computation.
    """
    m = len(cost)
    finite = np.isfinite(cost)
    keep = np.zeros_like(finite)
    if m > k:
        part = np.argpartition(np.where(finite, cost, np.inf), k, axis=1)[:, :k]
        keep[np.arange(m)[:, None], part] = True
    else:
        keep[:] = True
    keep &= finite
    keep[np.arange(m), task_of] = True
    tol = _tolerance(cost)
    while True:
        rows, cols = np.nonzero(keep)
        indptr = np.searchsorted(rows, np.arange(m + 1)).astype(np.int64)
        u, v = lsap_duals(cost, indptr, cols.astype(np.int64), task_of, tol)
        violated = finite & ~keep & (cost - u[:, None] - v[None, :] < -tol)
        if not violated.any():
            return u, v
        keep |= violated
