"""Polygon geometry: normalisation, the cyclic boundary order and visibility.

The *blocked* rule (docs/algorithms/blocked.rst): a segment is blocked when some of its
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
    "visible_pairs",
    "nearest_edge",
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
            field=field,
            value=v.shape,
        )
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise InvalidInstanceError(
            f"vertex has a non-finite coordinate: {v[i].tolist()}",
            field=field,
            index=i,
            value=v[i].tolist(),
        )
    # Drop consecutive repeats, cyclically (this removes the closing duplicate too).
    keep = np.any(v != np.roll(v, 1, axis=0), axis=1)
    v = v[keep] if keep.any() else v[:1]
    distinct = np.unique(v, axis=0)
    if len(distinct) < 3:
        raise InvalidInstanceError(
            f"a polygon needs at least 3 distinct vertices, got {len(distinct)}",
            field=field,
            value=len(distinct),
        )
    if len(distinct) < len(v):
        dup = _first_duplicate(v)
        raise InvalidInstanceError(
            f"vertex {v[dup].tolist()} occurs twice: the boundary touches itself",
            field=field,
            index=dup,
            value=v[dup].tolist(),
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
            f"not a simple polygon ({reason})",
            field=field,
            value=reason,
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
            field=field,
            index=i,
            value=v[i].tolist(),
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


@numba.njit(cache=True, inline="always")
def _edge_blocks(
    k, ax, ay, bx, by, ux, uy, length, poly, to_prev, to_next, convex, eps, ang
):  # pragma: no cover - compiled
    """The blocked rule for segment AB (unit direction u) and polygon edge k alone."""
    n = poly.shape[0]
    k1 = k + 1 if k + 1 < n else 0
    vx, vy = poly[k, 0], poly[k, 1]
    # signed distances of vertices k and k+1 from the line AB
    o_k = ux * (vy - ay) - uy * (vx - ax)
    o_next = ux * (poly[k1, 1] - ay) - uy * (poly[k1, 0] - ax)
    ex, ey = to_next[k, 0], to_next[k, 1]
    sa = ex * (ay - vy) - ey * (ax - vx)  # signed distances of A, B from edge k
    sb = ex * (by - vy) - ey * (bx - vx)
    # 1. a proper crossing of edge k (both pairs strictly on opposite sides)
    if ((o_k > eps and o_next < -eps) or (o_k < -eps and o_next > eps)) and (
        (sa > eps and sb < -eps) or (sa < -eps and sb > eps)
    ):
        return True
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
                return True
    # 3. an end point inside edge k: the interior is the half-plane on its left
    if abs(sa) > eps and abs(sb) > eps:
        return False
    elen = np.hypot(poly[k1, 0] - vx, poly[k1, 1] - vy)
    if abs(sa) <= eps:
        ta = ex * (ax - vx) + ey * (ay - vy)
        if eps < ta < elen - eps and ex * uy - ey * ux > ang:
            return True
    if abs(sb) <= eps:
        tb = ex * (bx - vx) + ey * (by - vy)
        if eps < tb < elen - eps and -(ex * uy - ey * ux) > ang:
            return True
    return False


_NEAR = 8
"""Edges tried first round a segment's start edge: most blocked segments stop there."""

_LEAF = 4
"""Edges per leaf of the edge tree (:func:`_edge_tree`)."""

_MARGIN = 4.0
"""How near (in units of the distance tolerance) an edge tree box is kept for a segment.

An edge decides a segment blocked only if some point of it lies within 1.5 tolerances
of the segment (each of the three cases of the rule needs it: a crossing, a vertex
within the tolerance of the segment, an end point within it of the edge), so an edge
whose box stays farther than this from the segment cannot change the answer.
"""


