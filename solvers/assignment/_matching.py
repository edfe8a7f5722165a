"""Bipartite matching kernels shared by the threshold-based assignment solvers.

scipy's ``maximum_bipartite_matching`` takes exponential time on layered graphs
(scipy issue #26147; ``docs/algorithms/assignment.rst``), so this is Hopcroft–Karp with
dead-end marking, compiled with numba, warm-started from a given matching.
Graphs are CSR arrays ``(indptr, cols)`` over rows 0..m-1 and columns 0..m-1.
"""

from __future__ import annotations

import numba
import numpy as np

_INF = np.iinfo(np.int64).max


@numba.njit(cache=True)
def csr_at_most(cost, t, strict):  # pragma: no cover - compiled
    """CSR of the entries ``<= t`` (``< t`` when strict) of a dense matrix."""
    m = cost.shape[0]
    indptr = np.zeros(m + 1, dtype=np.int64)
    for i in range(m):
        c = 0
        for j in range(m):
            x = cost[i, j]
            if x < t or (not strict and x == t):
                c += 1
        indptr[i + 1] = indptr[i] + c
    cols = np.empty(indptr[m], dtype=np.int64)
    for i in range(m):
        k = indptr[i]
        for j in range(m):
            x = cost[i, j]
            if x < t or (not strict and x == t):
                cols[k] = j
                k += 1
    return indptr, cols


@numba.njit(cache=True)
def csr_values_at_most(cost, ts, most):  # pragma: no cover - compiled
    """CSR ``(indptr, cols, vals)`` of the entries ``<= ts[k]`` of a dense matrix, and k.

    ``ts`` ascend; k is the last of them below which there are at most ``most``
    entries (0 if none), found by counting in the same pass that sizes the CSR.
    """
    m, n = cost.shape[0], ts.size
    last = ts[n - 1]
    per_row = np.zeros((m, n), dtype=np.int64)
    for i in range(m):
        for j in range(m):
            x = cost[i, j]
            if x <= last:
                k = 0
                while x > ts[k]:
                    k += 1
                per_row[i, k] += 1
    total, level = 0, 0
    for k in range(n):
        total += per_row[:, k].sum()
        if total > most:
            break
        level = k
    t = ts[level]
    indptr = np.zeros(m + 1, dtype=np.int64)
    for i in range(m):
        indptr[i + 1] = indptr[i] + per_row[i, : level + 1].sum()
    cols = np.empty(indptr[m], dtype=np.int64)
    vals = np.empty(indptr[m])
    for i in range(m):
        k = indptr[i]
        for j in range(m):
            x = cost[i, j]
            if x <= t:
                cols[k] = j
                vals[k] = x
                k += 1
    return indptr, cols, vals, level


@numba.njit(cache=True)
def threshold_bounds(cost):  # pragma: no cover - compiled
    """(largest finite entry or -inf, max(max row minimum, max column minimum)), in one pass."""
    m = cost.shape[0]
    top = -np.inf
    col_min = np.full(m, np.inf)
    lb = -np.inf
    for i in range(m):
        row_min = np.inf
        for j in range(m):
            x = cost[i, j]
            if x < row_min:
                row_min = x
            if x < col_min[j]:
                col_min[j] = x
            if x > top and x < np.inf:
                top = x
        lb = max(lb, row_min)
    for j in range(m):
        lb = max(lb, col_min[j])
    return top, lb


