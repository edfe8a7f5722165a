"""Disc routes: shortest paths a robot of radius DR can drive round the object.

The point paths of the path cost matrix touch the object; a disc cannot follow
them.  Its free space is the plane outside the object grown by DR.  Here the
grown object is ``shapely.buffer(object, d)`` with round joins of
:data:`QUAD_SEGS` chords a quarter turn and ``d = DR (1 + MARGIN) / GROWN_FILL``:
GEOS simplifies the input and cuts the arcs by chords, so its boundary comes
closer than ``d`` (measured: 4.3 % closer at worst on every generator shape);
and every edge of the graph is checked for a clearance of DR from the object
itself, so a route keeps a disc clear whatever the buffer did.  Shortest routes
bend only at the grown polygon's convex vertices, so those are the graph's
nodes, joined where they see each other
(:func:`blabench.geometry.vertex_visibility`, the project's visibility code),
and a route from any point is one Dijkstra away (scipy's csgraph, once per
task-point, from the task-point outwards).

An end point closer to the object than ``d`` (a task-point exactly DR from
the object, say) is joined through a *portal*: the point straight out from
its nearest object point at distance ``d``, driven to or from in a straight
line.  All lengths are relative to DR, so routes do not depend on units.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt
import shapely
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

from blabench.geometry import (
    normalize_polygon,
    point_point_visibility,
    point_vertex_visibility,
    vertex_visibility,
)
from blabench.motion import nearest_boundary, segment_object_distance

__all__ = ["DiscRoutes", "MARGIN", "QUAD_SEGS"]

QUAD_SEGS = 4
"""Chords per quarter turn of the grown object's arcs (4: routes ~0.5 % of DR longer)."""

MARGIN = 1e-3
"""Relative clearance of routes beyond DR."""

GROWN_FILL = 0.95
"""The least fraction of its distance at which GEOS's buffer boundary may lie (0.957 seen)."""

FINE_QUAD_SEGS, FINE_FILL = 32, 0.998
"""The fine router's chords a quarter turn, and its fill (0.99937 seen): routes 1.003 DR off
the object, through gaps down to 2.006 DR (the coarse router's close below 2.11 DR)."""

FloatArray = npt.NDArray[np.float64]


