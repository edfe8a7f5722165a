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
    EPS_REL,
    _extent,
    _scene,
    _segment_blocked,
    normalize_polygon,
    point_vertex_visibility,
    vertex_visibility,
)
from blabench.motion import nearest_boundary, points_clear, segment_object_distance

__all__ = [
    "DiscRoutes",
    "GrownObject",
    "MARGIN",
    "QUAD_SEGS",
    "TIGHT_GAP",
    "TIGHT_MARGIN",
    "TIGHT_QUAD_SEGS",
]

QUAD_SEGS = 4
"""Chords per quarter turn of the grown object's arcs (4: routes ~0.5 % of DR longer)."""

MARGIN = 1e-3
"""Relative clearance of routes beyond DR."""

GROWN_FILL = 0.95
"""The least fraction of its distance at which GEOS's buffer boundary may lie (0.957 seen)."""

FINE_QUAD_SEGS, FINE_FILL = 32, 0.998
"""The fine router's chords a quarter turn, and its fill (0.99937 seen): routes 1.003 DR off
the object, through gaps down to 2.006 DR (the coarse router's close below 2.11 DR)."""

TIGHT_MARGIN, TIGHT_QUAD_SEGS = 1e-5, 128
"""The tight router's relative clearance beyond DR and its chords a quarter turn, filled to
their own depth: routes 1.00003 DR off the object, through gaps down to 2.00006 DR (its
grown object has 4 times the fine one's arc vertices; it is built only when needed)."""

TIGHT_FILL = np.cos(np.pi / (4 * TIGHT_QUAD_SEGS)) * (1 - 1e-6)
TIGHT_GAP = 2 * (1 + TIGHT_MARGIN) / TIGHT_FILL
"""The narrowest gap, in DR, the tight router routes through (2.00006): narrower between
straight walls, its grown object closes it.  A point reached only past such a gap is
refused by the instance's validation."""

FloatArray = npt.NDArray[np.float64]


