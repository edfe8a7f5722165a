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

Floats cannot separate two assignments whose exact sums differ by an ulp, so
the last word is exact (:func:`_exact_repair`): only entries whose reduced
cost is within a rounding bound of 0 can lie on a negative cycle, and the same
search over those few, on exact integer weights, cancels every cycle left and
so proves the assignment optimal (``info["repaired"]`` counts the cycles).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from blabench.errors import SolverError

ULPS = np.finfo(float).eps  # the relative slack each inequality may have: about an ulp,
MAX_ULPS = 4 * ULPS  # doubled while rounding alone closes a negative cycle, up to this


@numba.njit(cache=True)
def _pred_cycle(pred):  # pragma: no cover - compiled
    """A column on a cycle of the predecessors, or -1: O(m), each column walked once."""
    mark = np.full(pred.size, -1, dtype=np.int64)
    for s in range(pred.size):
        j = s
        while j >= 0 and mark[j] < 0:
            mark[j] = s
            j = pred[j]
        if j >= 0 and mark[j] == s:
            return j
    return -1


@numba.njit(cache=True)
def _column_potentials(vals, own, indptr, cols, task_of, tol):  # pragma: no cover - compiled
    # vals: each allowed entry's value (CSR order); own: the value of each row's chosen entry.
    # Not compiled (``.py_func``) it runs on Python integers too: delta takes own's dtype.
    m = task_of.size
    row_of = np.empty(m, dtype=np.int64)
    for i in range(m):
        row_of[task_of[i]] = i
    delta = np.zeros_like(own)
    in_queue = np.ones(m, dtype=np.bool_)
    queue = np.empty(m + 1, dtype=np.int64)
    for j in range(m):
        queue[j] = j
    head, tail, size = 0, m, m
    hops = np.zeros(m, dtype=np.int64)  # edges on the current shortest path to each column
    pred = np.full(m, -1, dtype=np.int64)  # the column each one was last reached from
    relaxed = 0
    while size > 0:
        j = queue[head]
        head = (head + 1) % (m + 1)
        size -= 1
        in_queue[j] = False
        i = row_of[j]
        u = own[i] - delta[j]  # the row's potential, as lsap_duals computes it
        for e in range(indptr[i], indptr[i + 1]):
            k = cols[e]
            d = vals[e] - u
            if d < delta[k] - tol * max(abs(u), abs(delta[k]), abs(vals[e])):
                delta[k] = d
                hops[k] = hops[j] + 1
                pred[k] = j
                if hops[k] > m:
                    return delta, pred, k  # a path longer than m columns: a negative cycle
                relaxed += 1
                if relaxed % m == 0:  # a cycle of the predecessors is negative: found sooner
                    c = _pred_cycle(pred)
                    if c >= 0:
                        return delta, pred, c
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
    if t.shape != (m,) or (
        m and (t.min() < 0 or t.max() >= m or (np.bincount(t, minlength=m) != 1).any())
    ):
        raise SolverError("not a permutation of allowed entries")
    return t


def _cancel_cycles(cost, vals, indptr, cols, task_of, tol, max_tol, search=_column_potentials):
    """Cancel the negative cycles that shortest paths over ``vals`` meet.

    Returns
    -------
    task_of, delta, cancelled
        The assignment, the column potentials proving it, how many cycles.
    """
    m = len(cost)
    task_of = _permutation(task_of, m)
    rows = np.repeat(np.arange(m), np.diff(indptr))
    cancelled = 0
    while True:
        chosen = cols == task_of[rows]
        if (np.bincount(rows[chosen], minlength=m) == 0).any():
            raise SolverError("not a permutation of allowed entries")
        own = np.empty(m, dtype=vals.dtype)
        own[rows[chosen]] = vals[chosen]
        delta, pred, k = search(vals, own, indptr, cols, task_of, tol)
        if k < 0:
            return task_of, delta, cancelled
        better = _cancel(cost, task_of, pred, k)
        if better is not None:
            task_of, cancelled = better, cancelled + 1
        elif tol < max_tol:
            tol *= 2  # a cycle of rounding only: allow the inequalities a little more
        else:
            raise SolverError(
                "the duals cannot be found: rounding makes a cycle of zero cost look negative"
            )


def _float_duals(cost, indptr, cols, task_of):
    """:func:`lsap_duals` to float tolerances: ``(task_of, (u, v), cycles cancelled)``."""
    task_of, delta, cancelled = _cancel_cycles(
        cost,
        cost[np.repeat(np.arange(len(cost)), np.diff(indptr)), cols],
        indptr,
        cols,
        task_of,
        ULPS,
        MAX_ULPS,
    )
    return task_of, (cost[np.arange(len(cost)), task_of] - delta[task_of], delta), cancelled


_TINY = 4 * 2.0**-1074  # what rounding 4 * ULPS * top to a subnormal can take off it


def _near_tight(reduced, chosen, top: float):
    """Which entries can lie on a negative cycle, from their float reduced costs (a mask).

    ``err`` bounds the rounding of every reduced cost ``c - u - v`` (at most an
    ulp of each of three numbers no larger than ``top``).  A cycle through an
    entry of exact reduced cost r changes the sum by at least ``r - N - S``,
    with S the chosen entries' and N the negative reduced costs' total size;
    ``bound`` is above S + N, so no entry with ``reduced >= err + bound`` can.
    """
    err = 4 * ULPS * top + _TINY
    low = reduced < err  # the only entries whose exact reduced cost can be negative
    bound = 2 * (np.sum(np.abs(reduced[chosen]) + err) + np.sum(err - reduced[low]))
    return reduced < err + bound


