"""``two-direction``: the paper's two-direction path algorithm (its Algorithm 1).

[reconstruction] The paper's algorithm was lost; this is the exact gap
algorithm of ``ALGORITHMS.md`` §1: label-setting inside each gap between
consecutive settled boundary points, with a lower bound valid for that gap
alone.  It runs over the polygon vertices (which lie on the boundary in true
cyclic order); each task-point then takes its direct segment if unblocked, else
its best last visible vertex.

Variants (``two-direction[variant=...]``), kept so the report can say how often
they err:

* ``literal`` — the literal reading: every gap point that sees a settled point
  is settled in the same phase, its first hop being the visible settled point of
  largest unrolled index (fixtures C1 and C2 show it is not exact);
* ``paper-order`` — task-points inside V, ordered by the boundary parameter of
  their nearest boundary point, as the paper describes V (not exact either).
"""

from __future__ import annotations

import numba
import numpy as np

from blabench.geometry import boundary_order, point_point_visibility
from blabench.paths import DIRECT, UNREACHED, PathTree
from blabench.threads import threads_for
from solvers.paths.base import PathSolver
from solvers.registry import register


@numba.njit(cache=True)
def _settle_seen(d_r, sees):  # pragma: no cover - compiled
    n = d_r.size
    dist = np.full(n, np.inf)
    prev = np.full(n, UNREACHED, dtype=np.intp)
    for k in range(n):
        if sees[k]:
            dist[k] = d_r[k]
            prev[k] = DIRECT
    return dist, prev, sees.copy()


@numba.njit(cache=True)
def _gap_ids(settled):  # pragma: no cover - compiled
    """Label each unsettled point with its gap (the settled point before it), -1 if settled."""
    n = settled.size
    gap = np.full(n, -1, dtype=np.intp)
    first = np.flatnonzero(settled)[0]
    current = first
    for q in range(first + 1, first + n):
        k = q % n
        if settled[k]:
            current = k
        else:
            gap[k] = current
    return gap


@numba.njit(cache=True)
def _exact_search(indptr, nbr, wgt, d_r, sees):  # pragma: no cover - compiled
    """The exact gap algorithm from one robot, over a sparse visibility graph.

    ``t[l]`` is kept as the best length through settled points (each newly
    settled point relaxes its neighbours once), so a phase only decides which
    gap points to settle: the gap minimum, and any point no path through an
    unsettled point of its gap can beat.
    """
    n = d_r.size
    dist, prev, settled = _settle_seen(d_r, sees)
    count = int(settled.sum())
    t = np.full(n, np.inf)
    p = np.full(n, UNREACHED, dtype=np.intp)
    newly = np.empty(n, dtype=np.intp)
    for h in range(n):
        if settled[h]:
            for e in range(indptr[h], indptr[h + 1]):
                u = nbr[e]
                if not settled[u] and dist[h] + wgt[e] < t[u]:
                    t[u], p[u] = dist[h] + wgt[e], h
    m_gap = np.full(n, np.inf)
    while 0 < count < n:
        gap = _gap_ids(settled)
        m_gap[:] = np.inf
        for k in range(n):
            if gap[k] >= 0 and t[k] < m_gap[gap[k]]:
                m_gap[gap[k]] = t[k]
        k_new = 0
        for ell in range(n):
            g = gap[ell]
            if g < 0 or t[ell] == np.inf:
                continue
            ok = True
            if t[ell] > m_gap[g]:
                # A path through an unsettled point u of the gap is at least
                # max(m_gap, |R u|) + |u ell| long.
                for e in range(indptr[ell], indptr[ell + 1]):
                    u = nbr[e]
                    if gap[u] == g and max(m_gap[g], d_r[u]) + wgt[e] < t[ell]:
                        ok = False
                        break
            if ok:
                newly[k_new] = ell
                k_new += 1
        for q in range(k_new):
            ell = newly[q]
            settled[ell] = True
            dist[ell], prev[ell] = t[ell], p[ell]
        count += k_new
        for q in range(k_new):
            h = newly[q]
            for e in range(indptr[h], indptr[h + 1]):
                u = nbr[e]
                if not settled[u] and dist[h] + wgt[e] < t[u]:
                    t[u], p[u] = dist[h] + wgt[e], h
        if k_new == 0:  # pragma: no cover - every phase settles each gap's minimum
            break
    return dist, prev