class GrownObject:
    """The object grown by a little over DR, and the portals of points closer to it.

    The free space of a disc's centre is the outside of this polygon, less the
    margin its chords and :data:`MARGIN` leave (every route's edge is checked for
    DR from the object itself).  :class:`DiscRoutes` builds its graph on it;
    :meth:`closed_in` is the validator's question, which needs no graph.

    Parameters
    ----------
    polygon : ndarray, shape (n, 2)
        The object (normal form).
    radius : float
        The robots' radius DR.
    fine : bool
        Grow the object by 1.003 DR with 32 chords a quarter turn instead of
        1.054 DR with 4: slower (more nodes), for gaps under 2.11 DR.
    tight : bool
        As ``fine``, but by 1.00003 DR with 128 chords a quarter turn
        (:data:`TIGHT_MARGIN`, and a fill of the chords' own depth): for a mouth
        under 2.006 DR, which the fine router's
        grown object closes (a ring's interior would be a hole of it, which no
        route enters).  Every edge is still checked for DR from the object.

    Attributes
    ----------
    grown : ndarray, shape (k, 2)
        The grown object's vertices (its outer boundary: holes of it are regions
        no route enters, :meth:`closed_in`).
    offset : float
        The distance it is grown by.
    """

    def __init__(
        self, polygon: FloatArray, radius: float, fine: bool = False, tight: bool = False
    ) -> None:
        self.polygon = np.ascontiguousarray(polygon, dtype=float)
        self.radius = float(radius)
        self.fine = fine or tight
        segs, fill = (FINE_QUAD_SEGS, FINE_FILL) if self.fine else (QUAD_SEGS, GROWN_FILL)
        margin = MARGIN
        if tight:  # the chords' own depth: no slack for GEOS beyond it
            segs, margin, fill = TIGHT_QUAD_SEGS, TIGHT_MARGIN, TIGHT_FILL
        self.offset = radius * (1 + margin) / fill
        grown = shapely.buffer(shapely.Polygon(self.polygon), self.offset, quad_segs=segs)
        if grown.geom_type != "Polygon":  # pragma: no cover - a buffer of one polygon is one
            grown = max(grown.geoms, key=lambda g: g.area)
        # Holes of the grown object are regions no route enters (validated away for
        # robots and task-points, :meth:`closed_in`), so only its exterior counts.
        self.grown = normalize_polygon(np.asarray(grown.exterior.coords), field="grown object")
        self._shape = shapely.Polygon(self.grown)
        shapely.prepare(self._shape)
        self._just_outside = None  # the boundary of the grown object, a hair out
        self._just_outside_xy: FloatArray | None = None  # its vertices

    # --------------------------------------------------------------------- geometry

    def _portals(self, points: FloatArray) -> FloatArray:
        """Each point, or its portal when it lies closer to the object than the offset.

        NaN (the fine router only) where no point outside the grown object is in
        view with a disc's clearance: the point lies in a hole of the grown object.
        """
        dist, foot = nearest_boundary(np.ascontiguousarray(points), self.polygon)
        out = points.copy()
        near = dist < self.offset
        if near.any():
            u = (points[near] - foot[near]) / np.maximum(dist[near], 1e-300)[:, None]
            out[near] = foot[near] + self.offset * (1 + 1e-6) * u
        # In a corner narrower than the grown object, the push off the nearest wall
        # lands inside the grown object, in the other wall's margin; a point in a
        # slot the buffer closed (GEOS simplifies its input) or in a hole is inside
        # it unpushed.  The fine router (the last resort) takes the nearest point
        # just outside the grown object instead.  Not the coarse one: in a slot its
        # grown object closes, that point is the slot's mouth, and the fine router
        # finds the way along the slot.
        if self.fine:
            out = self._out_of_corners(points, out)
        return out

    def _out_of_corners(self, points: FloatArray, portals: FloatArray) -> FloatArray:
        """The portals, those inside the grown object replaced by the nearest point just outside.

        Nearest of those a disc at the point could slide to in a straight line; NaN
        where there is none (the point is in a hole of the grown object: a ring
        entered through a mouth the grown object closes).
        """
        inside = shapely.contains_xy(self._shape, portals[:, 0], portals[:, 1])
        if inside.any():
            if self._just_outside is None:
                self._just_outside = shapely.buffer(self._shape, 1e-6 * self.offset).exterior
            at = np.flatnonzero(inside)
            lines = shapely.shortest_line(shapely.points(points[at]), self._just_outside)
            portals[at] = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 1]
            # The nearest such point may lie behind a wall: in a slot narrower than
            # the grown object, the grown object fills the slot, and the nearest
            # point outside it can be beyond the slot's end.  Then the nearest
            # vertex of it in view with a disc's clearance (at the slot's mouth).
            need = self.radius * (1 - 1e-9)
            hidden = at[~_clear_kernel(points[at], portals[at], self.polygon, need)]
            if len(hidden):
                if self._just_outside_xy is None:
                    xy = shapely.get_coordinates(self._just_outside)
                    self._just_outside_xy = np.unique(xy, axis=0)
                ring = self._just_outside_xy
                for i in hidden.tolist():
                    near = ring[np.argsort(np.linalg.norm(ring - points[i], axis=1), kind="stable")]
                    start = np.repeat(points[i : i + 1], len(near), axis=0)
                    seen = _clear_kernel(start, near, self.polygon, need)
                    portals[i] = near[np.argmax(seen)] if seen.any() else np.nan
        return portals

    def closed_in(self, points: FloatArray) -> npt.NDArray[np.bool_]:
        """Whether each point has no portal, so no route leads there.

        Such a point is inside the grown object (in a hole of it, or in its
        margin) with no point just outside it in straight view.  For the fine and
        tight objects (the coarse one gives every point a portal).  By the tight
        one, the points a disc of radius DR reaches only past a gap under
        :data:`TIGHT_GAP` DR, or round a bend of a slot that narrow.
        """
        points = np.ascontiguousarray(points, dtype=float)[:, :2]
        return np.isnan(self._portals(points)).any(axis=1)


