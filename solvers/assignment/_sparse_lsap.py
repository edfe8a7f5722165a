"""A sparse LSAP kernel: shortest augmenting paths over a CSR graph, compiled with numba.

scipy has no usable sparse LSAP: ``linear_sum_assignment`` is dense (O(m**3)
over all m**2 entries, however few are allowed) and
``scipy.sparse.csgraph.min_weight_full_bipartite_matching`` took 21.7 s on
the ~41k entries <= z* of a geometric m = 2000 matrix, where one dense LSAP
of the whole matrix takes about 1 s.  So the scipy-only install solves the
restricted LSAP of ``bottleneck-linear`` here: the successive shortest
augmenting paths of Jonker–Volgenant / Crouse (the algorithm of scipy's dense
LSAP), with each Dijkstra search over the allowed entries of the rows it
reaches (a binary heap of columns) instead of over all m columns.

It starts from a column reduction (``v[j]`` the column minima, each column
given to the row of its minimum while that row is free) and a row reduction
(``u[i]`` the least reduced cost of row i, a free row given its column when
that column is free), so every reduced cost starts >= 0 and every chosen
entry tight; each free row is then joined by a shortest path in reduced
costs, and the potentials updated as in Crouse's algorithm.  Only assigned
columns nearer than the nearest free column reached go on the heap: that
free column ends the search once nothing nearer is left (ties go to it, so
a search stops as early as it can), and heap operations are most of the
time.

Floats round the reduced costs (they are clamped at 0), so the answer is
only as good as float arithmetic: the caller proves it by its duals and
cancels any cycle rounding left (``_duals.lsap_duals``, through
``_exact.checked``).
"""

from __future__ import annotations

import numba
import numpy as np

from blabench.errors import SolverError


@numba.njit(cache=True, inline="always")
def _push(hd, hj, size, d, j):  # pragma: no cover - compiled
    """Add (d, j) to the binary min-heap of ``size`` entries; the new size."""
    k = size
    while k > 0:
        p = (k - 1) >> 1
        dp = hd[p]
        if d >= dp:
            break
        hd[k] = dp
        hj[k] = hj[p]
        k = p
    hd[k] = d
    hj[k] = j
    return size + 1


@numba.njit(cache=True, inline="always")
def _pop(hd, hj, size):  # pragma: no cover - compiled
    """Remove the root of a heap of ``size`` entries (the caller read it); the new size."""
    size -= 1
    d = hd[size]
    j = hj[size]
    k = 0
    while True:
        c = 2 * k + 1
        if c >= size:
            break
        dc = hd[c]
        if c + 1 < size and hd[c + 1] < dc:
            c += 1
            dc = hd[c]
        if dc >= d:
            break
        hd[k] = dc
        hj[k] = hj[c]
        k = c
    hd[k] = d
    hj[k] = j
    return size


@numba.njit(cache=True)
def _reduced_start(indptr, cols, vals):  # pragma: no cover - compiled
    """(status, u, v, col4row, row4col) after the column and row reductions (status 1: none)."""
    m = indptr.size - 1
    inf = np.inf
    u = np.zeros(m)
    v = np.full(m, inf)
    col4row = np.full(m, -1, dtype=np.int64)
    row4col = np.full(m, -1, dtype=np.int64)
    argrow = np.full(m, -1, dtype=np.int64)
    for i in range(m):  # column reduction
        for e in range(indptr[i], indptr[i + 1]):
            j = cols[e]
            if vals[e] < v[j]:
                v[j] = vals[e]
                argrow[j] = i
    for j in range(m):
        if argrow[j] < 0:
            return 1, u, v, col4row, row4col  # a column without an allowed entry
        i = argrow[j]
        if col4row[i] < 0:
            col4row[i] = j
            row4col[j] = i
    for i in range(m):  # row reduction: c - v >= 0 exactly, so u = its minimum keeps it so
        if indptr[i] == indptr[i + 1]:
            return 1, u, v, col4row, row4col
        best, bj = inf, -1
        for e in range(indptr[i], indptr[i + 1]):
            j = cols[e]
            r = vals[e] - v[j]
            if r < best or (r == best and row4col[j] < 0):
                best, bj = r, j
        if col4row[i] >= 0:
            continue  # its own column is tight at 0, the least reduced cost
        u[i] = best
        if row4col[bj] < 0:
            col4row[i] = bj
            row4col[bj] = i
    return 0, u, v, col4row, row4col