def _integers(values: np.ndarray) -> list[int]:
    """The floats as exact integers in one unit: 2**k for the smallest k that allows it."""
    nonzero = values[values != 0]
    k = int(np.frexp(nonzero)[1].min()) - 53 if nonzero.size else 0
    with np.errstate(over="ignore"):
        scaled = np.ldexp(values, -k)
    if np.isinf(scaled).any():  # beyond the float range there: Python integers do it
        return [
            n << (1075 - d.bit_length()) for n, d in map(float.as_integer_ratio, values.tolist())
        ]
    return list(map(int, scaled.tolist()))


def _exact_repair(cost, rows, cols, task_of, v, top: float):
    """``task_of`` made optimal over these entries (sorted by row) in exact arithmetic.

    Cycle sums do not depend on the potentials, so the column potentials are
    first rounded to multiples of 2**e (e: half an ulp of ``top``): an edge's
    weight ``c[i, j] - v[j]``, less its row's chosen one, is then an integer
    whose size depends on the entries alone.  Where every weight, in the units
    they share, fits with room in 53 bits the compiled search runs on them as
    exact floats; otherwise its Python original runs on Python integers.

    Returns
    -------
    task_of, cancelled
    """
    m = len(cost)
    e = int(np.frexp(top)[1]) - 53
    vs = np.ldexp(np.rint(np.ldexp(v, -e)), e)
    n = rows.size
    both = _integers(np.concatenate([cost[rows, cols], vs[cols]]))
    x = np.array(both[:n], dtype=object) - np.array(both[n:], dtype=object)
    chosen = cols == task_of[rows]
    base = np.zeros(m, dtype=object)
    base[rows[chosen]] = x[chosen]
    x -= base[rows]  # small integers on near-tight entries
    bits = int(np.bitwise_or.reduce(x, initial=0))
    if not bits:
        return task_of, 0  # every weight 0: no cycle can be negative
    x = np.array([w >> ((bits & -bits).bit_length() - 1) for w in x], dtype=object)
    indptr = np.searchsorted(rows, np.arange(m + 1)).astype(np.int64)
    if max(map(abs, x)) * (2 * m + 2) < 2**52:
        task_of, _, cancelled = _cancel_cycles(
            cost, x.astype(float), indptr, cols, task_of, 0.0, 0.0
        )
    else:
        task_of, _, cancelled = _cancel_cycles(
            cost, x, indptr, cols, task_of, 0, 0, _column_potentials.py_func
        )
    return task_of, cancelled


def _notes(cancelled: int, repaired: int) -> dict:
    """What the duals changed, for ``info``."""
    notes = {"cycles_cancelled": cancelled + repaired} if cancelled + repaired else {}
    if repaired:
        notes["repaired"] = (
            f"exact: {repaired} cycle{'s' if repaired > 1 else ''} "
            "cancelled that float duals could not see"
        )
    return notes


def lsap_duals(cost: np.ndarray, indptr: np.ndarray, cols: np.ndarray, task_of: np.ndarray):
    """The optimal assignment reached from ``task_of`` on the allowed entries (CSR), and its duals.

    Returns
    -------
    task_of : ndarray of int64
        ``task_of`` with every negative cycle cancelled: optimal in exact arithmetic.
    u, v : ndarray
        The dual potentials that prove it minimal (to the float tolerances above).
    notes : dict
        ``"cycles_cancelled"`` and ``"repaired"`` (:func:`_notes`) when ``task_of`` was not optimal.

    Raises
    ------
    SolverError
        If ``task_of`` is not a permutation of allowed entries.
    """
    rows = np.repeat(np.arange(len(cost)), np.diff(indptr))
    values = cost[rows, cols]
    top = float(np.abs(values).max(initial=0.0))
    cancelled = repaired = 0
    while True:
        task_of, (u, v), more = _float_duals(cost, indptr, cols, task_of)
        cancelled += more
        reach = max(top, np.abs(u).max(), np.abs(v).max())
        near = _near_tight(values - u[rows] - v[cols], cols == task_of[rows], reach)
        task_of, more = _exact_repair(cost, rows[near], cols[near], task_of, v, reach)
        if not more:
            return task_of, (u, v), _notes(cancelled, repaired)
        repaired += more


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
    top = float(np.abs(cost).max(where=finite, initial=0.0))
    keep = np.zeros_like(finite)
    if m > k:
        part = np.argpartition(np.where(finite, cost, np.inf), k, axis=1)[:, :k]
        keep[np.arange(m)[:, None], part] = True
    else:
        keep[:] = True
    cancelled = repaired = 0
    while True:
        keep[np.arange(m), task_of] = True
        keep &= finite  # a chosen inf entry is then missing: _float_duals rejects it
        rows, cols = np.nonzero(keep)
        indptr = np.searchsorted(rows, np.arange(m + 1)).astype(np.int64)
        task_of, (u, v), more = _float_duals(cost, indptr, cols.astype(np.int64), task_of)
        cancelled += more
        with np.errstate(invalid="ignore"):  # inf - inf off the finite entries
            reduced = cost - u[:, None] - v[None, :]
            tol = ULPS * np.maximum(np.abs(cost), np.maximum(np.abs(u)[:, None], np.abs(v)))
        violated = finite & ~keep & (reduced < -tol)
        if violated.any():
            keep |= violated
            continue
        reach = max(top, np.abs(u).max(), np.abs(v).max())
        near_rows, near_cols = np.nonzero(_near_tight(reduced, (np.arange(m), task_of), reach))
        task_of, more = _exact_repair(cost, near_rows, near_cols, task_of, v, reach)
        if not more:
            return task_of, (u, v), _notes(cancelled, repaired)
        repaired += more