class DiscRoutes(GrownObject):
    """Shortest disc routes from anywhere to each of a set of goals.

    Parameters
    ----------
    polygon : ndarray, shape (n, 2)
        The object (normal form).
    goals : ndarray, shape (g, 2)
        Where routes end (task-points).
    radius : float
        The robots' radius DR.
    fine, tight : bool
        The grown object's resolution (:class:`GrownObject`).

    Attributes
    ----------
    grown : ndarray, shape (k, 2)
        The grown object's vertices; ``nodes`` indexes its convex ones.
    dist : ndarray, shape (g, len(nodes))
        Route length from each node to each goal (inf: none).
    """

    def __init__(
        self,
        polygon: FloatArray,
        goals: FloatArray,
        radius: float,
        fine: bool = False,
        tight: bool = False,
    ) -> None:
        super().__init__(polygon, radius, fine, tight)
        g = self.grown
        a, b = g - np.roll(g, 1, axis=0), np.roll(g, -1, axis=0) - g
        turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        self.nodes = np.flatnonzero(turn > 0)
        pts = g[self.nodes]
        vis = vertex_visibility(g)[np.ix_(self.nodes, self.nodes)]
        k = len(self.nodes)
        self.goals = np.ascontiguousarray(goals, dtype=float)[:, :2]
        self._goal_portal = self._portals(self.goals)
        # A goal with no portal in view (in a hole of the grown object) has no route.
        self._goal_closed = np.isnan(self._goal_portal).any(axis=1)
        self._goal_portal[self._goal_closed] = self.goals[self._goal_closed]
        sees = point_vertex_visibility(self._goal_portal, g)[:, self.nodes]
        sees[self._goal_closed] = False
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
        self._vis = vis & ~np.eye(k, dtype=bool)  # node i sees node j (the graph's edges)
        self._goal_sees = np.ascontiguousarray(sees)  # goal g's portal sees node j
        self._need = self.radius * (1 + 1e-9)  # the clearance :meth:`clear` asks
        self._object = shapely.Polygon(self.polygon)
        shapely.prepare(self._object)
        self._scene = _scene(self.grown)
        self._extent, self._centre = _extent(self.grown), self.grown.mean(axis=0)
        self._rings: dict[float, FloatArray] = {}  # octagon corners round a centre, by radius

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
            bounds the search, less the fixed legs to and from the portals;
            default 1.5 times the free route plus 8 DR).  None if there is no
            such route (even the straight line between the portals is longer, or
            the free route is and no avoided disc reaches its bounding ellipse).

        Returns
        -------
        ndarray, shape (q, 2) or None
            From ``start`` to the goal, through portals, grown-object vertices
            and the corners round avoided discs.
        """
        p = np.asarray(start, dtype=float)[:2].reshape(1, 2)
        entry = self._portals(p)
        if self._goal_closed[goal] or np.isnan(entry).any():
            return None  # in a hole of the grown object, or its goal is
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
        if longest is not None:  # the legs to and from the portals are fixed: bound the rest
            longest -= float(np.linalg.norm(ends[1] - ends[0]) + np.linalg.norm(ends[3] - ends[2]))
            if longest < np.linalg.norm(exit_[0] - entry[0]):
                return None
        chain: list[FloatArray] = []
        direct = self._sees(entry[0], exit_[0]) and self.clear(entry, exit_)[0]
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
        points = np.array([ends[0], ends[1], *chain, ends[2], ends[3]])
        # a point equal to the one before it (a start on its portal) is dropped
        return points[np.r_[True, (points[1:] != points[:-1]).any(axis=1)]]

    def _entry_scene(self, *points: FloatArray) -> tuple:
        """The grown object's visibility scene for segments between ``points`` and its vertices.

        As :func:`blabench.geometry.segments_blocked` and
        :func:`~blabench.geometry.point_point_visibility` build it: the tolerance
        follows the scene's size, which the vertices do not change (the polygon's
        extent bounds them); the rest is the grown object's own, built once.
        """
        poly, to_prev, to_next, convex, _, ang, box = self._scene
        scale = max([self._extent] + [float(np.abs(p - self._centre).max()) for p in points])
        return poly, to_prev, to_next, convex, EPS_REL * scale, ang, box

    def _chain(self, entry: FloatArray, goal: int) -> list[FloatArray] | None:
        """The grown-object vertices of the shortest route from ``entry`` to the goal.

        The nodes are tried in order of the route through each (a stable sort, so
        ties go to the lowest index) and the first one the entry sees with a disc's
        clearance is the route's: only those nearer than it are tested.
        """
        pts = self.grown[self.nodes]
        total = np.linalg.norm(pts - entry, axis=1) + self.dist[goal]
        order = np.argsort(total, kind="stable")
        order = order[np.isfinite(total[order])]
        at = _first_seen(
            entry[0], order, pts, self.nodes, self.polygon, self._need, *self._entry_scene(entry)
        )
        if at < 0:
            return None
        v, chain = int(order[at]), []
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
        be on such a route, so discs that do not reach into it and nodes outside
        it are left out, and so are edges that leave no room in it to reach both
        foci.  None if there is no route up to ``longest`` long.
        The search is lazy (:func:`_lazy_search`): an edge is tested for
        clearance only when it would be the next to extend the search.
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

        def foci(q):  # each point's distances to the entry and to the exit
            q = np.ascontiguousarray(q)
            return _distances(q, entry[0]), _distances(q, exit_)

        def in_ellipse(q):
            to_entry, to_exit = foci(q)
            return to_entry + to_exit <= limit

        # A disc counts if it reaches into the ellipse: a point within ``radius`` of
        # its centre is in it only if the centre is in the one grown by 2 radius.
        to_entry, to_exit = foci(avoid)
        avoid_near = avoid[to_entry + to_exit <= limit + 2 * radius]
        if not len(avoid_near):
            if longest is None:
                return free
            # No disc reaches the ellipse, but the free route may leave it (longer
            # than the bound, and past discs outside it): then there is none.
            free = self._chain(entry, goal)
            if free is None or _polyline([entry[0], *free, exit_]) > limit:
                return None
            return free
        keep_nodes = np.flatnonzero(in_ellipse(self.grown[self.nodes]))
        pts = self.grown[self.nodes[keep_nodes]]
        corners = self._corners(avoid_near, radius, in_ellipse)
        nodes = np.ascontiguousarray(np.vstack([pts, corners]))
        to_entry, to_exit = foci(nodes)
        found, path = _lazy_search(
            nodes,
            keep_nodes,
            self.nodes,
            self._vis,
            self._goal_sees[goal],
            entry[0],
            exit_,
            np.ascontiguousarray(avoid_near),
            radius,
            _from(entry[0], avoid_near, radius),
            to_entry,
            to_exit,
            limit,
            self.polygon,
            self._need,
            *self._entry_scene(entry),
        )
        return [nodes[v] for v in path.tolist()] if found else None

    def _corners(self, avoid: FloatArray, radius: float, in_ellipse) -> FloatArray:
        """The corners of an octagon round each avoided circle where a disc's centre may be.

        Kept: those in the ellipse, a disc's clearance from the object and
        outside it, and not inside another avoided circle.
        """
        if radius not in self._rings:
            t = np.arange(8) * np.pi / 4 + np.pi / 8
            self._rings[radius] = (
                radius * (1 + 1e-6) / np.cos(np.pi / 8) * np.c_[np.cos(t), np.sin(t)]
            )
        corners = (avoid[:, None, :] + self._rings[radius][None]).reshape(-1, 2)
        corners = corners[in_ellipse(corners)]
        clear = points_clear(np.ascontiguousarray(corners), self.polygon, self.radius * (1 + 1e-9))
        fine = clear & ~shapely.contains_xy(self._object, corners[:, 0], corners[:, 1])
        fine[fine] = ~_near(corners[fine], corners[fine], avoid, radius * (1 - 1e-9))
        return corners[fine]

    def _sees(self, a: FloatArray, b: FloatArray) -> bool:
        """Whether the grown object leaves segment a→b unblocked (as ``segments_blocked``)."""
        scene = self._entry_scene(a, b)
        return not _segment_blocked(a[0], a[1], b[0], b[1], 0, *scene)

    def clear(self, a: FloatArray, b: FloatArray) -> npt.NDArray[np.bool_]:
        """Whether each segment a→b keeps a disc of radius DR clear of the object."""
        return _clear_kernel(
            np.ascontiguousarray(a, dtype=float).reshape(-1, 2),
            np.ascontiguousarray(b, dtype=float).reshape(-1, 2),
            self.polygon,
            self._need,
        )


def _from(start: FloatArray, avoid: FloatArray, radius: float) -> float:
    """The clearance asked of legs from ``start``: a robot nearer a disc may leave it."""
    nearest = float(np.linalg.norm(avoid - start, axis=1).min()) if len(avoid) else np.inf
    return min(radius, nearest * (1 - 1e-9))


def _polyline(points) -> float:
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


@numba.njit(cache=True, inline="always")
def _seg_near(ax, ay, bx, by, s, r):  # pragma: no cover - compiled
    """Whether segment AB passes within ``r`` of any of the points ``s``."""
    rr = r * r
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
            return True
    return False


@numba.njit(cache=True)
def _near_kernel(a, b, s, r):  # pragma: no cover - compiled
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for e in range(a.shape[0]):
        out[e] = _seg_near(a[e, 0], a[e, 1], b[e, 0], b[e, 1], s, r)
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


@numba.njit(cache=True, inline="always")
def _sees_vertex(
    ax, ay, bx, by, vertex, poly, need, grown, to_prev, to_next, convex, eps, ang, box
):  # pragma: no cover - compiled
    """Whether A sees grown-object vertex ``vertex`` (at B) with a disc's clearance."""
    if segment_object_distance(ax, ay, bx, by, poly, need) < need:
        return False
    return not _segment_blocked(
        ax, ay, bx, by, vertex, grown, to_prev, to_next, convex, eps, ang, box
    )


