"""Polygon geometry: normalisation, the cyclic boundary order and visibility.

The *blocked* rule (``ALGORITHMS.md`` §0): a segment is blocked when some of its
points lie in the interior of the object.  Grazing an edge, running along an
edge or passing through a vertex from outside is allowed, because shortest paths
hug the boundary.

The rule is decided with orientation tests that treat a point within
``EPS_REL`` times the size of the scene of a line as lying on it, so exact
grazing, collinear and through-vertex cases are decided by the local shape of
the polygon at the touched vertex (its interior cone) instead of by the sign of
a rounding error.  The test runs in one compiled kernel because it exits early
on the first blocking edge, which numpy cannot do; the matrices are built from
it without any Python loop over pairs.

All functions take the object as a normalised polygon: an ``(n, 2)`` float
array, counter-clockwise, no closing vertex, no repeated or collinear vertices
(:func:`normalize_polygon`, which :class:`blabench.Instance` applies).
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt
import shapely

from blabench.errors import InvalidInstanceError
from blabench.threads import threads_for

__all__ = [
    "EPS_REL",
    "normalize_polygon",
    "segments_blocked",
    "vertex_visibility",
    "point_vertex_visibility",
    "point_point_visibility",
    "boundary_parameter",
    "boundary_order",
    "polyline_length",
]

EPS_REL = 1e-9
"""Distance tolerance of the orientation tests, relative to the scene's size."""

