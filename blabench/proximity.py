"""Which points lie near which polylines: a grid of the points, walked along each segment.

The world asks, several times a step, which task-points or standing robots lie
within a distance of which robots' remaining routes (polylines cut into their
segments).  At m = 500 in a side layout nearly every point is near many routes,
and a spatial index of the segments spends its time on long routes' boxes.
Here the points go into a uniform grid and each segment visits only the cells
within the distance of it, a piece of it at a time.  The distance test is GEOS's
point-to-segment distance (``algorithm::Distance::pointToSegment``), written out
the same way, so the answers are those of ``shapely.dwithin`` (distance <= d).
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

from blabench.motion import boxes_apart

__all__ = ["points_near_segments", "points_nearer_than", "polyline_distances"]

IntArray = npt.NDArray[np.intp]

_CELLS_PER_POINT = 4
"""At most this many grid cells a point (a scene much larger than the distance)."""


@numba.njit(cache=True, inline="always")
def _point_segment(px, py, ax, ay, bx, by):  # pragma: no cover - compiled
    """GEOS's ``Distance::pointToSegment``, operation for operation."""
    if ax == bx and ay == by:
        return np.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
    r = ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / len2
    if r <= 0.0:
        return np.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    if r >= 1.0:
        return np.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
    s = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / len2
    return abs(s) * np.sqrt(len2)


@numba.njit(cache=True, inline="always")
def _cell(offset, cell, count):  # pragma: no cover - compiled
    """The grid row or column of an offset from the grid's corner, clamped to the grid."""
    return int(min(max(np.floor(offset / cell), 0.0), count - 1.0))


@numba.njit(cache=True)
def _near_kernel(points, a, b, owner, active, radius):  # pragma: no cover - compiled
    p = points.shape[0]
    lo_x, lo_y = points[:, 0].min(), points[:, 1].min()
    hi_x, hi_y = points[:, 0].max(), points[:, 1].max()
    span = max(hi_x - lo_x, hi_y - lo_y)
    cell = max(radius, span / np.sqrt(_CELLS_PER_POINT * p))
    if not cell > 0:
        cell = 1.0  # one distinct point and no distance: any cell will do
    nx = int((hi_x - lo_x) / cell) + 1
    ny = int((hi_y - lo_y) / cell) + 1
    # the points by cell (a counting sort)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    cell_of = np.empty(p, dtype=np.int64)
    for i in range(p):
        c = int((points[i, 0] - lo_x) / cell) * ny + int((points[i, 1] - lo_y) / cell)
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(p, dtype=np.int64)
    for i in range(p):
        order[fill[cell_of[i]]] = i
        fill[cell_of[i]] += 1
    seen = np.full(p, -1, dtype=np.int64)  # the last owner paired with each point
    cap = 1024
    out_p = np.empty(cap, dtype=np.int64)
    out_k = np.empty(cap, dtype=np.int64)
    count = 0
    for s in range(a.shape[0]):
        k = owner[s]
        if not active[k]:
            continue
        ax, ay, bx, by = a[s, 0], a[s, 1], b[s, 0], b[s, 1]
        pieces = int(np.hypot(bx - ax, by - ay) / cell) + 1
        for q in range(pieces):
            # piece q's box, grown by the distance (and a hair, for rounding)
            t0, t1 = q / pieces, (q + 1) / pieces
            x0, x1 = ax + t0 * (bx - ax), ax + t1 * (bx - ax)
            y0, y1 = ay + t0 * (by - ay), ay + t1 * (by - ay)
            grow = radius * (1 + 1e-9) + 1e-12 * cell
            # A box that misses every point is skipped: clamped to the grid, it
            # would test the points of the cells on its edge.  (Far more than the
            # rounding of the piece's ends is added: they are interpolated.)
            pad = grow + 1e-9 * (abs(ax) + abs(ay) + abs(bx) + abs(by))
            if (
                max(x0, x1) + pad < lo_x
                or min(x0, x1) - pad > hi_x
                or max(y0, y1) + pad < lo_y
                or min(y0, y1) - pad > hi_y
            ):
                continue
            c0 = _cell(min(x0, x1) - grow - lo_x, cell, nx)
            c1 = _cell(max(x0, x1) + grow - lo_x, cell, nx)
            r0 = _cell(min(y0, y1) - grow - lo_y, cell, ny)
            r1 = _cell(max(y0, y1) + grow - lo_y, cell, ny)
            for cx in range(c0, c1 + 1):
                for cy in range(r0, r1 + 1):
                    c = cx * ny + cy
                    for at in range(start[c], start[c + 1]):
                        i = order[at]
                        if seen[i] == k:
                            continue
                        if _point_segment(points[i, 0], points[i, 1], ax, ay, bx, by) <= radius:
                            seen[i] = k
                            if count == cap:
                                cap *= 2
                                grown_p = np.empty(cap, dtype=np.int64)
                                grown_k = np.empty(cap, dtype=np.int64)
                                grown_p[:count], grown_k[:count] = out_p[:count], out_k[:count]
                                out_p, out_k = grown_p, grown_k
                            out_p[count], out_k[count] = i, k
                            count += 1
    # by point, then robot: the pairs came robot by robot, so a stable counting sort
    at_point = np.zeros(p + 1, dtype=np.int64)
    for e in range(count):
        at_point[out_p[e] + 1] += 1
    for i in range(p):
        at_point[i + 1] += at_point[i]
    pi = np.empty(count, dtype=np.int64)
    ki = np.empty(count, dtype=np.int64)
    for e in range(count):
        w = at_point[out_p[e]]
        pi[w], ki[w] = out_p[e], out_k[e]
        at_point[out_p[e]] += 1
    return pi, ki


