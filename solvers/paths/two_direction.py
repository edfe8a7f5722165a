"""``two-direction``: the paper's two-direction path algorithm (its Algorithm 1).

What is whose:

* **The paper's**: V, the points met in order round the boundary; the points a
  robot sees directly settled first; phases that each work only on the indices
  strictly between two consecutive settled points (a *gap*), several points of a
  gap possibly settled in one phase; the claim that this is exact and faster
  than Dijkstra.
* **[reconstruction] the project's** (the algorithm was lost): the exact gap
  algorithm of docs/algorithms/two-direction.rst -- label setting inside each gap, with a
  lower bound valid for that gap alone.  It runs over the polygon vertices only
  (they lie on the boundary in true cyclic order); each task-point then takes
  its direct segment if unblocked, else its best last visible vertex.  Both
  rest on a shortest path to a gap point bending only at that gap's points or
  on settled paths (the reasoning is in docs/algorithms/two-direction.rst).
* **This implementation's choices** (``exact``): each gap is label-set to the
  end on its own, with a small heap of its points (Dijkstra restricted to the
  gap, seeded by the settled points' edges), instead of phase by phase over
  every gap: the same lengths, since by the reasoning above a gap's labels never
  depend on another gap, in O(E log n) a robot instead of O(n + E) a phase
  (the tests check every vertex length against csgraph, at scales 1, 1e6 and
  1e-3; the lengths came out bit for bit those of the phase-by-phase search on
  104 generated instances).  And a concave polygon vertex
  (interior angle over 180 degrees) is a sink: it gets its length but never
  relaxes its edges, and a task-point's last vertex is looked for among convex
  vertices only -- a path bending at a concave vertex can be shortened right
  next to it (the textbook fact behind reduced visibility graphs), so no
  shortest path bends there.  A vertex within 1e-9 of straight counts as
  convex (a bend point), the safe side.

Variants (``two-direction[variant=...]``), kept so the report can say how often
they err:

* ``literal`` -- the literal reading: every gap point that sees a settled point
  is settled in the same phase, its first hop being the visible settled point of
  largest unrolled index (fixtures C1 and C2 show it is not exact);
* ``paper-order`` -- task-points inside V, ordered by the boundary parameter of
  their nearest boundary point, as the paper describes V (not exact either).
  It runs the gap algorithm phase by phase, as first written (``_phase_search``),
  every newly settled point relaxing every unsettled one: over a V out of true
  boundary order a gap's labels do depend on other gaps (gap by gap, about 10 %
  of its lengths on generated instances come out otherwise), and this keeps
  its errors those of the reading it stands for.
"""

from __future__ import annotations

import numba
import numpy as np