@numba.njit(cache=True)
def _first_seen(
    entry, order, pts, vertex, poly, need, grown, to_prev, to_next, convex, eps, ang, box
):  # pragma: no cover - compiled
    """The first place in ``order`` whose node the entry sees (:func:`_sees_vertex`), or -1."""
    for at in range(order.shape[0]):
        v = order[at]
        if _sees_vertex(
            entry[0],
            entry[1],
            pts[v, 0],
            pts[v, 1],
            vertex[v],
            poly,
            need,
            grown,
            to_prev,
            to_next,
            convex,
            eps,
            ang,
            box,
        ):
            return at
    return -1


@numba.njit(cache=True)
def _distances(points, origin):  # pragma: no cover - compiled
    """``np.linalg.norm(points - origin, axis=1)``, rounded as numpy rounds it, in one pass."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        dx, dy = points[i, 0] - origin[0], points[i, 1] - origin[1]
        out[i] = np.sqrt(dx * dx + dy * dy)
    return out


@numba.njit(cache=True, inline="always")
def _dist(nodes, a, b):  # pragma: no cover - compiled
    """|nodes[a] - nodes[b]|, rounded as numpy's norm of the difference rounds it."""
    dx, dy = nodes[a, 0] - nodes[b, 0], nodes[a, 1] - nodes[b, 1]
    return np.sqrt(dx * dx + dy * dy)


