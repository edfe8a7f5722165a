"""``elimination``: ref [23]'s elimination method, the lexicographic bottleneck (LexBAP).

[reconstruction] The method repeatedly takes the largest uneliminated entry and
selects it if eliminating it leaves no m independent entries
(``docs/algorithms/assignment.rst``). Done as reverse-delete: keep a perfect
matching of the remaining entries and visit entries in descending order; an
entry outside the matching is eliminated for free; a matched entry is removed
and the matching repaired by one augmenting-path search; if no repair exists the
entry is essential — it is selected and the rest of its row and column dropped.
The start is the bottleneck matching, so every entry above z* goes for free.
Deleting tied entries one by one is order-dependent and not exact, so a value
shared by several entries is settled at once by a 0/1 LSAP (see
``_fewest_at_level``).
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.optimize import linear_sum_assignment

from solvers.assignment._duals import lsap_duals
from solvers.assignment._matching import bottleneck_threshold, csr_at_most
from solvers.assignment.base import AssignmentSolver
from solvers.registry import register


@numba.njit(cache=True)
def _repair(alive, match_row, match_col, start, free_col, seen, stack, via):  # pragma: no cover
    """Augment from the free row ``start`` to ``free_col`` over alive entries (DFS)."""
    m = alive.shape[0]
    seen[:] = False
    seen[start] = True
    sp = 0
    stack[0] = start
    nxt = np.zeros(m, dtype=np.int64)  # the next column each stacked row tries
    while sp >= 0:
        i = stack[sp]
        moved = False
        while nxt[i] < m:
            j = nxt[i]
            nxt[i] += 1
            if not alive[i, j]:
                continue
            if j == free_col:
                via[sp] = j
                for k in range(sp, -1, -1):
                    match_row[stack[k]] = via[k]
                    match_col[via[k]] = stack[k]
                return True
            i2 = match_col[j]
            if i2 >= 0 and not seen[i2]:
                seen[i2] = True
                via[sp] = j
                sp += 1
                stack[sp] = i2
                moved = True
                break
        if not moved:
            sp -= 1
    return False


@numba.njit(cache=True)
def _reverse_delete(alive, order, tied, start, match_row, match_col):  # pragma: no cover
    """Visit ``order[start:]`` until the first entry of a tied value; return its position."""
    m = alive.shape[0]
    seen = np.empty(m, dtype=np.bool_)
    stack = np.empty(m, dtype=np.int64)
    via = np.empty(m, dtype=np.int64)
    for k in range(start, order.size):
        if tied[k]:
            return k
        i, j = order[k] // m, order[k] % m
        if not alive[i, j]:
            continue
        alive[i, j] = False
        if match_row[i] != j:
            continue  # eliminated for free
        match_row[i] = -1
        match_col[j] = -1
        if _repair(alive, match_row, match_col, i, j, seen, stack, via):
            continue
        # essential: every remaining perfect matching uses it
        alive[i, :] = False
        alive[:, j] = False
        alive[i, j] = True
        match_row[i] = j
        match_col[j] = i
    return order.size


def _fewest_at_level(cost, alive, w):
    """Keep only the entries some assignment with the fewest entries equal to w can use.

    An LSAP that charges 1 for each alive entry equal to w finds the fewest; its
    duals give every entry a reduced cost, and complementary slackness says the
    entries with a positive one are in no such assignment: they are deleted.
    Every perfect matching of what remains then has the fewest w-entries.
    """
    c = np.where(alive, (cost == w).astype(float), np.inf)
    task_of = linear_sum_assignment(c)[1]
    indptr, cols = csr_at_most(c, 1.0, False)
    task_of, (u, v), _ = lsap_duals(c, indptr, cols, task_of)
    alive &= ~(c - u[:, None] - v[None, :] > 0.5)  # reduced costs are integers here
    m = len(cost)
    rows = np.asarray(task_of, dtype=np.int64)
    cols_of = np.empty(m, dtype=np.int64)
    cols_of[rows] = np.arange(m)
    return rows, cols_of


@register
class Elimination(AssignmentSolver):
    """Lexicographic bottleneck: minimise the largest cost, then the second largest, ..."""

    name = "elimination"
    objective = "lexicographic"
    summary = "ref [23]'s elimination method (LexBAP) by incremental reverse-delete"

    def solve(self):
        cost = self.cost
        z, (rows, cols), _, _ = bottleneck_threshold(cost)
        flat = cost.ravel()
        order = np.argsort(-flat, kind="stable")
        order = order[flat[order] <= z]
        values = flat[order]
        # A value shared by several entries is a tie: deleting them one by one in
        # some order is not exact, so such a level is settled at once.
        tied = np.zeros(order.size, dtype=bool)
        same = values[1:] == values[:-1]
        tied[1:] |= same
        tied[:-1] |= same
        alive = cost <= z  # entries above z* are eliminated for free
        k, levels = 0, 0
        while True:
            k = _reverse_delete(alive, order, tied, k, rows, cols)
            if k >= order.size:
                break
            w = values[k]
            rows, cols = _fewest_at_level(cost, alive, w)
            levels += 1
            while k < order.size and values[k] == w:
                k += 1
        return rows, "optimal", {"bottleneck": z, "tied_levels": levels}