_COLLINEAR_SIN = 1e-10
"""A vertex whose turn has |sin| below this is straight and is dropped."""

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def normalize_polygon(vertices: npt.ArrayLike, field: str = "object") -> FloatArray:
    """Return the vertices of a simple polygon in normal form, or raise.

    Parameters
    ----------
    vertices : array_like, shape (n, 2)
        The vertices of one simple polygon without holes, either orientation,
        the closing vertex optional.
    field : str
        The name used in error messages.

    Returns
    -------
    ndarray, shape (k, 2), float64
        Counter-clockwise vertices without a closing duplicate, without repeated
        vertices and without collinear vertices: a vertex where the boundary
        goes straight on (turn below 1e-10 rad) is dropped, since no shortest
        path bends there.  A vertex where the boundary turns back on itself (a
        zero-width spike) makes the polygon degenerate and is rejected.

    Raises
    ------
    InvalidInstanceError
        If the array has the wrong shape, holds non-finite numbers, has fewer
        than 3 distinct vertices, intersects itself or has zero area.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise InvalidInstanceError(
            f"expected a list of [x, y] vertices, got an array of shape {v.shape}",
            field=field, value=v.shape,
        )
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise InvalidInstanceError(
            f"vertex has a non-finite coordinate: {v[i].tolist()}", field=field, index=i,
            value=v[i].tolist(),
        )
    # Drop consecutive repeats, cyclically (this removes the closing duplicate too).
    keep = np.any(v != np.roll(v, 1, axis=0), axis=1)
    v = v[keep] if keep.any() else v[:1]
    distinct = np.unique(v, axis=0)
    if len(distinct) < 3:
        raise InvalidInstanceError(
            f"a polygon needs at least 3 distinct vertices, got {len(distinct)}",
            field=field, value=len(distinct),
        )
    if len(distinct) < len(v):
        dup = _first_duplicate(v)
        raise InvalidInstanceError(
            f"vertex {v[dup].tolist()} occurs twice: the boundary touches itself",
            field=field, index=dup, value=v[dup].tolist(),
        )
    spread = np.linalg.svd(v - v.mean(axis=0), compute_uv=False)
    if spread[1] <= EPS_REL * spread[0]:
        raise InvalidInstanceError(
            "degenerate polygon: all vertices are collinear", field=field, value=len(v)
        )
    poly = shapely.Polygon(v)
    if not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        raise InvalidInstanceError(
            f"not a simple polygon ({reason})", field=field, value=reason,
        )
    if poly.area <= (EPS_REL * _extent(v)) ** 2:  # pragma: no cover - GEOS rejects these first
        raise InvalidInstanceError(
            f"degenerate polygon of area {poly.area:g}", field=field, value=poly.area
        )
    if _signed_area(v) < 0:
        v = v[::-1]
    v = _drop_straight_vertices(v, field)
    return np.ascontiguousarray(v)


def _first_duplicate(v: FloatArray) -> int:
    seen: dict[tuple[float, float], int] = {}
    for i, p in enumerate(map(tuple, v.tolist())):
        if p in seen:
            return i
        seen[p] = i
    raise AssertionError("no duplicate")  # pragma: no cover


def _extent(v: FloatArray) -> float:
    return float(max(np.ptp(v[:, 0]), np.ptp(v[:, 1]), 1e-300))


def _signed_area(v: FloatArray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _drop_straight_vertices(v: FloatArray, field: str) -> FloatArray:
    e_in = v - np.roll(v, 1, axis=0)
    e_out = np.roll(v, -1, axis=0) - v
    n_in = np.linalg.norm(e_in, axis=1)
    n_out = np.linalg.norm(e_out, axis=1)
    sin = (e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]) / (n_in * n_out)
    straight = np.abs(sin) <= _COLLINEAR_SIN
    spikes = np.flatnonzero(straight & (np.einsum("ij,ij->i", e_in, e_out) < 0))
    if spikes.size:
        i = int(spikes[0])
        raise InvalidInstanceError(
            f"degenerate polygon: the boundary turns back on itself at {v[i].tolist()}",
            field=field, index=i, value=v[i].tolist(),
        )
    v = v[~straight]
    if len(v) < 3:
        raise InvalidInstanceError(
            "degenerate polygon: all vertices are collinear", field=field, value=len(v)
        )
    return v


# ----------------------------------------------------------------------------- visibility


def _vertex_frames(poly: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray, float]:
    """Unit directions to the previous and next vertex, convexity, and the scale."""
    to_prev = np.roll(poly, 1, axis=0) - poly
    to_next = np.roll(poly, -1, axis=0) - poly
    to_prev /= np.linalg.norm(to_prev, axis=1)[:, None]
    to_next /= np.linalg.norm(to_next, axis=1)[:, None]
    # Convex (left turn) when the next edge turns left from the incoming one.
    convex = (-to_prev[:, 0]) * to_next[:, 1] - (-to_prev[:, 1]) * to_next[:, 0] > 0
    return to_prev, to_next, convex, _extent(poly)


@numba.njit(cache=True, inline="always")
def _enters(k, dx, dy, to_prev, to_next, convex, ang):  # pragma: no cover - compiled
    """Whether direction (dx, dy) from vertex k points strictly into the interior."""
    c_next = to_next[k, 0] * dy - to_next[k, 1] * dx  # cross(to_next, d)
    c_prev = dx * to_prev[k, 1] - dy * to_prev[k, 0]  # cross(d, to_prev)
    if convex[k]:
        return c_next > ang and c_prev > ang
    return c_next > ang or c_prev > ang


@numba.njit(cache=True, parallel=True)
def _blocked_kernel(a, b, poly, to_prev, to_next, convex, eps, ang):  # pragma: no cover
    n = poly.shape[0]
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for s in numba.prange(a.shape[0]):
        ax, ay, bx, by = a[s, 0], a[s, 1], b[s, 0], b[s, 1]
        length = np.hypot(bx - ax, by - ay)
        if length <= eps:
            continue
        ux, uy = (bx - ax) / length, (by - ay) / length
        # signed distance of vertex k from the line AB, carried to the next edge
        o_k = ux * (poly[0, 1] - ay) - uy * (poly[0, 0] - ax)
        for k in range(n):
            k1 = k + 1 if k + 1 < n else 0
            vx, vy = poly[k, 0], poly[k, 1]
            o_next = ux * (poly[k1, 1] - ay) - uy * (poly[k1, 0] - ax)
            ex, ey = to_next[k, 0], to_next[k, 1]
            sa = ex * (ay - vy) - ey * (ax - vx)  # signed distances of A, B from edge k
            sb = ex * (by - vy) - ey * (bx - vx)
            # 1. a proper crossing of edge k (both pairs strictly on opposite sides)
            if ((o_k > eps and o_next < -eps) or (o_k < -eps and o_next > eps)) and (
                (sa > eps and sb < -eps) or (sa < -eps and sb > eps)
            ):
                out[s] = True
                break
            # 2. vertex k on the segment: decided by its interior cone
            if abs(o_k) <= eps:
                t = ux * (vx - ax) + uy * (vy - ay)
                if -eps <= t <= length + eps:
                    if t <= eps:
                        hit = _enters(k, ux, uy, to_prev, to_next, convex, ang)
                    elif t >= length - eps:
                        hit = _enters(k, -ux, -uy, to_prev, to_next, convex, ang)
                    else:
                        hit = _enters(k, ux, uy, to_prev, to_next, convex, ang) or _enters(
                            k, -ux, -uy, to_prev, to_next, convex, ang
                        )
                    if hit:
                        out[s] = True
                        break
            # 3. an end point inside edge k: the interior is the half-plane on its left
            elen = np.hypot(poly[k1, 0] - vx, poly[k1, 1] - vy)
            if abs(sa) <= eps:
                ta = ex * (ax - vx) + ey * (ay - vy)
                if eps < ta < elen - eps and ex * uy - ey * ux > ang:
                    out[s] = True
                    break
            if abs(sb) <= eps:
                tb = ex * (bx - vx) + ey * (by - vy)
                if eps < tb < elen - eps and -(ex * uy - ey * ux) > ang:
                    out[s] = True
                    break
            o_k = o_next
    return out


def segments_blocked(a: npt.ArrayLike, b: npt.ArrayLike, polygon: npt.ArrayLike) -> BoolArray:
    """Whether each segment from ``a`` to ``b`` is blocked by the polygon.

    Parameters
    ----------
    a, b : array_like, shape (..., 2)
        Segment end points; they broadcast against each other.  End points must
        lie outside the polygon or on its boundary (robots, task-points, vertices).
    polygon : array_like, shape (n, 2)
        A normalised polygon (:func:`normalize_polygon`).

    Returns
    -------
    ndarray of bool, shape of the broadcast ``a``/``b`` without the last axis
        True where the open segment has points in the polygon's interior.
        Zero-length segments are not blocked.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    shape = a.shape[:-1]
    poly = np.ascontiguousarray(polygon, dtype=float)
    to_prev, to_next, convex, extent = _vertex_frames(poly)
    pts = np.concatenate([poly, a.reshape(-1, 2), b.reshape(-1, 2)])
    scale = max(extent, float(np.abs(pts - poly.mean(axis=0)).max()))
    with threads_for(a.size // 2 * len(poly)):
        out = _blocked_kernel(
            np.ascontiguousarray(a.reshape(-1, 2)), np.ascontiguousarray(b.reshape(-1, 2)),
            poly, to_prev, to_next, convex, EPS_REL * scale, EPS_REL,
        )
    return out.reshape(shape)


def vertex_visibility(polygon: npt.ArrayLike) -> BoolArray:
    """Visibility between the polygon's own vertices.

    Returns
    -------
    ndarray of bool, shape (n, n)
        Symmetric; ``True`` where the segment between vertices i and j is not
        blocked.  The diagonal and the polygon's edges are ``True``.
    """
    poly = np.asarray(polygon, dtype=float)
    i, j = np.triu_indices(len(poly), k=1)
    vis = np.ones((len(poly), len(poly)), dtype=bool)
    upper = ~segments_blocked(poly[i], poly[j], poly)
    vis[i, j] = upper
    vis[j, i] = upper
    return vis


def point_vertex_visibility(points: npt.ArrayLike, polygon: npt.ArrayLike) -> BoolArray:
    """Visibility from points (robots or task-points) to the polygon's vertices.

    Parameters
    ----------
    points : array_like, shape (p, 2) or (p, 3)
        Points outside the polygon; a third column (heading) is ignored.
    polygon : array_like, shape (n, 2)

    Returns
    -------
    ndarray of bool, shape (p, n)
    """
    pts = np.asarray(points, dtype=float)[:, :2]
    poly = np.asarray(polygon, dtype=float)
    return ~segments_blocked(pts[:, None, :], poly[None, :, :], poly)


def point_point_visibility(
    points_a: npt.ArrayLike, points_b: npt.ArrayLike, polygon: npt.ArrayLike
) -> BoolArray:
    """Visibility between two point sets (e.g. robots × task-points).

    Returns
    -------
    ndarray of bool, shape (p, q)
    """
    pa = np.asarray(points_a, dtype=float)[:, :2]
    pb = np.asarray(points_b, dtype=float)[:, :2]
    return ~segments_blocked(pa[:, None, :], pb[None, :, :], polygon)


# ----------------------------------------------------------------------------- boundary order


def boundary_parameter(points: npt.ArrayLike, polygon: npt.ArrayLike) -> FloatArray:
    """Arc-length parameter of the boundary point nearest to each point.

    The boundary is travelled counter-clockwise from vertex 0 (parameter 0);
    vertex k has the perimeter length up to it.

    Returns
    -------
    ndarray, shape (p,), float64, values in [0, perimeter)
    """
    poly = np.asarray(polygon, dtype=float)
    ring = shapely.LinearRing(poly)
    pts = shapely.points(np.asarray(points, dtype=float)[:, :2])
    t = shapely.line_locate_point(ring, pts)
    return np.where(t >= ring.length, 0.0, t)


def boundary_order(
    polygon: npt.ArrayLike, points: npt.ArrayLike | None = None
) -> tuple[FloatArray, npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """The set V of the paper in cyclic boundary order.

    V holds the polygon's vertices and the given points (task-points), numbered
    in the order a light-spot meets them travelling once round the boundary
    counter-clockwise from vertex 0; a point sits at the parameter of its nearest
    boundary point, after a vertex with the same parameter.

    Parameters
    ----------
    polygon : array_like, shape (n, 2)
    points : array_like, shape (p, 2) or (p, 3), optional

    Returns
    -------
    coords : ndarray, shape (n + p, 2)
        The points of V in order.
    kind : ndarray of intp, shape (n + p,)
        0 for a polygon vertex, 1 for a point.
    index : ndarray of intp, shape (n + p,)
        The index of each element of V in ``polygon`` or in ``points``.
    """
    poly = np.asarray(polygon, dtype=float)
    seg = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
    t_vert = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    pts = np.zeros((0, 2)) if points is None else np.asarray(points, dtype=float)[:, :2]
    t_pts = boundary_parameter(pts, poly) if len(pts) else np.zeros(0)
    t = np.concatenate([t_vert, t_pts])
    kind = np.concatenate([np.zeros(len(poly), np.intp), np.ones(len(pts), np.intp)])
    index = np.concatenate([np.arange(len(poly)), np.arange(len(pts))])
    order = np.lexsort((index, kind, t))
    return np.concatenate([poly, pts])[order], kind[order], index[order]


def polyline_length(polyline: npt.ArrayLike) -> float:
    """Euclidean length of a (k, 2) polyline."""
    p = np.asarray(polyline, dtype=float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
