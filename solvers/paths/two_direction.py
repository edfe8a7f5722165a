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
from solvers.paths.base import PathSolver
from solvers.registry import register

EXACT, LITERAL = 0, 1


@numba.njit(cache=True)
def _gap_search(o, d_r, sees, mode):  # pragma: no cover - compiled
    """Distances and predecessors from one robot to the N boundary points.

    ``o`` holds point–point lengths (inf where blocked), ``d_r`` the Euclidean
    lengths from the robot and ``sees`` whether the robot sees each point.
    """
    n = o.shape[0]
    dist = np.full(n, np.inf)
    prev = np.full(n, UNREACHED, dtype=np.intp)
    settled = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        if sees[k]:
            dist[k] = d_r[k]
            prev[k] = DIRECT
            settled[k] = True
    count = int(settled.sum())
    if count == 0:
        return dist, prev
    t = np.empty(n)
    p = np.empty(n, dtype=np.intp)
    newly = np.zeros(n, dtype=np.bool_)
    while count < n:
        s = np.flatnonzero(settled)  # todo, without its unrolled last element
        newly[:] = False
        for g in range(s.size):  # one phase per gap (a, b) of consecutive todo elements
            a = s[g]
            b = s[g + 1] if g + 1 < s.size else s[0] + n
            if b == a + 1:
                continue
            m_gap = np.inf
            for q in range(a + 1, b):
                ell = q % n
                best, arg = np.inf, UNREACHED
                if mode == EXACT:
                    for h in s:
                        w = o[ell, h]
                        if w < np.inf and dist[h] + w < best:
                            best, arg = dist[h] + w, h
                else:  # the visible settled point of largest unrolled index
                    if o[ell, s[0]] < np.inf:
                        arg = s[0]  # its wrap-around copy s[0] + n is the largest
                    else:
                        for h in s[::-1]:
                            if o[ell, h] < np.inf:
                                arg = h
                                break
                    if arg != UNREACHED:
                        best = dist[arg] + o[ell, arg]
                t[ell], p[ell] = best, arg
                m_gap = min(m_gap, best)
            if m_gap == np.inf:
                continue
            for q in range(a + 1, b):
                ell = q % n
                if t[ell] == np.inf:
                    continue
                if mode == EXACT and t[ell] > m_gap:
                    # Any path to ell through an unsettled gap point u is at least
                    # max(m_gap, |R u|) + |u ell| long.
                    bound = np.inf
                    for q2 in range(a + 1, b):
                        u = q2 % n
                        if u != ell and o[ell, u] < np.inf:
                            bound = min(bound, max(m_gap, d_r[u]) + o[ell, u])
                    if t[ell] > bound:
                        continue
                newly[ell] = True
                dist[ell], prev[ell] = t[ell], p[ell]
        for k in range(n):
            if newly[k]:
                settled[k] = True
                count += 1
    return dist, prev


@numba.njit(cache=True, parallel=True)
def _all_robots(o, d_r, sees, mode):  # pragma: no cover - compiled
    m, n = d_r.shape
    dist = np.empty((m, n))
    prev = np.empty((m, n), dtype=np.intp)
    for i in numba.prange(m):
        dist[i], prev[i] = _gap_search(o, d_r[i], sees[i], mode)
    return dist, prev


@numba.njit(cache=True, parallel=True)
def _via_last_vertex(dist, tv, rt):  # pragma: no cover - compiled
    """Task lengths: the direct segment, else the best last visible vertex."""
    m, n = dist.shape
    lengths = rt.copy()
    last = np.full(rt.shape, DIRECT, dtype=np.intp)
    for i in numba.prange(m):
        for j in range(rt.shape[1]):
            if rt[i, j] < np.inf:
                continue
            best, arg = np.inf, UNREACHED
            for k in range(n):
                c = dist[i, k] + tv[j, k]
                if c < best:
                    best, arg = c, k
            lengths[i, j], last[i, j] = best, arg
    return lengths, last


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

    def boundary_lengths(self):
        """Shortest lengths (m, N) from every robot to every point of V, and predecessors."""
        mode = LITERAL if self.params["variant"] == "literal" else EXACT
        return _all_robots(self._o, self._d_r, self._sees, mode)

    def solve(self):
        g = self._graph
        dist, prev = self.boundary_lengths()
        if self.params["variant"] != "paper-order":
            lengths, last = _via_last_vertex(dist, g.tv, g.rt)
            return lengths, PathTree(g.vertices, g.robots, g.tasks, prev, last)
        pos = self._task_pos
        return dist[:, pos], PathTree(self._nodes, g.robots, g.tasks, prev, prev[:, pos])