@numba.njit(cache=True)
def _literal_search(o, d_r, sees):  # pragma: no cover - compiled
    """The literal reading: settle every gap point that sees a settled point, at once."""
    n = d_r.size
    dist, prev, settled = _settle_seen(d_r, sees)
    count = int(settled.sum())
    while 0 < count < n:
        s = np.flatnonzero(settled)
        newly = []
        for g in range(s.size):
            a = s[g]
            b = s[g + 1] if g + 1 < s.size else s[0] + n
            for q in range(a + 1, b):
                ell = q % n
                # first hop: the visible settled point of largest unrolled index
                # (s[0]'s wrap-around copy s[0] + n when it is visible)
                arg = s[0] if o[ell, s[0]] < np.inf else UNREACHED
                if arg == UNREACHED:
                    for h in s[::-1]:
                        if o[ell, h] < np.inf:
                            arg = h
                            break
                if arg != UNREACHED:
                    dist[ell], prev[ell] = dist[arg] + o[ell, arg], arg
                    newly.append(ell)
        for ell in newly:
            settled[ell] = True
        count += len(newly)
        if len(newly) == 0:  # pragma: no cover - the boundary edges are always visible
            break
    return dist, prev


@numba.njit(cache=True, parallel=True)
def _all_robots(o, indptr, nbr, wgt, d_r, sees, literal):  # pragma: no cover - compiled
    m, n = d_r.shape
    dist = np.empty((m, n))
    prev = np.empty((m, n), dtype=np.intp)
    for i in numba.prange(m):
        if literal:
            dist[i], prev[i] = _literal_search(o, d_r[i], sees[i])
        else:
            dist[i], prev[i] = _exact_search(indptr, nbr, wgt, d_r[i], sees[i])
    return dist, prev


@numba.njit(cache=True, parallel=True)
def _via_last_vertex(dist, indptr, nbr, wgt, rt):  # pragma: no cover - compiled
    """Task lengths: the direct segment, else the best last visible vertex.

    ``indptr, nbr, wgt`` list the vertices each task-point sees (CSR).
    """
    m = dist.shape[0]
    lengths = rt.copy()
    last = np.full(rt.shape, DIRECT, dtype=np.intp)
    for i in numba.prange(m):
        for j in range(rt.shape[1]):
            if rt[i, j] < np.inf:
                continue
            best, arg = np.inf, UNREACHED
            for e in range(indptr[j], indptr[j + 1]):
                c = dist[i, nbr[e]] + wgt[e]
                if c < best:
                    best, arg = c, nbr[e]
            lengths[i, j], last[i, j] = best, arg
    return lengths, last


def _sparse(o, square=True):
    """CSR adjacency (indptr, neighbours, lengths) of the finite entries (off the diagonal)."""
    finite = np.isfinite(o)
    if square:
        np.fill_diagonal(finite, False)
    rows, cols = np.nonzero(finite)
    indptr = np.searchsorted(rows, np.arange(len(o) + 1)).astype(np.intp)
    return indptr, cols.astype(np.intp), o[rows, cols]


def _euclidean(a, b):
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)


@register
class TwoDirection(PathSolver):
    """The two-direction path algorithm (exact reconstruction, and two literal variants)."""

    name = "two-direction"
    parameters = {"variant": ("exact", "literal", "paper-order")}
    summary = "the paper's Algorithm 1: gap-wise label setting round the boundary"

    def __init__(self, **params):
        super().__init__(**params)
        self.exact = self.params["variant"] == "exact"

    def prepare(self, instance, graph):
        self._graph = graph
        if self.params["variant"] != "paper-order":
            self._nodes = graph.vertices
            self._o = graph.vv
            self._sees = np.isfinite(graph.rv)
            self._d_r = _euclidean(graph.robots, graph.vertices)
            self._adjacency = _sparse(self._o)
            self._task_adjacency = _sparse(graph.tv, square=False)
            return
        # V = polygon vertices and task-points in the order of their boundary parameter.
        coords, kind, index = boundary_order(graph.vertices, graph.tasks)
        n = graph.n
        node = np.where(kind == 0, index, n + index)  # position in [vertices, tasks]
        tt = np.where(point_point_visibility(graph.tasks, graph.tasks, graph.vertices),
                      _euclidean(graph.tasks, graph.tasks), np.inf)
        full = np.block([[graph.vv, graph.tv.T], [graph.tv, tt]])
        self._nodes = coords
        self._o = np.ascontiguousarray(full[np.ix_(node, node)])
        self._sees = np.isfinite(np.hstack([graph.rv, graph.rt]))[:, node]
        self._d_r = _euclidean(graph.robots, coords)
        self._task_pos = np.argsort(node)[n:]  # where task j sits in V
        self._adjacency = _sparse(self._o)

    def boundary_lengths(self):
        """Shortest lengths (m, N) from every robot to every point of V, and predecessors."""
        with threads_for(self._d_r.size):
            return _all_robots(self._o, *self._adjacency, self._d_r, self._sees,
                               self.params["variant"] == "literal")

    def solve(self):
        g = self._graph
        dist, prev = self.boundary_lengths()
        if self.params["variant"] != "paper-order":
            with threads_for(g.rt.size):
                lengths, last = _via_last_vertex(dist, *self._task_adjacency, g.rt)
            return lengths, PathTree(g.vertices, g.robots, g.tasks, prev, last)
        pos = self._task_pos
        return dist[:, pos], PathTree(self._nodes, g.robots, g.tasks, prev, prev[:, pos])