class DiscRoutes:
    """Shortest disc routes from anywhere to each of a set of goals.

    Parameters
    ----------
    polygon : ndarray, shape (n, 2)
        The object (normal form).
    goals : ndarray, shape (g, 2)
        Where routes end (task-points).
    radius : float
        The robots' radius DR.
    fine : bool
        Grow the object by 1.003 DR with 32 chords a quarter turn instead of
        1.054 DR with 4: slower (more nodes), for gaps under 2.11 DR.

    Attributes
    ----------
    grown : ndarray, shape (k, 2)
        The grown object's vertices; ``nodes`` indexes its convex ones.
    dist : ndarray, shape (g, len(nodes))
        Route length from each node to each goal (inf: none).
    """

    def __init__(
        self, polygon: FloatArray, goals: FloatArray, radius: float, fine: bool = False
    ) -> None:
        self.polygon = np.ascontiguousarray(polygon, dtype=float)
        self.radius = float(radius)
        segs, fill = (FINE_QUAD_SEGS, FINE_FILL) if fine else (QUAD_SEGS, GROWN_FILL)
        self.offset = radius * (1 + MARGIN) / fill
        grown = shapely.buffer(shapely.Polygon(self.polygon), self.offset, quad_segs=segs)
        if grown.geom_type != "Polygon":  # pragma: no cover - a buffer of one polygon is one
            grown = max(grown.geoms, key=lambda g: g.area)
        # Holes of the grown object are regions a disc cannot enter from outside
        # (validated away for robots and task-points), so only its exterior counts.
        self.grown = normalize_polygon(np.asarray(grown.exterior.coords), field="grown object")
        self._shape = shapely.Polygon(self.grown)
        shapely.prepare(self._shape)
        g = self.grown
        a, b = g - np.roll(g, 1, axis=0), np.roll(g, -1, axis=0) - g
        turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        self.nodes = np.flatnonzero(turn > 0)
        pts = g[self.nodes]
        vis = vertex_visibility(g)[np.ix_(self.nodes, self.nodes)]
        k = len(self.nodes)
        self.goals = np.ascontiguousarray(goals, dtype=float)[:, :2]
        self._goal_portal = self._portals(self.goals)
        sees = point_vertex_visibility(self._goal_portal, g)[:, self.nodes]
        # Graph: the nodes, then one node per goal (its portal); Dijkstra from each goal.
        # Goal nodes have outgoing edges only, so no route passes through another goal.
        i, j = np.nonzero(vis & ~np.eye(k, dtype=bool))
        gi, gj = np.nonzero(sees)
        w = np.concatenate(
            [
                np.linalg.norm(pts[i] - pts[j], axis=1),
                np.linalg.norm(self._goal_portal[gi] - pts[gj], axis=1),
            ]
        )
        n_all = k + len(self.goals)
        graph = coo_array(
            (w, (np.concatenate([i, k + gi]), np.concatenate([j, gj]))), shape=(n_all, n_all)
        ).tocsr()
        d, pred = dijkstra(
            graph, directed=True, indices=k + np.arange(len(self.goals)), return_predecessors=True
        )
        self.dist = d[:, :k]
        self._pred = pred
        self._k = k
        self._edges = (i, j, w[: len(i)])
        self._goal_edges = (gi, gj, w[len(i) :])

    # --------------------------------------------------------------------- geometry

    def _portals(self, points: FloatArray) -> FloatArray:
        """Each point, or its portal when it lies closer to the object than the offset."""
        dist, foot = nearest_boundary(np.ascontiguousarray(points), self.polygon)
        out = points.copy()
        near = dist < self.offset
        if near.any():
            u = (points[near] - foot[near]) / np.maximum(dist[near], 1e-300)[:, None]
            out[near] = foot[near] + self.offset * (1 + 1e-6) * u
        return out

    def route(
        self,
        start: npt.ArrayLike,
        goal: int,
        avoid: FloatArray | None = None,
        avoid_radius: float | None = None,
        longest: float | None = None,
    ) -> FloatArray | None:
        """The shortest disc route from ``start`` to goal ``goal``, or None if there is none.

        Parameters
        ----------
        start : array_like, shape (2,)
        goal : int
        avoid : ndarray, shape (s, 2), optional
            Centres of discs (standing robots) the route must keep
            ``avoid_radius`` from; it may go round them by the corners of an
            octagon about each.
        avoid_radius : float, optional
            Default 2 DR (1 + MARGIN): two discs clear of each other.
        longest : float, optional
            Only a route round avoided discs up to this long is wanted (it
            bounds the search; default 1.5 times the free route plus 8 DR).

        Returns
        -------
        ndarray, shape (q, 2) or None
            From ``start`` to the goal, through portals, grown-object vertices
            and the corners round avoided discs.
        """
        p = np.asarray(start, dtype=float)[:2].reshape(1, 2)
        entry = self._portals(p)
        exit_ = self._goal_portal[goal : goal + 1]
        ends = [p[0], entry[0], exit_[0], self.goals[goal]]
        if avoid is not None and len(avoid) == 0:
            avoid = None
        # Legs from the start or into the goal may begin or end touching a standing
        # disc (the start) or pass a neighbour placed 2 DR off (the goal): no margin.
        touch = 2 * self.radius * (1 - 1e-6)
        if (
            avoid is not None
            and _near(
                np.array([ends[0], ends[2]]), np.array([ends[1], ends[3]]), avoid, touch
            ).any()
        ):
            return None  # a standing disc sits on the first or the last straight leg
        chain: list[FloatArray] = []
        direct = self._sees(entry, exit_)[0] and self.clear(entry, exit_)[0]
        if avoid is None:
            if not direct:
                chain = self._chain(entry, goal)
                if chain is None:
                    return None
        else:
            radius = 2 * self.radius * (1 + MARGIN) if avoid_radius is None else avoid_radius
            if not direct or _near(entry, exit_, avoid, _from(entry[0], avoid, radius))[0]:
                chain = self._chain_avoiding(
                    entry, goal, np.asarray(avoid, dtype=float), radius, longest
                )
                if chain is None:
                    return None
        points = [ends[0], ends[1], *chain, ends[2], ends[3]]
        keep = [True] + [not np.array_equal(a, b) for a, b in zip(points, points[1:], strict=False)]
        return np.array([q for q, k in zip(points, keep, strict=True) if k])

    def _entry_edges(
        self,
        entry: FloatArray,
        which: npt.NDArray[np.intp] | None = None,
    ) -> npt.NDArray[np.bool_]:
        """Which grown-object nodes (all, or ``which`` of them) the entry point sees.

        Seen with a disc's clearance from the object.
        """
        nodes = self.nodes if which is None else self.nodes[which]
        pts = self.grown[nodes]
        # A segment to a polygon vertex is tested the same way whichever vertices are asked.
        sees = point_point_visibility(entry, pts, self.grown)[0]
        sees[sees] = self.clear(np.repeat(entry, int(sees.sum()), axis=0), pts[sees])
        return sees

    def _chain(
        self,
        entry: FloatArray,
        goal: int,
        sees: npt.NDArray[np.bool_] | None = None,
    ) -> list[FloatArray] | None:
        """The grown-object vertices of the shortest route from ``entry`` to the goal.

        ``sees``: :meth:`_entry_edges` of ``entry``, if known.
        """
        pts = self.grown[self.nodes]
        if sees is None:
            sees = self._entry_edges(entry)
        total = np.where(sees, np.linalg.norm(pts - entry, axis=1) + self.dist[goal], np.inf)
        v = int(np.argmin(total)) if len(total) else 0
        if not len(total) or not np.isfinite(total[v]):
            return None
        chain = []
        while 0 <= v < self._k:
            chain.append(pts[v])
            v = int(self._pred[goal, v])
        return chain

    def _chain_avoiding(
        self, entry: FloatArray, goal: int, avoid: FloatArray, radius: float, longest: float | None
    ) -> list[FloatArray] | None:
        """As :meth:`_chain`, keeping ``radius`` from each avoided centre.

        The graph gains the corners of an octagon circumscribing each avoided
        circle that matters, and loses every edge that passes nearer an
        avoided centre than ``radius``.  Only what lies inside the ellipse of
        routes up to ``longest`` (foci: the entry and the goal's portal) can
        be on such a route, so discs and nodes outside it are left out.
        """
        exit_ = self._goal_portal[goal]
        if longest is None:
            free = self._chain(entry, goal)
            span = (
                np.linalg.norm(exit_ - entry[0])
                if free is None or not free
                else _polyline([entry[0], *free, exit_])
            )
        limit = 1.5 * span + 8 * self.radius if longest is None else longest

        def in_ellipse(q):
            return np.linalg.norm(q - entry[0], axis=1) + np.linalg.norm(q - exit_, axis=1) <= limit

        avoid_near = avoid[in_ellipse(avoid)]
        if not len(avoid_near):
            return free if longest is None else self._chain(entry, goal)
        keep_nodes = np.flatnonzero(in_ellipse(self.grown[self.nodes]))
        # Only the nodes in the ellipse can be on the route: the entry's view of them alone.
        entry_sees = self._entry_edges(entry, keep_nodes)
        k = len(keep_nodes)
        pts = self.grown[self.nodes[keep_nodes]]
        renumber = np.full(self._k, -1)
        renumber[keep_nodes] = np.arange(k)
        t = np.arange(8) * np.pi / 4 + np.pi / 8
        ring = radius * (1 + 1e-6) / np.cos(np.pi / 8) * np.c_[np.cos(t), np.sin(t)]
        corners = (avoid_near[:, None, :] + ring[None]).reshape(-1, 2)
        dist_obj, _ = nearest_boundary(np.ascontiguousarray(corners), self.polygon)
        inside = shapely.contains_xy(shapely.Polygon(self.polygon), corners[:, 0], corners[:, 1])
        fine = (dist_obj >= self.radius * (1 + 1e-9)) & ~inside
        fine &= ~_near(corners, corners, avoid_near, radius * (1 - 1e-9))
        corners = corners[fine & in_ellipse(corners)]
        nodes = np.vstack([pts, corners])
        n = len(nodes)
        if n == 0:
            return None
        # Edges: the grown object's own (minus those passing an avoided disc) and every
        # pair with a corner in it, where a disc can slide and passes clear.
        i, j, w = self._edges
        i, j = renumber[i], renumber[j]
        ok = (i >= 0) & (j >= 0)
        ok[ok] = ~_near(pts[i[ok]], pts[j[ok]], avoid_near, radius)
        a, b = np.nonzero(np.tri(n, n, -1, dtype=bool)[k:])  # a corner (row) with any node
        a = a + k
        # an edge on a route up to `limit` long leaves it room to reach both foci
        to_entry = np.linalg.norm(nodes - entry[0], axis=1)
        to_exit = np.linalg.norm(nodes - exit_, axis=1)
        hop = np.linalg.norm(nodes[a] - nodes[b], axis=1)
        fits = hop + np.minimum(to_entry[a] + to_exit[b], to_entry[b] + to_exit[a]) <= limit
        a, b = a[fits], b[fits]
        good = ~_near(nodes[a], nodes[b], avoid_near, radius)
        good[good] = self.clear(nodes[a[good]], nodes[b[good]])
        a, b = a[good], b[good]
        gi, gj, _ = self._goal_edges
        ends_ok = np.zeros(n, bool)
        mine = renumber[gj[gi == goal]]
        ends_ok[mine[mine >= 0]] = True  # the grown object's nodes as in the free graph
        ends_ok[k:] = self.clear(np.repeat(exit_[None], n - k, axis=0), corners)
        ends_ok &= ~_near(np.repeat(exit_[None], n, axis=0), nodes, avoid_near, radius)
        goal_nodes = np.flatnonzero(ends_ok)
        rows = np.concatenate([i[ok], a, b, np.full(len(goal_nodes), n)])
        cols = np.concatenate([j[ok], b, a, goal_nodes])
        wts = np.concatenate(
            [
                w[ok],
                np.linalg.norm(nodes[a] - nodes[b], axis=1),
                np.linalg.norm(nodes[a] - nodes[b], axis=1),
                np.linalg.norm(nodes[goal_nodes] - exit_, axis=1),
            ]
        )
        graph = coo_array((wts, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
        d, pr = dijkstra(graph, directed=True, indices=n, return_predecessors=True)
        sees = np.zeros(n, bool)
        sees[:k] = entry_sees
        sees[k:] = self.clear(np.repeat(entry, n - k, axis=0), corners)
        sees &= ~_near(
            np.repeat(entry, n, axis=0), nodes, avoid_near, _from(entry[0], avoid_near, radius)
        )
        total = np.where(sees, np.linalg.norm(nodes - entry, axis=1) + d[:n], np.inf)
        v = int(np.argmin(total))
        if not np.isfinite(total[v]):
            return None
        chain = []
        while 0 <= v < n:
            chain.append(nodes[v])
            v = int(pr[v])
        return chain

    def _sees(self, a: FloatArray, b: FloatArray) -> npt.NDArray[np.bool_]:
        from blabench.geometry import segments_blocked

        return ~segments_blocked(a, b, self.grown)

    def clear(self, a: FloatArray, b: FloatArray) -> npt.NDArray[np.bool_]:
        """Whether each segment a→b keeps a disc of radius DR clear of the object."""
        return _clear_kernel(
            np.ascontiguousarray(a, dtype=float).reshape(-1, 2),
            np.ascontiguousarray(b, dtype=float).reshape(-1, 2),
            self.polygon,
            self.radius * (1 + 1e-9),
        )


def _from(start: FloatArray, avoid: FloatArray, radius: float) -> float:
    """The clearance asked of legs from ``start``: a robot nearer a disc may leave it."""
    nearest = float(np.linalg.norm(avoid - start, axis=1).min()) if len(avoid) else np.inf
    return min(radius, nearest * (1 - 1e-9))


def _polyline(points) -> float:
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


@numba.njit(cache=True)
def _near_kernel(a, b, s, r):  # pragma: no cover - compiled
    out = np.zeros(a.shape[0], dtype=np.bool_)
    rr = r * r
    for e in range(a.shape[0]):
        ax, ay, bx, by = a[e, 0], a[e, 1], b[e, 0], b[e, 1]
        lo_x, hi_x = min(ax, bx) - r, max(ax, bx) + r
        lo_y, hi_y = min(ay, by) - r, max(ay, by) + r
        vx, vy = bx - ax, by - ay
        vv = vx * vx + vy * vy
        for q in range(s.shape[0]):
            px, py = s[q, 0], s[q, 1]
            if px < lo_x or px > hi_x or py < lo_y or py > hi_y:
                continue
            t = 0.0 if vv == 0 else min(1.0, max(0.0, ((px - ax) * vx + (py - ay) * vy) / vv))
            dx, dy = ax + t * vx - px, ay + t * vy - py
            if dx * dx + dy * dy < rr:
                out[e] = True
                break
    return out


def _near(a: FloatArray, b: FloatArray, points: FloatArray, r: float) -> npt.NDArray[np.bool_]:
    """Whether each segment a[e] -> b[e] passes within ``r`` of any of the points."""
    return _near_kernel(
        np.ascontiguousarray(a, dtype=float).reshape(-1, 2),
        np.ascontiguousarray(b, dtype=float).reshape(-1, 2),
        np.ascontiguousarray(points, dtype=float).reshape(-1, 2),
        float(r),
    )


@numba.njit(cache=True)
def _clear_kernel(a, b, poly, need):  # pragma: no cover - compiled
    out = np.empty(a.shape[0], dtype=np.bool_)
    for e in range(a.shape[0]):
        out[e] = segment_object_distance(a[e, 0], a[e, 1], b[e, 0], b[e, 1], poly, need) >= need
    return out
