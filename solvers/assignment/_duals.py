"""LSAP dual potentials for an optimal assignment: the certificate of its sum.

Given an optimal assignment on the allowed entries, potentials come from
shortest paths in its residual graph, taken over columns: moving row i from
its column j to column k costs ``cost[i, k] - cost[i, j]``.  With ``delta`` the
shortest distances from a virtual source joined to every column by 0,
``v = delta`` and ``u[i] = cost[i, task_of[i]] - delta[task_of[i]]`` satisfy
``u[i] + v[k] <= cost[i, k]`` on every allowed entry, with equality on the
chosen ones.  A negative cycle means the assignment is not optimal: it is
cancelled (its rows move along it, which lowers the sum; ``math.fsum`` checks
the sign exactly) and the search starts again, so an assignment that a float
backend rounded into a slightly worse one comes out optimal, and proved.

Rounding is allowed for per inequality: an entry relaxes a column only when it
improves it by more than an ulp of the numbers that inequality involves
(``u[i]``, ``v[k]``, ``cost[i, k]``; up to 4 ulps where rounding alone closes a
cycle), so the potentials satisfy every inequality to that relative
tolerance, which is what the validator checks.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from blabench.errors import SolverError

ULPS = np.finfo(float).eps  # the relative slack each inequality may have: about an ulp,
MAX_ULPS = 4 * ULPS  # doubled while rounding alone closes a negative cycle, up to this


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
    pred = np.full(m, -1, dtype=np.int64)  # the column each one was last reached from
    while size > 0:
        j = queue[head]
        head = (head + 1) % (m + 1)
        size -= 1
        in_queue[j] = False
        i = row_of[j]
        u = cost[i, j] - delta[j]  # the row's potential, as lsap_duals computes it
        for e in range(indptr[i], indptr[i + 1]):
            k = cols[e]
            d = cost[i, k] - u
            if d < delta[k] - tol * max(abs(u), abs(delta[k]), abs(cost[i, k])):
                delta[k] = d
                hops[k] = hops[j] + 1
                pred[k] = j
                if hops[k] > m:
                    return delta, pred, k  # a path longer than m columns: a negative cycle
                if not in_queue[k]:
                    in_queue[k] = True
                    queue[tail] = k
                    tail = (tail + 1) % (m + 1)
                    size += 1
    return delta, pred, -1


def _cancel(cost, task_of, pred, k):
    """Move the rows along the negative cycle of the predecessors reached from column k."""
    seen = set()
    while k >= 0 and k not in seen:  # walk back until the walk closes a cycle
        seen.add(k)
        k = pred[k]
    if k < 0:
        raise SolverError("the duals cannot be found: no negative cycle behind a long path")
    row_of = np.argsort(task_of)
    cycle, j = [k], pred[k]
    while j != k:
        cycle.append(j)
        j = pred[j]
    moves = [(row_of[j], k) for k, j in zip(cycle, cycle[1:] + cycle[:1], strict=True)]
    change = math.fsum([cost[i, k] for i, k in moves] + [-cost[i, task_of[i]] for i, _ in moves])
    if not change < 0:
        return None  # rounding alone made it look negative
    out = task_of.copy()
    for i, k in moves:
        out[i] = k
    return out


def _permutation(task_of, m: int) -> np.ndarray:
    t = np.asarray(task_of, np.int64)
    if t.shape != (m,) or (m and (t.min() < 0 or t.max() >= m
                                  or (np.bincount(t, minlength=m) != 1).any())):
        raise SolverError("not a permutation of allowed entries")
    return t


def lsap_duals(cost: np.ndarray, indptr: np.ndarray, cols: np.ndarray, task_of: np.ndarray):
    """The optimal assignment reached from ``task_of`` on the allowed entries (CSR), and its duals.

    Returns
    -------
    task_of : ndarray of int64
        ``task_of`` with every negative cycle found cancelled.
    u, v : ndarray
        The dual potentials that prove it minimal.
    cancelled : int
        How many cycles were cancelled (0 when ``task_of`` was optimal).

    Raises
    ------
    SolverError
        If ``task_of`` is not a permutation of allowed entries.
    """
    m = len(cost)
    task_of = _permutation(task_of, m)
    rows = np.repeat(np.arange(m), np.diff(indptr))
    if (np.bincount(rows[cols == task_of[rows]], minlength=m) == 0).any():
        raise SolverError("not a permutation of allowed entries")
    cancelled, tol = 0, ULPS
    while True:
        delta, pred, k = _column_potentials(cost, indptr, cols, task_of, tol)
        if k < 0:
            u = cost[np.arange(m), task_of] - delta[task_of]
            return task_of, (u, delta), cancelled
        better = _cancel(cost, task_of, pred, k)
        if better is not None:
            task_of, cancelled = better, cancelled + 1
        elif tol < MAX_ULPS:
            tol *= 2  # a cycle of rounding only: allow the inequalities a little more
        else:
            raise SolverError("the duals cannot be found: rounding makes a cycle of zero cost "
                              "look negative")


def lsap_duals_dense(cost: np.ndarray, task_of: np.ndarray, k: int = 32):
    """:func:`lsap_duals` for a dense matrix (inf = forbidden), from a sparse start.

    Shortest paths over all m**2 entries cost passes × m**2; instead they run over
    each row's k cheapest entries (and the chosen one), and entries whose reduced
    cost comes out negative are added until none is left.  The result satisfies
    the duals' conditions on every finite entry, exactly as the dense computation.
    """
    m = len(cost)
    task_of = _permutation(task_of, m)
    finite = np.isfinite(cost)
    keep = np.zeros_like(finite)
    if m > k:
        part = np.argpartition(np.where(finite, cost, np.inf), k, axis=1)[:, :k]
        keep[np.arange(m)[:, None], part] = True
    else:
        keep[:] = True
    cancelled = 0
    while True:
        keep[np.arange(m), task_of] = True
        keep &= finite  # a chosen inf entry is then missing: lsap_duals rejects it
        rows, cols = np.nonzero(keep)
        indptr = np.searchsorted(rows, np.arange(m + 1)).astype(np.int64)
        task_of, (u, v), more = lsap_duals(cost, indptr, cols.astype(np.int64), task_of)
        cancelled += more
        with np.errstate(invalid="ignore"):  # inf - inf off the finite entries
            reduced = cost - u[:, None] - v[None, :]
            tol = ULPS * np.maximum(np.abs(cost), np.maximum(np.abs(u)[:, None], np.abs(v)))
        violated = finite & ~keep & (reduced < -tol)
        if not violated.any():
            return task_of, (u, v), cancelled
        keep |= violated