_BINS = 512
"""Direction bins round a node in the search's shadow map (:func:`_shadows`)."""


@numba.njit(cache=True, inline="always")
def _diamond(dx, dy):  # pragma: no cover - compiled
    """A stand-in for the angle of direction (dx, dy), in [0, 4), increasing with it."""
    size = abs(dx) + abs(dy)
    if size == 0:
        return 0.0
    p = dy / size
    if dx < 0:
        return 2.0 - p
    if dy < 0:
        return 4.0 + p
    return p


@numba.njit(cache=True)
def _shadows(x, y, avoid, radius, depth):  # pragma: no cover - compiled
    """The avoided discs' shadows seen from (x, y), in ``depth`` (one entry per direction bin).

    A segment from (x, y) in a direction within ``asin(r / d)`` of a centre ``d``
    away, at least ``d`` long, passes nearer that centre than ``r``: its foot on the
    segment.  ``depth[b]`` is the least such ``d`` over the discs whose cone holds
    the whole of bin ``b``.  Bins are of :func:`_diamond` (no trigonometry), and
    ``r`` a hair under ``radius`` (1e-6 relative; 1e-12 off each end of a cone)
    so that rounding cannot put a clear segment in a shadow.
    """
    depth[:] = np.inf
    width = 4.0 / _BINS
    r = radius * (1 - 1e-6)
    for q in range(avoid.shape[0]):
        dx, dy = avoid[q, 0] - x, avoid[q, 1] - y
        d = np.sqrt(dx * dx + dy * dy)
        if d <= radius:
            continue
        ux, uy = dx / d, dy / d
        sin = r / d
        cos = np.sqrt(1 - sin * sin)
        lo = _diamond(ux * cos + uy * sin, uy * cos - ux * sin) + 1e-12
        hi = _diamond(ux * cos - uy * sin, uy * cos + ux * sin) - 1e-12
        if hi < lo:
            hi += 4.0
        for b in range(int(np.ceil(lo / width)), int(np.floor(hi / width))):
            bb = b % _BINS
            if d < depth[bb]:
                depth[bb] = d