from blabench.geometry import boundary_order, point_point_visibility
from blabench.paths import DIRECT, UNREACHED, LastVertices, PathTree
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
def _phase_search(indptr, nbr, wgt, d_r, sees):  # pragma: no cover - compiled
    """The gap algorithm phase by phase from one robot (the paper-order variant).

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


@numba.njit(cache=True, inline="always")
def _push(key, node, size, k, v):  # pragma: no cover - compiled
    """Add (k, v) to the 4-ary heap of ``size`` entries; returns the new size."""
    q = size
    while q > 0:
        parent = (q - 1) >> 2
        if key[parent] <= k:
            break
        key[q], node[q] = key[parent], node[parent]
        q = parent
    key[q], node[q] = k, v
    return size + 1


@numba.njit(cache=True, inline="always")
def _pop(key, node, size):  # pragma: no cover - compiled
    """Drop the root of the 4-ary heap of ``size`` entries; returns the new size."""
    size -= 1
    k, v = key[size], node[size]
    q = 0
    while True:
        child = 4 * q + 1
        if child >= size:
            break
        best, kb = child, key[child]
        for r in range(child + 1, min(child + 4, size)):
            if key[r] < kb:
                best, kb = r, key[r]
        if k <= kb:
            break
        key[q], node[q] = kb, node[best]
        q = best
    key[q], node[q] = k, v
    return size


@numba.njit(cache=True)
def _exact_search(indptr, nbr, wgt, d_r, sees, bends, dist, prev):  # pragma: no cover
    """The exact gap algorithm from one robot, gap by gap; fills ``dist`` and ``prev``.

    The points the robot sees are settled first, and their edges give every
    other point its best length through settled points (``T`` of the gap
    algorithm).  Then each gap -- the run of unsettled points between two
    consecutive settled ones in boundary order -- is label-set to the end with a
    heap of its own (lazy: an entry is dropped when popped if it is out of date),
    a point settled in a gap relaxing only the unsettled points of that gap.
    Only ``bends`` points (convex vertices) relax their edges.
    """
    n = d_r.size
    gap = np.empty(n, dtype=np.intp)  # the gap's first point; -1 once settled
    first = -1
    for k in range(n):
        if sees[k]:
            dist[k], prev[k], gap[k] = d_r[k], DIRECT, -1
            if first < 0:
                first = k
        else:
            dist[k], prev[k], gap[k] = np.inf, UNREACHED, 0
    if first < 0:
        return
    g = first
    for q in range(first + 1, first + n):
        k = q - n if q >= n else q
        if gap[k] < 0:
            g = -1
        else:
            if g < 0:
                g = k
            gap[k] = g
    for h in range(n):
        if gap[h] < 0 and bends[h]:
            for e in range(indptr[h], indptr[h + 1]):
                u = nbr[e]
                if gap[u] >= 0 and dist[h] + wgt[e] < dist[u]:
                    dist[u], prev[u] = dist[h] + wgt[e], h
    key = np.empty(n + indptr[n])  # every push is a point or an improving edge
    node = np.empty(n + indptr[n], dtype=np.intp)
    q = first + 1
    while q < first + n:
        g = gap[q - n if q >= n else q]
        if g < 0:
            q += 1
            continue
        size = 0
        while q < first + n:  # the gap's points, in boundary order
            k = q - n if q >= n else q
            if gap[k] != g:
                break
            if bends[k] and dist[k] < np.inf:
                size = _push(key, node, size, dist[k], k)
            q += 1
        while size > 0:
            d, ell = key[0], node[0]
            size = _pop(key, node, size)
            if gap[ell] != g or d > dist[ell]:
                continue
            gap[ell] = -1
            for e in range(indptr[ell], indptr[ell + 1]):
                u = nbr[e]
                c = d + wgt[e]
                if gap[u] == g and c < dist[u]:
                    dist[u], prev[u] = c, ell
                    if bends[u]:
                        size = _push(key, node, size, c, u)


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


EXACT, LITERAL, PHASES = 0, 1, 2
"""Which search ``_all_robots`` runs: gap by gap, the literal reading, phase by phase."""


@numba.njit(cache=True, inline="always")
def _distance(ax, ay, bx, by):  # pragma: no cover - compiled
    """|AB| as scipy's cdist and np.linalg.norm give it, bit for bit (the tests check)."""
    dx, dy = ax - bx, ay - by
    return np.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True, parallel=True)
def _all_robots(
    o, indptr, nbr, wgt, robots, nodes, sees, bends, search
):  # pragma: no cover - compiled
    """Every robot's search; its lengths to the nodes are made a row at a time."""
    m, n = sees.shape
    dist = np.empty((m, n))
    prev = np.empty((m, n), dtype=np.intp)
    for i in numba.prange(m):
        d_r = np.empty(n)
        for k in range(n):
            d_r[k] = _distance(robots[i, 0], robots[i, 1], nodes[k, 0], nodes[k, 1])
        if search == EXACT:
            _exact_search(indptr, nbr, wgt, d_r, sees[i], bends, dist[i], prev[i])
        elif search == LITERAL:
            dist[i], prev[i] = _literal_search(o, d_r, sees[i])
        else:
            dist[i], prev[i] = _phase_search(indptr, nbr, wgt, d_r, sees[i])
    return dist, prev