@numba.njit(cache=True)
def _sparse_sap(indptr, cols, vals):  # pragma: no cover - compiled
    """(status, task_of, u, v): status 0 optimal (to float rounding), 1 no perfect matching."""
    status, u, v, col4row, row4col = _reduced_start(indptr, cols, vals)
    if status:
        return 1, col4row, u, v
    return _augment(indptr, cols, vals, u, v, col4row, row4col)


@numba.njit(cache=True)
def _augment(indptr, cols, vals, u, v, col4row, row4col):  # pragma: no cover - compiled
    """Join every free row by a shortest augmenting path; (status, task_of, u, v) as above.

    The potentials must leave every reduced cost >= 0 and every chosen entry tight.
    """
    m = indptr.size - 1
    inf = np.inf
    nnz = cols.size
    hd = np.empty(nnz + 1)
    hj = np.empty(nnz + 1, dtype=np.int64)
    dist = np.full(m, inf)
    path = np.full(m, -1, dtype=np.int64)
    scanned = np.zeros(m, dtype=np.bool_)
    touched = np.empty(m, dtype=np.int64)
    done_cols = np.empty(m, dtype=np.int64)
    done_rows = np.empty(m, dtype=np.int64)
    for cur in range(m):
        if col4row[cur] >= 0:
            continue
        n_touched, n_cols, n_rows, size = 0, 0, 0, 0
        i, low, sink = cur, 0.0, -1
        free_d, free_j = inf, -1  # the nearest free column reached: the sink once nothing is nearer
        while sink < 0:
            done_rows[n_rows] = i
            n_rows += 1
            ui = u[i]
            for e in range(indptr[i], indptr[i + 1]):
                j = cols[e]
                if scanned[j]:
                    continue
                r = low + max(vals[e] - ui - v[j], 0.0)
                if r < dist[j]:
                    if dist[j] == inf:
                        touched[n_touched] = j
                        n_touched += 1
                    dist[j] = r
                    path[j] = i
                    if row4col[j] < 0:
                        if r < free_d:
                            free_d, free_j = r, j
                    elif r < free_d:  # no column at free_d or beyond is scanned before the sink
                        size = _push(hd, hj, size, r, j)
            j = -1
            while size > 0 and hd[0] < free_d:
                d, jj = hd[0], hj[0]
                size = _pop(hd, hj, size)
                if not scanned[jj] and d == dist[jj]:
                    j = jj
                    break
            if j < 0:  # a tie goes to the free column
                if free_j < 0:
                    return 1, col4row, u, v  # the free row reaches no free column
                j = free_j
            low = dist[j]
            scanned[j] = True
            done_cols[n_cols] = j
            n_cols += 1
            if row4col[j] < 0:
                sink = j
            else:
                i = row4col[j]
        u[cur] += low
        for k in range(1, n_rows):
            i = done_rows[k]
            u[i] += low - dist[col4row[i]]
        for k in range(n_cols):
            j = done_cols[k]
            v[j] -= low - dist[j]
        j = sink
        while True:  # flip the augmenting path
            i = path[j]
            row4col[j] = i
            nxt = col4row[i]
            col4row[i] = j
            if i == cur:
                break
            j = nxt
        for k in range(n_touched):
            j = touched[k]
            dist[j] = inf
            scanned[j] = False
    return 0, col4row, u, v


@numba.njit(cache=True)
def _auction(indptr, cols, vals, eps, last, factor, budget):  # pragma: no cover - compiled
    """Column prices from a forward auction (Bertsekas) with eps-scaling, down to ``last``.

    Each phase, every row bids for the column of its least ``cost + price``, raising
    that price by the gap to its second least plus eps (a row with one entry by the
    cost range); eps shrinks by ``factor`` a phase.  The prices are near the optimal
    column potentials (within eps of complementary slackness), not exact: they only
    start the exact search (:func:`_warm_start`).  Returns (prices, bids), bids -1 past
    ``budget`` bids in a phase (a price war, or no perfect matching: prices rise forever).
    """
    m = indptr.size - 1
    price = np.zeros(m)
    col4row = np.full(m, -1, dtype=np.int64)
    row4col = np.full(m, -1, dtype=np.int64)
    queue = np.empty(m, dtype=np.int64)
    span = vals.max() - vals.min() + eps
    total = 0
    while True:
        col4row[:] = -1
        row4col[:] = -1
        for i in range(m):
            queue[i] = i
        head, size, bids = 0, m, 0
        while size > 0:
            bids += 1
            if bids > budget:
                return price, -1
            i = queue[head]
            head = (head + 1) % m
            size -= 1
            w1, w2, best = np.inf, np.inf, -1
            for e in range(indptr[i], indptr[i + 1]):
                w = vals[e] + price[cols[e]]
                if w < w1:
                    w1, w2, best = w, w1, cols[e]
                elif w < w2:
                    w2 = w
            price[best] += (w2 - w1 if w2 < np.inf else span) + eps
            old = row4col[best]
            row4col[best] = i
            col4row[i] = best
            if old >= 0:
                col4row[old] = -1
                queue[(head + size) % m] = old
                size += 1
        total += bids
        if eps <= last:
            return price, total
        eps = max(eps / factor, last)