@numba.njit(cache=True)
def hopcroft_karp(indptr, cols, match_row, match_col):  # pragma: no cover - compiled
    """Grow a matching to maximum size in place; return its size.

    ``match_row[i]`` is the column of row i or -1, ``match_col`` the inverse.
    """
    m = match_row.size
    dist = np.empty(m, dtype=np.int64)
    queue = np.empty(m, dtype=np.int64)
    ptr = np.empty(m, dtype=np.int64)
    stack = np.empty(m, dtype=np.int64)
    chosen = np.empty(m, dtype=np.int64)
    size = 0
    for i in range(m):
        if match_row[i] >= 0:
            size += 1
    while True:
        head, tail = 0, 0
        for i in range(m):
            if match_row[i] < 0:
                dist[i] = 0
                queue[tail] = i
                tail += 1
            else:
                dist[i] = _INF
        found = False
        while head < tail:
            i = queue[head]
            head += 1
            for e in range(indptr[i], indptr[i + 1]):
                i2 = match_col[cols[e]]
                if i2 < 0:
                    found = True
                elif dist[i2] == _INF:
                    dist[i2] = dist[i] + 1
                    queue[tail] = i2
                    tail += 1
        if not found:
            return size
        for i in range(m):
            ptr[i] = indptr[i]
        for i0 in range(m):
            if match_row[i0] >= 0:
                continue
            sp = 0
            stack[0] = i0
            while sp >= 0:
                i = stack[sp]
                pushed = False
                while ptr[i] < indptr[i + 1]:
                    j = cols[ptr[i]]
                    ptr[i] += 1
                    i2 = match_col[j]
                    if i2 < 0:
                        chosen[sp] = j
                        for k in range(sp, -1, -1):  # flip the augmenting path
                            match_row[stack[k]] = chosen[k]
                            match_col[chosen[k]] = stack[k]
                        size += 1
                        sp = -1
                        pushed = True
                        break
                    if dist[i2] == dist[i] + 1:
                        chosen[sp] = j
                        sp += 1
                        stack[sp] = i2
                        pushed = True
                        break
                if not pushed:
                    dist[i] = _INF  # a dead end for the rest of this phase
                    sp -= 1


@numba.njit(cache=True)
def konig_cover(indptr, cols, match_row, match_col):  # pragma: no cover - compiled
    """A minimum vertex cover from a maximum matching (König).

    Returns (cover_rows, cover_cols): rows not reached and columns reached by
    alternating paths from the unmatched rows.
    """
    m = match_row.size
    seen_row = np.zeros(m, dtype=np.bool_)
    seen_col = np.zeros(m, dtype=np.bool_)
    queue = np.empty(m, dtype=np.int64)
    head, tail = 0, 0
    for i in range(m):
        if match_row[i] < 0:
            seen_row[i] = True
            queue[tail] = i
            tail += 1
    while head < tail:
        i = queue[head]
        head += 1
        for e in range(indptr[i], indptr[i + 1]):
            j = cols[e]
            if not seen_col[j]:
                seen_col[j] = True
                i2 = match_col[j]
                if i2 >= 0 and not seen_row[i2]:
                    seen_row[i2] = True
                    queue[tail] = i2
                    tail += 1
    return ~seen_row, seen_col


@numba.njit(cache=True)
def csr_filter(indptr, cols, vals, t, strict):  # pragma: no cover - compiled
    """The sub-CSR of entries ``<= t`` (``< t`` when strict) of a CSR with values."""
    m = indptr.size - 1
    keep = np.empty(cols.size, dtype=np.bool_)
    for e in range(cols.size):
        keep[e] = vals[e] < t or (not strict and vals[e] == t)
    out_ptr = np.zeros(m + 1, dtype=np.int64)
    for i in range(m):
        out_ptr[i + 1] = out_ptr[i] + keep[indptr[i] : indptr[i + 1]].sum()
    return out_ptr, cols[keep], vals[keep]