def _edge_tree(poly: FloatArray) -> FloatArray:
    """Bounding boxes of runs of consecutive edges, as an implicit binary tree.

    Row 1 is the root, rows ``2i`` and ``2i + 1`` the halves of row ``i``; the leaves,
    rows ``P..2P-1`` (``P`` a power of two), hold ``_LEAF`` edges each in boundary order
    (the last ones none: an empty box).  A row is ``(x0, y0, x1, y1)``.
    """
    n = len(poly)
    nxt = np.roll(poly, -1, axis=0)
    lo, hi = np.minimum(poly, nxt), np.maximum(poly, nxt)
    leaves = -(-n // _LEAF)
    size = 1 << max(0, (leaves - 1).bit_length())
    box = np.empty((2 * size, 4))
    box[:, :2], box[:, 2:] = np.inf, -np.inf
    at = np.arange(0, n, _LEAF)
    box[size : size + leaves, :2] = np.minimum.reduceat(lo, at, axis=0)
    box[size : size + leaves, 2:] = np.maximum.reduceat(hi, at, axis=0)
    for i in range(size - 1, 0, -1):
        box[i, :2] = np.minimum(box[2 * i, :2], box[2 * i + 1, :2])
        box[i, 2:] = np.maximum(box[2 * i, 2:], box[2 * i + 1, 2:])
    return box


@numba.njit(cache=True, inline="always")
def _box_near(box, node, ax, ay, dx, dy, margin):  # pragma: no cover - compiled
    """Whether the segment from A by (dx, dy) may come within ``margin`` of a tree box.

    Worked relative to A, so the margin is not lost in the rounding of large
    coordinates; the answer errs only on the side of yes: a box is dropped when an
    axis separates it, grown by the margin, from the segment (x, y, or the
    segment's normal, with every corner strictly on one side).
    """
    x0 = box[node, 0] - ax - margin
    x1 = box[node, 2] - ax + margin
    if x1 < min(0.0, dx) or x0 > max(0.0, dx):
        return False
    y0 = box[node, 1] - ay - margin
    y1 = box[node, 3] - ay + margin
    if y1 < min(0.0, dy) or y0 > max(0.0, dy):
        return False
    c00 = dx * y0 - dy * x0
    c01 = dx * y1 - dy * x0
    c10 = dx * y0 - dy * x1
    c11 = dx * y1 - dy * x1
    if c00 > 0 and c01 > 0 and c10 > 0 and c11 > 0:
        return False
    return not (c00 < 0 and c01 < 0 and c10 < 0 and c11 < 0)


@numba.njit(cache=True)
def _segment_blocked(
    ax, ay, bx, by, k0, poly, to_prev, to_next, convex, eps, ang, box, kb=-1
):  # pragma: no cover - compiled
    """The blocked rule for one segment AB: any edge blocking it (:func:`_edge_blocks`).

    The edges next to edge k0 are tried first (an edge near the segment's start
    point blocks most blocked segments), then those next to edge ``kb`` if given
    (one near its end point), then those of the edge tree's boxes that come near
    the segment; an edge of none of them cannot block it, so the answer is that of
    trying every edge (:func:`_segment_blocked_scan`), only found sooner.
    """
    n = poly.shape[0]
    length = np.hypot(bx - ax, by - ay)
    if length <= eps:
        return False
    ux, uy = (bx - ax) / length, (by - ay) / length
    near = min(n, _NEAR)
    for i in range(near):
        k = k0 + ((i + 1) // 2 if i % 2 else -(i // 2))
        if k >= n:
            k -= n
        elif k < 0:
            k += n
        if _edge_blocks(
            k, ax, ay, bx, by, ux, uy, length, poly, to_prev, to_next, convex, eps, ang
        ):
            return True
    if near == n:
        return False
    if kb >= 0:
        for i in range(near):
            k = kb + ((i + 1) // 2 if i % 2 else -(i // 2))
            if k >= n:
                k -= n
            elif k < 0:
                k += n
            if _edge_blocks(
                k, ax, ay, bx, by, ux, uy, length, poly, to_prev, to_next, convex, eps, ang
            ):
                return True
    below, above = (near - 1) // 2, near // 2  # edges k0 - below .. k0 + above are done
    leaves = box.shape[0] // 2
    dx, dy, margin = bx - ax, by - ay, _MARGIN * eps
    # Depth first, the half nearer A first: a blocked segment's first blocking edge
    # is usually where it enters the object, near A.
    stack = np.empty(2 * 64, dtype=np.intp)
    stack[0], top = 1, 1
    while top > 0:
        top -= 1
        node = stack[top]
        if not _box_near(box, node, ax, ay, dx, dy, margin):
            continue
        if node < leaves:
            lo, hi = 2 * node, 2 * node + 1
            if _along(box, hi, ax, ay, dx, dy) < _along(box, lo, ax, ay, dx, dy):
                lo, hi = hi, lo
            stack[top], stack[top + 1] = hi, lo
            top += 2
            continue
        first = (node - leaves) * _LEAF
        for k in range(first, min(first + _LEAF, n)):
            off = k - k0
            if off < 0:
                off += n
            if off <= above or off >= n - below:
                continue
            if _edge_blocks(
                k, ax, ay, bx, by, ux, uy, length, poly, to_prev, to_next, convex, eps, ang
            ):
                return True
    return False


@numba.njit(cache=True, inline="always")
def _along(box, node, ax, ay, dx, dy):  # pragma: no cover - compiled
    """How far along AB (times its length) the centre of a tree box lies."""
    return (0.5 * (box[node, 0] + box[node, 2]) - ax) * dx + (
        0.5 * (box[node, 1] + box[node, 3]) - ay
    ) * dy


@numba.njit(cache=True)
def _segment_blocked_scan(
    ax, ay, bx, by, k0, poly, to_prev, to_next, convex, eps, ang
):  # pragma: no cover - compiled
    """The blocked rule trying every edge in turn: the reference the tests hold the tree to."""
    n = poly.shape[0]
    length = np.hypot(bx - ax, by - ay)
    if length <= eps:
        return False
    ux, uy = (bx - ax) / length, (by - ay) / length
    for i in range(n):
        k = (k0 + ((i + 1) // 2 if i % 2 else -(i // 2))) % n
        if _edge_blocks(
            k, ax, ay, bx, by, ux, uy, length, poly, to_prev, to_next, convex, eps, ang
        ):
            return True
    return False


@numba.njit(cache=True, parallel=True)
def _blocked_pairs(
    a, b, start, poly, to_prev, to_next, convex, eps, ang, box
):  # pragma: no cover - compiled
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for s in numba.prange(a.shape[0]):
        out[s] = _segment_blocked(
            a[s, 0],
            a[s, 1],
            b[s, 0],
            b[s, 1],
            start[s],
            poly,
            to_prev,
            to_next,
            convex,
            eps,
            ang,
            box,
        )
    return out


_TILE_A, _TILE_B = 16, 512  # rows and columns of a tile of :func:`_blocked_grid`

_CLEAR = 2.0
"""How far past the tolerance (in tolerances) a crossing is clear in :func:`_blocked_grid`."""


@numba.njit(cache=True)
def _edges_round(points, start, poly, eps):  # pragma: no cover - compiled
    """For each point, the three edges round its start edge: ends, the point's side, tolerance.

    Rows of ``(px, py, qx, qy, side, tol)``, three a point: ``side`` is the point's
    unnormalised signed distance from the edge's line, ``tol`` the clear margin.
    """
    n = poly.shape[0]
    out = np.empty((points.shape[0], 3, 6))
    for i in range(points.shape[0]):
        for c in range(3):
            k = start[i] + c - 1
            if k < 0:
                k += n
            elif k >= n:
                k -= n
            k1 = k + 1 if k + 1 < n else 0
            px, py, qx, qy = poly[k, 0], poly[k, 1], poly[k1, 0], poly[k1, 1]
            ex, ey = qx - px, qy - py
            out[i, c, 0], out[i, c, 1], out[i, c, 2], out[i, c, 3] = px, py, qx, qy
            out[i, c, 4] = ex * (points[i, 1] - py) - ey * (points[i, 0] - px)
            out[i, c, 5] = _CLEAR * eps * (abs(ex) + abs(ey))
    return out


@numba.njit(cache=True, inline="always")
def _clearly_crosses(e, ax, ay, bx, by, other, near):  # pragma: no cover - compiled
    """Whether AB clearly crosses edge ``e`` (a row of :func:`_edges_round`).

    ``e[4]`` is one end point's side of the edge's line; ``other`` the other's.
    """
    side, tol = e[4], e[5]
    if not ((side > tol and other < -tol) or (side < -tol and other > tol)):
        return False
    dx, dy = bx - ax, by - ay
    op = dx * (e[1] - ay) - dy * (e[0] - ax)
    oq = dx * (e[3] - ay) - dy * (e[2] - ax)
    return (op > near and oq < -near) or (op < -near and oq > near)


@numba.njit(cache=True, inline="always")
def _clearly_enters(k, dx, dy, to_prev, to_next, convex, eps, ang):  # pragma: no cover
    """Whether (dx, dy), from vertex k, clearly points into its interior cone.

    Unnormalised: each cross product must pass ``_CLEAR`` angle tolerances times
    |dx| + |dy| (at least the length), and the segment be longer than 4 distance
    tolerances, so :func:`_enters` of the unit direction passes whatever the rounding.
    """
    size = abs(dx) + abs(dy)
    if size <= 4 * eps:
        return False
    tol = _CLEAR * ang * size
    c_next = to_next[k, 0] * dy - to_next[k, 1] * dx
    c_prev = dx * to_prev[k, 1] - dy * to_prev[k, 0]
    if convex[k]:
        return c_next > tol and c_prev > tol
    return c_next > tol or c_prev > tol


@numba.njit(cache=True, parallel=True)
def _blocked_grid(
    a, b, start, start_b, cone, poly, to_prev, to_next, convex, eps, ang, box
):  # pragma: no cover - compiled
    """:func:`_segment_blocked` of every pair (a[i], b[j]), most of them decided at sight.

    A segment that clearly crosses one of the three edges round a[i]'s start edge or
    round b[j]'s -- each pair of end points on opposite sides of the other's line by
    ``_CLEAR`` tolerances, judged with unnormalised cross products (no square root or
    division) -- is blocked by case 1 of the rule whatever the rounding, so the full
    test runs only for the others (the answer is the same: a blocked segment stays
    blocked).  With ``cone`` the b are the polygon's own vertices (b[j] is vertex j):
    a segment whose direction from b[j] back to a[i] clearly points into vertex j's
    interior cone (by 2 angle tolerances) is blocked by case 2 of the rule at its
    end point, as surely.
    """
    round_a = _edges_round(a, start, poly, eps)
    round_b = _edges_round(b, start_b, poly, eps)
    out = np.zeros((a.shape[0], b.shape[0]), dtype=np.bool_)
    # In tiles of _TILE_A x _TILE_B pairs: a tile's b and their edges stay in cache for
    # its rows (a row over every b would read them all again from memory).
    for t in numba.prange((a.shape[0] + _TILE_A - 1) // _TILE_A):
        i0, i1 = t * _TILE_A, min(a.shape[0], (t + 1) * _TILE_A)
        for j0 in range(0, b.shape[0], _TILE_B):
            j1 = min(b.shape[0], j0 + _TILE_B)
            for i in range(i0, i1):
                ax, ay = a[i, 0], a[i, 1]
                ea = round_a[i]
                for j in range(j0, j1):
                    bx, by = b[j, 0], b[j, 1]
                    near = _CLEAR * eps * (abs(bx - ax) + abs(by - ay))
                    seen = False
                    for c in range(3):
                        e = ea[c]
                        other = (e[2] - e[0]) * (by - e[1]) - (e[3] - e[1]) * (bx - e[0])
                        if _clearly_crosses(e, ax, ay, bx, by, other, near):
                            seen = True
                            break
                        if cone:
                            continue
                        e = round_b[j, c]
                        other = (e[2] - e[0]) * (ay - e[1]) - (e[3] - e[1]) * (ax - e[0])
                        if _clearly_crosses(e, ax, ay, bx, by, other, near):
                            seen = True
                            break
                    if cone and not seen:
                        seen = _clearly_enters(
                            j, ax - bx, ay - by, to_prev, to_next, convex, eps, ang
                        )
                    out[i, j] = seen or _segment_blocked(
                        ax,
                        ay,
                        bx,
                        by,
                        start[i],
                        poly,
                        to_prev,
                        to_next,
                        convex,
                        eps,
                        ang,
                        box,
                        start_b[j],
                    )
    return out


@numba.njit(cache=True, parallel=True)
def _blocked_pairs_scan(
    a, b, start, poly, to_prev, to_next, convex, eps, ang, box
):  # pragma: no cover - compiled
    """:func:`_blocked_pairs` trying every edge of every segment (the tests' reference)."""
    out = np.zeros(a.shape[0], dtype=np.bool_)
    for s in numba.prange(a.shape[0]):
        out[s] = _segment_blocked_scan(
            a[s, 0], a[s, 1], b[s, 0], b[s, 1], start[s], poly, to_prev, to_next, convex, eps, ang
        )
    return out


@numba.njit(cache=True, parallel=True)
def _blocked_grid_scan(
    a, b, start, start_b, cone, poly, to_prev, to_next, convex, eps, ang, box
):  # pragma: no cover - compiled
    """:func:`_blocked_grid` trying every edge of every segment (the tests' reference)."""
    out = np.zeros((a.shape[0], b.shape[0]), dtype=np.bool_)
    for i in numba.prange(a.shape[0]):
        for j in range(b.shape[0]):
            out[i, j] = _segment_blocked_scan(
                a[i, 0],
                a[i, 1],
                b[j, 0],
                b[j, 1],
                start[i],
                poly,
                to_prev,
                to_next,
                convex,
                eps,
                ang,
            )
    return out


def _scene(poly: FloatArray, *points: FloatArray) -> tuple:
    """The polygon's vertex frames, the distance tolerance of a scene of points, the edge tree."""
    to_prev, to_next, convex, extent = _vertex_frames(poly)
    centre = poly.mean(axis=0)
    scale = max([extent] + [float(np.abs(p - centre).max()) for p in points if p.size])
    return poly, to_prev, to_next, convex, EPS_REL * scale, EPS_REL, _edge_tree(poly)


def segments_blocked(
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    polygon: npt.ArrayLike,
    start: npt.ArrayLike | None = None,
    *,
    _scan: bool = False,
) -> BoolArray:
    """Whether each segment from ``a`` to ``b`` is blocked by the polygon.

    Parameters
    ----------
    a, b : array_like, shape (..., 2)
        Segment end points; they broadcast against each other.  End points must
        lie outside the polygon or on its boundary (robots, task-points, vertices).
    polygon : array_like, shape (n, 2)
        A normalised polygon (:func:`normalize_polygon`).
    start : array_like of int, optional
        The edge from which each segment's scan of the edges begins, broadcast
        with ``a`` and ``b`` (default 0).  It changes only the speed: an edge
        near ``a`` (:func:`nearest_edge`) blocks most blocked segments first.

    Returns
    -------
    ndarray of bool, shape of the broadcast ``a``/``b`` without the last axis
        True where the open segment has points in the polygon's interior.
        Zero-length segments are not blocked.

    Each segment tries first the edges next to its start edge, then only the edges
    whose boxes come near it (an edge tree); ``_scan`` (for the tests) tries every
    edge instead: the same answer.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    poly = np.ascontiguousarray(polygon, dtype=float)
    scene = _scene(poly, a, b)
    a, b = np.broadcast_arrays(a, b)
    shape = a.shape[:-1]
    start = np.broadcast_to(
        np.zeros((), np.intp) if start is None else np.asarray(start, dtype=np.intp) % len(poly),
        shape,
    )
    with threads_for(a.size // 2 * len(poly)):
        out = (_blocked_pairs_scan if _scan else _blocked_pairs)(
            np.ascontiguousarray(a.reshape(-1, 2)),
            np.ascontiguousarray(b.reshape(-1, 2)),
            np.ascontiguousarray(start.reshape(-1)),
            *scene,
        )
    return out.reshape(shape)


def _grid_blocked(
    pa: FloatArray, pb: FloatArray, poly: FloatArray, scan: bool = False
) -> BoolArray:
    """:func:`segments_blocked` of every pair (pa[i], pb[j]), without copying the pairs.

    ``scan`` tries every edge of every segment (:func:`_segment_blocked_scan`): the
    same answer, slower; the tests compare the two.
    """
    poly = np.ascontiguousarray(poly, dtype=float)
    scene = _scene(poly, pa, pb)
    with threads_for(len(pa) * len(pb) * len(poly)):
        return (_blocked_grid_scan if scan else _blocked_grid)(
            np.ascontiguousarray(pa),
            np.ascontiguousarray(pb),
            nearest_edge(pa, poly),
            nearest_edge(pb, poly),
            _are_vertices(pb, poly),
            *scene,
        )


def _are_vertices(points: FloatArray, poly: FloatArray) -> bool:
    """Whether the points are the polygon's vertices, in order (b[j] is vertex j)."""
    return points.shape == poly.shape and bool(np.array_equal(points, poly))


_ROWS_BYTES = 1 << 24  # the dense block of visible_pairs: 16 MB of bools at a time


def visible_pairs(
    points_a: npt.ArrayLike,
    points_b: npt.ArrayLike,
    polygon: npt.ArrayLike,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int32]]:
    """:func:`point_point_visibility` as sparse rows: which b each a sees, a few rows at a time.

    The same answers (one tolerance, from the whole scene), without the dense
    (p, q) matrix: at p = q = 40000 it would be 1.6 GB of bools, where a robot sees
    well under 1 % of the task-points round a large object.

    Returns
    -------
    indptr : ndarray of int64, shape (p + 1,)
    indices : ndarray of int32
        Point a[i] sees b[indices[indptr[i]:indptr[i + 1]]], in increasing order.
    """
    pa = np.ascontiguousarray(np.asarray(points_a, dtype=float)[:, :2])
    pb = np.ascontiguousarray(np.asarray(points_b, dtype=float)[:, :2])
    poly = np.ascontiguousarray(polygon, dtype=float)
    scene = _scene(poly, pa, pb)
    start_a, start_b = nearest_edge(pa, poly), nearest_edge(pb, poly)
    rows = max(1, _ROWS_BYTES // max(1, len(pb)))
    counts = np.zeros(len(pa) + 1, dtype=np.int64)
    found = []
    with threads_for(len(pa) * len(pb) * len(poly)):
        for r0 in range(0, len(pa), rows):
            seen = ~_blocked_grid(
                pa[r0 : r0 + rows], pb, start_a[r0 : r0 + rows], start_b, False, *scene
            )
            counts[r0 + 1 : r0 + 1 + len(seen)] = seen.sum(axis=1)
            found.append(np.nonzero(seen)[1].astype(np.int32))
    return np.cumsum(counts), (np.concatenate(found) if found else np.zeros(0, np.int32))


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
    upper = ~segments_blocked(poly[i], poly[j], poly, start=i)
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
    return ~_grid_blocked(pts, poly, poly)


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
    return ~_grid_blocked(pa, pb, np.asarray(polygon, dtype=float))


def nearest_edge(points: npt.ArrayLike, polygon: npt.ArrayLike) -> npt.NDArray[np.intp]:
    """The index of the polygon edge nearest to each point (edge k runs from vertex k to k+1).

    Returns
    -------
    ndarray of intp, shape (p,)
    """
    poly = np.asarray(polygon, dtype=float)
    edges = shapely.linestrings(np.stack([poly, np.roll(poly, -1, axis=0)], axis=1))
    pts = shapely.points(np.asarray(points, dtype=float)[:, :2])
    found = shapely.STRtree(edges).query_nearest(pts, all_matches=False)
    nearest = np.zeros(len(pts), dtype=np.intp)
    nearest[found[0]] = found[1]
    return nearest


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