@numba.njit(cache=True, inline="always")
def _shadowed(x, y, wx, wy, hop, depth):  # pragma: no cover - compiled
    """Whether the segment from (x, y) to (wx, wy), ``hop`` long, lies in a shadow."""
    b = int(_diamond(wx - x, wy - y) / (4.0 / _BINS))
    return hop >= depth[min(b, _BINS - 1)]


@numba.njit(cache=True, inline="always")
def _heap_push(key, item, size, f, u, v):  # pragma: no cover - compiled
    """Push (f, u, v) on the binary heap ``key``/``item`` of ``size`` entries."""
    at = size
    while at > 0:
        up = (at - 1) // 2
        if key[up] <= f:
            break
        key[at], item[at, 0], item[at, 1] = key[up], item[up, 0], item[up, 1]
        at = up
    key[at], item[at, 0], item[at, 1] = f, u, v


@numba.njit(cache=True, inline="always")
def _heap_pop(key, item, size):  # pragma: no cover - compiled
    """Remove the heap's least entry (``size`` entries before); it is returned."""
    f, u, v = key[0], item[0, 0], item[0, 1]
    size -= 1
    lf, lu, lv = key[size], item[size, 0], item[size, 1]
    at = 0
    while True:
        c = 2 * at + 1
        if c >= size:
            break
        if c + 1 < size and key[c + 1] < key[c]:
            c += 1
        if key[c] >= lf:
            break
        key[at], item[at, 0], item[at, 1] = key[c], item[c, 0], item[c, 1]
        at = c
    key[at], item[at, 0], item[at, 1] = lf, lu, lv
    return f, u, v