def empty_matching(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Arrays (match_row, match_col) of an empty matching."""
    return np.full(m, -1, dtype=np.int64), np.full(m, -1, dtype=np.int64)


def _grow(indptr, cols, m, warm):
    rows, colm = empty_matching(m) if warm is None else (warm[0].copy(), warm[1].copy())
    return hopcroft_karp(indptr, cols, rows, colm), rows, colm


def max_matching(cost: np.ndarray, t: float, strict: bool = False, warm=None):
    """A maximum matching of the graph of entries ``<= t`` (``< t`` if strict).

    Parameters
    ----------
    warm : (match_row, match_col), optional
        A matching of a subgraph to grow from (it is copied).

    Returns
    -------
    size, match_row, match_col, (indptr, cols)
    """
    indptr, cols = csr_at_most(cost, t, strict)
    size, rows, colm = _grow(indptr, cols, len(cost), warm)
    return size, rows, colm, (indptr, cols)


def _largest(cost, match_row):
    return cost[np.arange(len(cost)), match_row].max()


GALLOP_BATCH = 7
"""Gallop thresholds tested per pass over the dense matrix (lb, lb + step, ... lb + 32 step)."""
GALLOP_ENTRIES = 64
"""A batch stops short of a threshold with more entries than this many a row (unless its first)."""


def bottleneck_threshold(cost: np.ndarray):
    """z*, the smallest t such that the entries <= t hold a perfect matching.

    The threshold gallops up from the lower bound max(max row-minimum, max
    column-minimum) until it is feasible (lb, lb + step, lb + 2 step, lb + 4
    step, ...), then bisects on the sorted entries in between, over the sparse
    graph of entries below the feasible threshold.  One pass over the dense
    matrix takes the entries up to the last of :data:`GALLOP_BATCH` gallop
    thresholds (fewer where the pass that counts them finds more than
    :data:`GALLOP_ENTRIES` a row below the last, so that entries far above a
    feasible first threshold are not all copied); the thresholds of the batch
    are tested on filtered copies of that sparse graph, so a feasible
    threshold a few doublings up costs one pass, not one each.  Every test
    grows the matching of the largest threshold found infeasible.  The
    bisection runs between lb (z* is no smaller) and the largest entry of the
    last perfect matching found (nor larger), so z* = lb costs no bisection.

    Returns
    -------
    z : float
        The bottleneck value, or ``inf`` if there is no finite perfect matching.
    perfect : (match_row, match_col)
        A perfect matching of entries <= z.
    below : (size, match_row, match_col, (indptr, cols))
        A maximum matching of the entries < z, with their graph (for the cover).
    at_most : (indptr, cols)
        The graph of entries <= z (for the restricted LSAP and its duals).
    """
    m = len(cost)
    none = np.inf, None, None, None
    if m == 0:
        return none
    top, lb = (float(x) for x in threshold_bounds(np.ascontiguousarray(cost, dtype=float)))
    if not lb <= top:  # no finite entry, or a row or column without one
        return none
    lo, warm = -np.inf, None
    # Python floats: near 1e308 a step past the top is inf, then min'd to it (a numpy
    # scalar would say so in a RuntimeWarning)
    step = max((top - lb) / 1024, float(np.finfo(float).eps) * max(abs(lb), 1.0))
    points = [lb]
    while points[-1] < top:
        points.append(min(lb + step, top))
        step *= 2
    feasible = None
    first = 0
    while first < len(points):
        *dense, last = csr_values_at_most(
            cost, np.array(points[first : first + GALLOP_BATCH]), GALLOP_ENTRIES * m
        )
        batch = points[first : first + last + 1]
        first += len(batch)
        for t in batch:
            indptr, cols, vals = dense if t == batch[-1] else csr_filter(*dense, t, False)
            size, rows, colm = _grow(indptr, cols, m, warm)
            if size == m:
                feasible = (rows, colm)
                break
            lo, warm = t, (rows, colm)
        if feasible is not None:
            break
    else:
        return none
    perfect = feasible
    # z* >= lb, and z* <= the largest entry of any perfect matching found
    cands = np.unique(vals[(vals > lo) & (vals >= lb) & (vals <= _largest(cost, perfect[0]))])
    a, b = 0, len(cands) - 1  # cands[b] is feasible; every t <= lo is not
    while a < b:
        k = (a + b) // 2
        sub = csr_filter(indptr, cols, vals, cands[k], False)
        size, rows, colm = _grow(sub[0], sub[1], m, warm)
        if size == m:
            b, perfect = int(np.searchsorted(cands, _largest(cost, rows))), (rows, colm)
        else:
            a, warm = k + 1, (rows, colm)
    z = float(cands[b])
    below_ptr, below_cols, _ = csr_filter(indptr, cols, vals, z, True)
    size, rows, colm = _grow(below_ptr, below_cols, m, warm)
    at_most = csr_filter(indptr, cols, vals, z, False)[:2]
    return z, perfect, (size, rows, colm, (below_ptr, below_cols)), at_most