def points_near_segments(
    points: npt.ArrayLike,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    owner: npt.ArrayLike,
    active: npt.ArrayLike,
    radius: float,
) -> tuple[IntArray, IntArray]:
    """Pairs (point i, owner k): point i lies within ``radius`` of a segment of k's.

    Parameters
    ----------
    points : array_like, shape (p, 2)
    a, b : array_like, shape (s, 2)
        The segments' end points, grouped by owner in increasing order.
    owner : array_like of int, shape (s,)
        Each segment's owner (a robot), non-decreasing.
    active : array_like of bool, shape (m,)
        The owners whose segments count.
    radius : float
        The distance (inclusive, as ``shapely.dwithin``).

    Returns
    -------
    i, k : ndarray of intp
        Each pair once, sorted by point and then by owner.
    """
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    own = np.ascontiguousarray(owner, dtype=np.int64)
    if not len(pts) or not len(own):
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    act = np.ascontiguousarray(active, dtype=np.bool_)
    i, k = _near_kernel(
        pts,
        np.ascontiguousarray(a, dtype=float).reshape(-1, 2),
        np.ascontiguousarray(b, dtype=float).reshape(-1, 2),
        own,
        act,
        float(radius),
    )
    return i.astype(np.intp), k.astype(np.intp)


@numba.njit(cache=True)
def _polyline_kernel(points, coords, start, line):  # pragma: no cover - compiled
    out = np.empty(len(points))
    for t in range(len(points)):
        px, py = points[t, 0], points[t, 1]
        s0, s1 = start[line[t]], start[line[t] + 1]
        best = np.inf
        if s1 - s0 == 1:  # a single point
            best = _point_segment(
                px, py, coords[s0, 0], coords[s0, 1], coords[s0, 0], coords[s0, 1]
            )
        for q in range(s0, s1 - 1):
            d = _point_segment(
                px, py, coords[q, 0], coords[q, 1], coords[q + 1, 0], coords[q + 1, 1]
            )
            if d < best:
                best = d
        out[t] = best
    return out


def polyline_distances(
    points: npt.ArrayLike, coords: npt.ArrayLike, start: npt.ArrayLike, which: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """Distance from each point to a polyline given by its points, as ``shapely.distance``.

    The least of GEOS's point-to-segment distances over the line's segments, as
    GEOS takes it, with no shapely geometry made (the world asks for tens of
    thousands of pairs a step at m = 500).

    Parameters
    ----------
    points : array_like, shape (p, 2)
    coords : array_like, shape (c, 2)
        The polylines' points, one line after another.
    start : array_like of int, shape (L + 1,)
        Line l is ``coords[start[l]:start[l + 1]]``.
    which : array_like of int, shape (p,)
        The line each point is measured to.

    Returns
    -------
    ndarray, shape (p,)
    """
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    if not len(pts):
        return np.zeros(0)
    return _polyline_kernel(
        pts,
        np.ascontiguousarray(coords, dtype=float),
        np.ascontiguousarray(start, dtype=np.int64),
        np.ascontiguousarray(which, dtype=np.int64),
    )


@numba.njit(cache=True)
def _nearer_kernel(points, coords, start, line, below):  # pragma: no cover - compiled
    out = np.zeros(len(points), dtype=np.bool_)
    for t in range(len(points)):
        px, py = points[t, 0], points[t, 1]
        s0, s1 = start[line[t]], start[line[t] + 1]
        if s1 - s0 == 1:  # a single point
            out[t] = (
                _point_segment(px, py, coords[s0, 0], coords[s0, 1], coords[s0, 0], coords[s0, 1])
                < below[t]
            )
        for q in range(s0, s1 - 1):
            ax, ay, bx, by = coords[q, 0], coords[q, 1], coords[q + 1, 0], coords[q + 1, 1]
            if boxes_apart(px, py, px, py, ax, ay, bx, by, below[t]):
                continue  # not nearer: not measured
            if _point_segment(px, py, ax, ay, bx, by) < below[t]:
                out[t] = True
                break
    return out


def points_nearer_than(
    points: npt.ArrayLike,
    coords: npt.ArrayLike,
    start: npt.ArrayLike,
    which: npt.ArrayLike,
    below: npt.ArrayLike,
) -> npt.NDArray[np.bool_]:
    """Whether each point lies nearer than ``below`` to a polyline given by its points.

    ``polyline_distances(points, coords, start, which) < below``, bit for bit
    (the same distance, segment by segment), but a pair is done at its first
    segment nearer than ``below``, and a segment whose box lies farther than
    ``below`` is not measured (:func:`blabench.motion.boxes_apart`).

    Parameters
    ----------
    points, coords, start, which
        As :func:`polyline_distances`.
    below : array_like, shape (p,)

    Returns
    -------
    ndarray of bool, shape (p,)
    """
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    return _nearer_kernel(
        pts,
        np.ascontiguousarray(coords, dtype=float),
        np.ascontiguousarray(start, dtype=np.int64),
        np.ascontiguousarray(which, dtype=np.int64),
        np.ascontiguousarray(np.broadcast_to(below, len(pts)), dtype=float),
    )