@numba.njit(cache=True)
def _lazy_search(
    nodes,
    keep,
    node_vertex,
    vis,
    goal_sees,
    entry,
    exit_,
    avoid,
    radius,
    radius_from,
    to_entry,
    to_exit,
    limit,
    poly,
    need,
    grown,
    to_prev,
    to_next,
    convex,
    eps,
    ang,
    box,
):  # pragma: no cover - compiled
    """The shortest route entry -> nodes -> exit_, its edges tested only when reached.

    The graph (:meth:`DiscRoutes._chain_avoiding`): nodes ``0..k-1`` are the grown
    object's nodes ``keep`` (joined where ``vis`` says), the others corners round
    avoided discs (joined to any node when the edge leaves room in the ellipse of
    routes up to ``limit`` and keeps a disc clear of the object); no edge passes
    nearer an avoided centre than ``radius`` (``radius_from`` for the entry's).
    An A* over edges with the straight line to the exit as the heuristic
    (consistent): a popped edge is tested, and the first clear edge to reach a node
    is on a shortest route to it, so an edge is tested only if its route is no
    longer than the shortest, and none that cannot be on a route up to ``limit``
    long.  Returns the route's node indices, or None.
    """
    n, k = nodes.shape[0], keep.shape[0]
    cap = 4 * (n + 1)
    key = np.empty(cap)
    item = np.empty((cap, 2), dtype=np.int64)
    g = np.full(n + 1, np.inf)
    parent = np.full(n + 1, -2, dtype=np.int64)
    size = 0
    depth = np.empty(_BINS)
    for v in range(n):
        _heap_push(key, item, size, to_entry[v] + to_exit[v], -1, v)
        size += 1
    while size > 0:
        f, u, v = _heap_pop(key, item, size)
        size -= 1
        if parent[v] != -2:
            continue  # reached already, by a route no longer
        gu = 0.0 if u < 0 else g[u]
        if u < 0:  # from the entry: its own clearance from the discs
            bx, by = nodes[v, 0], nodes[v, 1]
            if _seg_near(entry[0], entry[1], bx, by, avoid, radius_from):
                continue
            if v < k:
                ok = _sees_vertex(
                    entry[0],
                    entry[1],
                    bx,
                    by,
                    node_vertex[keep[v]],
                    poly,
                    need,
                    grown,
                    to_prev,
                    to_next,
                    convex,
                    eps,
                    ang,
                    box,
                )
            else:
                ok = segment_object_distance(entry[0], entry[1], bx, by, poly, need) >= need
            if not ok:
                continue
            step = to_entry[v]
        elif v == n:  # into the exit (tested from the exit's side, as the graph was)
            ax, ay = nodes[u, 0], nodes[u, 1]
            if _seg_near(exit_[0], exit_[1], ax, ay, avoid, radius):
                continue
            if u >= k and segment_object_distance(exit_[0], exit_[1], ax, ay, poly, need) < need:
                continue
            step = to_exit[u]
        elif u < k and v < k:  # along the grown object (tested from v, as its edge was)
            if _seg_near(nodes[v, 0], nodes[v, 1], nodes[u, 0], nodes[u, 1], avoid, radius):
                continue
            step = _dist(nodes, u, v)
        else:  # with a corner (tested from the later node, as its edge was)
            a, b = max(u, v), min(u, v)
            ax, ay, bx, by = nodes[a, 0], nodes[a, 1], nodes[b, 0], nodes[b, 1]
            if _seg_near(ax, ay, bx, by, avoid, radius):
                continue
            if segment_object_distance(ax, ay, bx, by, poly, need) < need:
                continue
            step = _dist(nodes, a, b)
        g[v], parent[v] = gu + step, u
        if v == n:
            break
        if size + n + 1 > cap:  # room for this node's edges
            cap = 2 * (size + n + 1)
            key2, item2 = np.empty(cap), np.empty((cap, 2), dtype=np.int64)
            key2[:size], item2[:size] = key[:size], item[:size]
            key, item = key2, item2
        _shadows(nodes[v, 0], nodes[v, 1], avoid, radius, depth)
        for w in range(n):
            if parent[w] != -2 or w == v:
                continue
            if v < k and w < k and not vis[keep[w], keep[v]]:
                continue  # (the cheapest test first: the edge is pushed if all pass)
            hop = _dist(nodes, v, w)
            fw = g[v] + hop + to_exit[w]
            if fw > limit:
                continue  # no route through it is short enough
            if _shadowed(nodes[v, 0], nodes[v, 1], nodes[w, 0], nodes[w, 1], hop, depth):
                continue  # an avoided disc stands in the way: the test would fail
            _heap_push(key, item, size, fw, v, w)
            size += 1
        if (v >= k or goal_sees[keep[v]]) and g[v] + to_exit[v] <= limit:
            _heap_push(key, item, size, g[v] + to_exit[v], v, n)
            size += 1
    if parent[n] == -2:
        return False, np.zeros(0, dtype=np.int64)
    count, v = 0, parent[n]
    while v >= 0:
        count, v = count + 1, parent[v]
    path = np.empty(count, dtype=np.int64)
    v = parent[n]
    for at in range(count - 1, -1, -1):
        path[at], v = v, parent[v]
    return True, path