@numba.njit(cache=True)
def _warm_start(indptr, cols, vals, v):  # pragma: no cover - compiled
    """(u, col4row, row4col) for column potentials v: each row its least reduced cost.

    ``u[i] = min(c - v)`` over row i leaves every reduced cost >= 0 (as the row
    reduction of :func:`_reduced_start`); a row keeps the column of that minimum
    when no other row has it, so the chosen entries are tight and the rest of the
    rows are joined by :func:`_augment`.
    """
    m = indptr.size - 1
    u = np.empty(m)
    col4row = np.full(m, -1, dtype=np.int64)
    row4col = np.full(m, -1, dtype=np.int64)
    for i in range(m):
        best, bj = np.inf, -1
        for e in range(indptr[i], indptr[i + 1]):
            r = vals[e] - v[cols[e]]
            if r < best or (r == best and row4col[cols[e]] < 0):
                best, bj = r, cols[e]
        u[i] = best
        if row4col[bj] < 0:
            col4row[i] = bj
            row4col[bj] = i
    return u, col4row, row4col


AUCTION_FROM = 4000
"""From this many rows the search starts from auction prices (:func:`_sparse_sap_auction`)."""
AUCTION_BIDS = 256
"""Bids a row, on average, that one auction phase may take before the plain start is used."""


@numba.njit(cache=True)
def _sparse_sap_auction(indptr, cols, vals):  # pragma: no cover - compiled
    """:func:`_sparse_sap` started from the potentials of an auction (eps-scaling).

    From the column and row reductions alone, on a PCM of m = 10000 (about 280
    entries <= z* a row) the search of each free row scans ~2300 columns: the
    last free rows are joined by long paths.  Near-optimal column potentials make
    the distances to a free column small, and so the searches short: measured on
    a 4000 x 4000 block of that PCM, 18 s from the reductions, 3.4 s from the
    auction (2.0 of them its bids).  Where the auction overruns its budget of
    bids the reductions start it after all.
    """
    m = indptr.size - 1
    span = vals.max() - vals.min() if vals.size else 0.0
    if span > 0:  # (equal entries: any perfect matching is optimal, and no eps would do)
        price, bids = _auction(indptr, cols, vals, span / 8, span * 1e-2 / m, 8.0, AUCTION_BIDS * m)
        if bids >= 0:
            u, col4row, row4col = _warm_start(indptr, cols, vals, -price)
            return _augment(indptr, cols, vals, u, -price, col4row, row4col)
    return _sparse_sap(indptr, cols, vals)


def sparse_lsap(indptr: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> np.ndarray:
    """The minimum-sum perfect matching of a CSR graph's entries (to float rounding).

    Parameters
    ----------
    indptr, cols : ndarray of int64
        Rows 0..m-1 over columns 0..m-1; no column twice in a row.
    vals : ndarray of float
        The finite value of each entry.

    Returns
    -------
    task_of : ndarray of int64
        The column of each row.

    Raises
    ------
    SolverError
        If the entries hold no perfect matching.
    """
    indptr = np.ascontiguousarray(indptr, dtype=np.int64)
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    vals = np.ascontiguousarray(vals, dtype=np.float64)
    if not np.isfinite(vals).all():
        raise SolverError("the sparse LSAP takes finite entries (leave a forbidden one out)")
    sap = _sparse_sap_auction if indptr.size > AUCTION_FROM else _sparse_sap
    status, task_of, _, _ = sap(indptr, cols, vals)
    if status:
        raise SolverError("the allowed entries hold no perfect matching")
    return task_of