@numba.njit(cache=True, parallel=True)
def _via_last_vertex(
    dist, indptr, nbr, wgt, rt_indptr, rt_indices, robots, tasks
):  # pragma: no cover - compiled
    """Task lengths: the direct segment if robot i sees task j, else the best last vertex.

    ``indptr, nbr, wgt`` list the vertices each task-point sees (CSR), or the
    convex ones (:func:`_only`); ``rt_indptr, rt_indices`` the task-points each
    robot sees.  Each entry of the (m, m) result is written once; which vertex was
    last is not kept (:class:`blabench.paths.LastVertices` finds it again).
    """
    m, mt = dist.shape[0], tasks.shape[0]
    lengths = np.empty((m, mt))
    # In tiles of _TILE_R robots x _TILE_T task-points: a tile's task-points' vertex lists
    # stay in cache for its robots (a robot over every task-point would read them all).
    for t in numba.prange((m + _TILE_R - 1) // _TILE_R):
        i0, i1 = t * _TILE_R, min(m, (t + 1) * _TILE_R)
        at = rt_indptr[i0:i1].copy()  # each robot's next seen task-point
        for j0 in range(0, mt, _TILE_T):
            j1 = min(mt, j0 + _TILE_T)
            for i in range(i0, i1):
                p, end = at[i - i0], rt_indptr[i + 1]
                for j in range(j0, j1):
                    if p < end and rt_indices[p] == j:
                        lengths[i, j] = _distance(
                            robots[i, 0], robots[i, 1], tasks[j, 0], tasks[j, 1]
                        )
                        p += 1
                        continue
                    best = np.inf
                    for e in range(indptr[j], indptr[j + 1]):
                        c = dist[i, nbr[e]] + wgt[e]
                        if c < best:
                            best = c
                    lengths[i, j] = best
                at[i - i0] = p
    return lengths


_TILE_R, _TILE_T = 32, 1024  # robots and task-points of a tile of :func:`_via_last_vertex`


@numba.njit(cache=True)
def _seen_edges(seen, a, b):  # pragma: no cover - compiled
    """CSR (indptr, neighbours, lengths) of the pairs ``seen[j, k]``: a[j] to b[k]."""
    rows, cols = seen.shape
    indptr = np.zeros(rows + 1, dtype=np.intp)
    for j in range(rows):
        c = 0
        for k in range(cols):
            if seen[j, k]:
                c += 1
        indptr[j + 1] = indptr[j] + c
    nbr = np.empty(indptr[rows], dtype=np.intp)
    wgt = np.empty(indptr[rows])
    e = 0
    for j in range(rows):
        for k in range(cols):
            if seen[j, k]:
                nbr[e] = k
                wgt[e] = _distance(a[j, 0], a[j, 1], b[k, 0], b[k, 1])
                e += 1
    return indptr, nbr, wgt


@numba.njit(cache=True)
def _only(indptr, nbr, wgt, keep):  # pragma: no cover - compiled
    """The CSR ``indptr, nbr, wgt`` without the entries whose neighbour is not ``keep``."""
    out_ptr = np.empty_like(indptr)
    out_nbr = np.empty_like(nbr)
    out_wgt = np.empty_like(wgt)
    out_ptr[0] = size = 0
    for j in range(indptr.size - 1):
        for e in range(indptr[j], indptr[j + 1]):
            if keep[nbr[e]]:
                out_nbr[size], out_wgt[size] = nbr[e], wgt[e]
                size += 1
        out_ptr[j + 1] = size
    return out_ptr, out_nbr[:size], out_wgt[:size]


STRAIGHT_SIN = 1e-9
"""A vertex turning by less than this (|sine|) counts as convex: a point a path may bend at."""


def bend_vertices(vertices):
    """Which vertices of a counter-clockwise polygon a shortest path may bend at.

    The convex ones, and any within ``STRAIGHT_SIN`` of straight (kept on the
    safe side: a bend point too many costs time, one too few a wrong length).
    """
    a = vertices - np.roll(vertices, 1, axis=0)
    b = np.roll(vertices, -1, axis=0) - vertices
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return cross > -STRAIGHT_SIN * np.hypot(*a.T) * np.hypot(*b.T)


@numba.njit(cache=True)
def _sparse(o, square=True):  # pragma: no cover - compiled
    """CSR adjacency (indptr, neighbours, lengths) of the finite entries (off the diagonal)."""
    rows, cols = o.shape
    indptr = np.zeros(rows + 1, dtype=np.intp)
    for i in range(rows):
        for j in range(cols):
            if o[i, j] < np.inf and not (square and i == j):
                indptr[i + 1] += 1
    indptr = np.cumsum(indptr)
    nbr = np.empty(indptr[rows], dtype=np.intp)
    wgt = np.empty(indptr[rows])
    e = 0
    for i in range(rows):
        for j in range(cols):
            if o[i, j] < np.inf and not (square and i == j):
                nbr[e], wgt[e] = j, o[i, j]
                e += 1
    return indptr, nbr, wgt


def _euclidean(a, b):
    d = a[:, None, :] - b[None, :, :]
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])  # np.linalg.norm's sum, faster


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
            self._sees = graph.rv_seen
            self._adjacency = _sparse(self._o)
            self._task_adjacency = _seen_edges(graph.tv_seen, graph.tasks, graph.vertices)
            return
        # V = polygon vertices and task-points in the order of their boundary parameter.
        coords, kind, index = boundary_order(graph.vertices, graph.tasks)
        n = graph.n
        node = np.where(kind == 0, index, n + index)  # position in [vertices, tasks]
        tt = np.where(
            point_point_visibility(graph.tasks, graph.tasks, graph.vertices),
            _euclidean(graph.tasks, graph.tasks),
            np.inf,
        )
        full = np.block([[graph.vv, graph.tv.T], [graph.tv, tt]])
        self._nodes = coords
        self._o = np.ascontiguousarray(full[np.ix_(node, node)])
        self._sees = np.ascontiguousarray(
            np.hstack([graph.rv_seen, graph.rt_rows(0, graph.m)])[:, node]
        )
        self._task_pos = np.argsort(node)[n:]  # where task j sits in V
        self._adjacency = _sparse(self._o)

    def boundary_lengths(self):
        """Shortest lengths (m, N) from every robot to every point of V, and predecessors."""
        return self._boundary_lengths(self._bends())

    def _bends(self):
        if self.exact:
            return bend_vertices(self._nodes)
        return np.ones(len(self._nodes), dtype=bool)  # the variants bend anywhere, as before

    def _boundary_lengths(self, bends):
        search = {"exact": EXACT, "literal": LITERAL, "paper-order": PHASES}
        with threads_for(self._sees.size):
            return _all_robots(
                self._o,
                *self._adjacency,
                self._graph.robots,
                self._nodes,
                self._sees,
                bends,
                search[self.params["variant"]],
            )

    def solve(self):
        g = self._graph
        bends = self._bends()
        dist, prev = self._boundary_lengths(bends)
        if self.params["variant"] != "paper-order":
            tasks_see = self._task_adjacency
            if self.exact:  # a shortest path's last bend is a convex vertex
                tasks_see = _only(*tasks_see, bends)
            with threads_for(g.m * g.m):
                lengths = _via_last_vertex(
                    dist, *tasks_see, g.rt_indptr, g.rt_indices, g.robots, g.tasks
                )
            last = LastVertices(dist, *tasks_see, g.rt_indptr, g.rt_indices)
            return lengths, PathTree(g.vertices, g.robots, g.tasks, prev, last)
        pos = self._task_pos
        return dist[:, pos], PathTree(self._nodes, g.robots, g.tasks, prev, prev[:, pos])
