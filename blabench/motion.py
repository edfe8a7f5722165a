"""Compiled kernels of the motion simulator: distances to the object and the safety filter.

The safety filter is sequential by nature (each robot's move is checked against
the moves already chosen this step), so it is one numba loop; everything else
in :mod:`blabench.simulate` is numpy.
"""

from __future__ import annotations

import numba
import numpy as np

MOVE, SHORT, WAIT, ARRIVE = 0, 1, 2, 3
"""Codes of what the safety filter let a robot do in a step."""


@numba.njit(cache=True, inline="always")
def _point_segment(px, py, qx, qy, sx, sy):  # pragma: no cover - compiled
    """Distance from P to the segment from Q along (sx, sy)."""
    ll = sx * sx + sy * sy
    t = 0.0 if ll == 0 else min(1.0, max(0.0, ((px - qx) * sx + (py - qy) * sy) / ll))
    return np.hypot(qx + t * sx - px, qy + t * sy - py)


@numba.njit(cache=True, inline="always")
def _seg_seg_dist(ax, ay, bx, by, cx, cy, dx, dy):  # pragma: no cover - compiled
    """Distance between segments AB and CD."""
    ux, uy, vx, vy = bx - ax, by - ay, dx - cx, dy - cy
    d1 = vx * (ay - cy) - vy * (ax - cx)
    d2 = vx * (by - cy) - vy * (bx - cx)
    d3 = ux * (cy - ay) - uy * (cx - ax)
    d4 = ux * (dy - ay) - uy * (dx - ax)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return 0.0  # they cross
    return min(
        _point_segment(ax, ay, cx, cy, vx, vy),
        _point_segment(bx, by, cx, cy, vx, vy),
        _point_segment(cx, cy, ax, ay, ux, uy),
        _point_segment(dx, dy, ax, ay, ux, uy),
    )


@numba.njit(cache=True, inline="always")
def boxes_apart(ax, ay, bx, by, cx, cy, dx, dy, bound):  # pragma: no cover - compiled
    """Whether the boxes of segments AB and CD lie farther apart than ``bound``.

    By more than rounding (1e-12 of the coordinates, a thousand times the error of
    a distance): then the segments' distance exceeds ``bound`` too, and need not
    be measured.
    """
    gap = max(
        min(cx, dx) - max(ax, bx),
        min(ax, bx) - max(cx, dx),
        min(cy, dy) - max(ay, by),
        min(ay, by) - max(cy, dy),
    )
    size = abs(ax) + abs(ay) + abs(bx) + abs(by) + abs(cx) + abs(cy) + abs(dx) + abs(dy)
    return gap > bound + 1e-12 * size


@numba.njit(cache=True)
def segment_object_distance(ax, ay, bx, by, poly, stop_below):  # pragma: no cover - compiled
    """Distance from segment AB to the polygon's boundary (early exit below ``stop_below``).

    An edge whose box lies farther from AB's box than the nearest edge so far
    (by more than rounding: 1e-12 of the coordinates, a thousand times the
    error of a distance) can neither be nearer nor end the search, so it is not
    measured: the value is that of measuring every edge in turn, bit for bit.
    """
    n = poly.shape[0]
    best = np.inf
    for k in range(n):
        k1 = k + 1 if k + 1 < n else 0
        cx, cy, dx, dy = poly[k, 0], poly[k, 1], poly[k1, 0], poly[k1, 1]
        if boxes_apart(ax, ay, bx, by, cx, cy, dx, dy, best):
            continue
        d = _seg_seg_dist(ax, ay, bx, by, cx, cy, dx, dy)
        if d < best:
            best = d
            if best < stop_below:
                return best
    return best


@numba.njit(cache=True, inline="always")
def _point_edge(px, py, cx, cy, dx, dy):  # pragma: no cover - compiled
    """Distance from P to segment CD, and CD's point nearest P."""
    sx, sy = dx - cx, dy - cy
    ll = sx * sx + sy * sy
    t = min(1.0, max(0.0, ((px - cx) * sx + (py - cy) * sy) / ll))
    qx, qy = cx + t * sx, cy + t * sy
    return np.hypot(px - qx, py - qy), qx, qy


@numba.njit(cache=True)
def nearest_boundary(points, poly):  # pragma: no cover - compiled
    """Distance to the boundary and the nearest boundary point, for each point."""
    m, n = points.shape[0], poly.shape[0]
    dist = np.full(m, np.inf)
    near = np.empty((m, 2))
    for i in range(m):
        px, py = points[i, 0], points[i, 1]
        for k in range(n):
            k1 = k + 1 if k + 1 < n else 0
            d, qx, qy = _point_edge(px, py, poly[k, 0], poly[k, 1], poly[k1, 0], poly[k1, 1])
            if d < dist[i]:
                dist[i] = d
                near[i, 0], near[i, 1] = qx, qy
    return dist, near


@numba.njit(cache=True)
def points_clear(points, poly, need):  # pragma: no cover - compiled
    """Whether each point lies at least ``need`` from the polygon's boundary.

    ``nearest_boundary(points, poly)[0] >= need``, bit for bit: each edge is
    measured the same way, but the search stops at the first edge nearer than
    ``need``, and an edge whose box lies farther than ``need`` (by more than
    rounding, as in :func:`segment_object_distance`) is not measured.
    """
    m, n = points.shape[0], poly.shape[0]
    out = np.ones(m, dtype=np.bool_)
    for i in range(m):
        px, py = points[i, 0], points[i, 1]
        for k in range(n):
            k1 = k + 1 if k + 1 < n else 0
            cx, cy, dx, dy = poly[k, 0], poly[k, 1], poly[k1, 0], poly[k1, 1]
            if boxes_apart(px, py, px, py, cx, cy, dx, dy, need):
                continue
            if _point_edge(px, py, cx, cy, dx, dy)[0] < need:
                out[i] = False
                break
    return out


@numba.njit(cache=True)
def _cuts_round(px, py, cx, cy, nx, ny, standing, spacing):  # pragma: no cover - compiled
    """Whether the way straight from P to N cuts the corner C round a standing robot.

    It comes within ``spacing`` of one of ``standing`` that the route P-C-N
    goes round: C-N keeps ``spacing`` from it, and P-C stays farther from it
    than P-N (P may touch its disc already).
    """
    lo_x, hi_x = min(px, nx) - spacing, max(px, nx) + spacing
    lo_y, hi_y = min(py, ny) - spacing, max(py, ny) + spacing
    for q in range(standing.shape[0]):
        sx, sy = standing[q, 0], standing[q, 1]
        if sx < lo_x or sx > hi_x or sy < lo_y or sy > hi_y:
            continue
        straight = _point_segment(sx, sy, px, py, nx - px, ny - py)
        if (
            straight < spacing
            and _point_segment(sx, sy, cx, cy, nx - cx, ny - cy) >= spacing
            and straight < (1 - 1e-9) * _point_segment(sx, sy, px, py, cx - px, cy - py)
        ):
            return True
    return False


@numba.njit(cache=True)
def advance_waypoints(
    pos, active, cur, last, wp, poly, clearance, passed, standing, spacing
):  # pragma: no cover - compiled
    """Move each robot's attractive point on along its path.

    It moves on while the next waypoint is in clear view (the segment to it
    keeps ``clearance`` from the object, so the disc could slide straight
    there), and past a waypoint the robot has come within ``passed`` of --
    but not, short of a thousandth of ``passed``, past a corner round the disc
    of a robot standing at one of ``standing``, when the straight way on would
    come within ``spacing`` of it.
    """
    for i in range(pos.shape[0]):
        if not active[i]:
            continue
        while cur[i] < last[i]:
            px, py = pos[i, 0], pos[i, 1]
            cx, cy = wp[cur[i], 0], wp[cur[i], 1]
            here = np.hypot(cx - px, cy - py)
            nx, ny = wp[cur[i] + 1, 0], wp[cur[i] + 1, 1]
            if (
                here > passed
                and segment_object_distance(px, py, nx, ny, poly, clearance) < clearance
            ):
                break
            if here > 1e-3 * passed and _cuts_round(px, py, cx, cy, nx, ny, standing, spacing):
                break
            cur[i] += 1


@numba.njit(cache=True, inline="always")
def _pair_clear(px, py, dvx, dvy, qx, qy, dwx, dwy, min_d):  # pragma: no cover - compiled
    """Whether two discs moving linearly over one step stay ``min_d`` apart throughout."""
    rx, ry = px - qx, py - qy
    vx, vy = dvx - dwx, dvy - dwy
    vv = vx * vx + vy * vy
    t = 0.0 if vv == 0 else min(1.0, max(0.0, -(rx * vx + ry * vy) / vv))
    ex, ey = rx + t * vx, ry + t * vy
    return ex * ex + ey * ey >= min_d * min_d


@numba.njit(cache=True)
def safety_filter(
    pos,
    desired,
    length,
    goal,
    may_arrive,
    moving,
    order,
    nbr_ptr,
    nbr,
    poly,
    dr,
    sr,
    dtheta,
    max_turns,
    fallback,
    fallback_to,
):  # pragma: no cover - compiled
    """Choose each robot's move for one step, safe over the whole swept step.

    Robots are taken in ``order``; each tries, in turn, a step onto its
    task-point (when within SR and ``may_arrive``), then headings ``desired``,
    ``desired +- dtheta``, ... (up to ``max_turns`` increments) at step lengths
    ``length``, ``length``/2, ``length``/4 (``length`` at most SR), then the
    heading ``fallback`` (its route's) at those lengths and, if shorter, at
    ``fallback_to`` (onto its route point), and takes the first whose disc
    keeps DR from the object (to 1e-10 DR: discs may touch it, as the instance
    format lets them) and 2 DR from every neighbour (moving as already
    decided, or standing) over the whole step (the step onto its task-point may
    end as near a robot standing on its own point as the two points lie: the
    instance lets their discs touch; refused by such a robot, the next candidate
    is the step sideways onto the line through the point square to the two
    points, whence the way in keeps that far from it); else it waits.  The fallback
    lets a robot slide into a gap a hair wider than its disc, which the whole
    increments of dtheta off the proposal miss; the step onto the route point
    lets it stop where the way on is in view (at the mouth of a slot a
    thousandth of DR wider than the disc, where every step past that point
    hits a wall).
    Returns the moves (m, 2) and a code per robot.
    """
    m = pos.shape[0]
    move = np.zeros((m, 2))
    code = np.full(m, WAIT, dtype=np.int64)
    decided = np.zeros(m, dtype=np.bool_)
    # A disc may touch the object, as the instance format lets it: asked for DR (1 +
    # 1e-9), no robot stepped onto a task-point DR from a wall, nor into a slot exactly
    # 2 DR wide (tester-36).  1e-10 DR in: a tenth of the format's TOUCH, so that a
    # step's rounding never reaches what the collision count and the motion check judge.
    obj_min = dr * (1 - 1e-10)
    rob_min = 2 * dr * (1 + 1e-9)
    for o in range(m):
        i = order[o]
        decided[i] = True
        if not moving[i]:
            continue
        px, py = pos[i, 0], pos[i, 1]
        # A robot left touching the object (or a disc) by the rounding of its last
        # step may move as long as it gets no closer: else it would be stuck for good.
        here = segment_object_distance(px, py, px, py, poly, obj_min)
        need = min(obj_min, max(here * (1 - 1e-12), dr * (1 - 1e-6)))
        gx, gy = goal[i, 0] - px, goal[i, 1] - py
        to_goal = np.hypot(gx, gy)
        n_turned = 2 + 3 * (2 * max_turns + 1)
        n_cand = n_turned + 4
        sideways = np.nan, np.nan  # onto the way in beside a standing neighbour
        for c in range(n_cand):
            if c == 0:
                if not (may_arrive[i] and to_goal <= sr):
                    continue
                dvx, dvy = gx, gy
                kind = ARRIVE
            elif c == 1:
                if np.isnan(sideways[0]):
                    continue
                dvx, dvy = sideways
                kind = SHORT
            elif c < n_turned:
                q = c - 2
                level, k = q // (2 * max_turns + 1), q % (2 * max_turns + 1)
                turn = (k + 1) // 2 * (1 if k % 2 == 1 else -1)
                step = length[i] / (2.0**level)
                ang = desired[i] + turn * dtheta
                dvx, dvy = step * np.cos(ang), step * np.sin(ang)
                kind = MOVE if level == 0 else SHORT
            else:
                level = c - n_turned
                if level < 3:
                    step = length[i] / (2.0**level)
                elif 0 < fallback_to[i] < length[i]:
                    step = fallback_to[i]
                else:
                    continue
                dvx, dvy = step * np.cos(fallback[i]), step * np.sin(fallback[i])
                kind = MOVE if level == 0 else SHORT
            # The neighbours first: in a crowd most candidates fail on them, and the
            # object's test (every edge near the step) is the dearer one.
            ok = True
            for e in range(nbr_ptr[i], nbr_ptr[i + 1]):
                j = nbr[e]
                wx, wy = (move[j, 0], move[j, 1]) if decided[j] else (0.0, 0.0)
                gap = min(
                    rob_min,
                    max(
                        np.hypot(px - pos[j, 0], py - pos[j, 1]) * (1 - 1e-12), 2 * dr * (1 - 1e-6)
                    ),
                )
                beside = kind == ARRIVE and pos[j, 0] == goal[j, 0] and pos[j, 1] == goal[j, 1]
                if beside:
                    # Onto a point next to one a robot stands on: the instance may put
                    # them 2 DR apart (their discs touching, to 1e-9 of DR).
                    ux, uy = goal[j, 0] - goal[i, 0], goal[j, 1] - goal[i, 1]
                    spacing = np.hypot(ux, uy)
                    gap = min(gap, max(spacing * (1 - 1e-12), 2 * dr * (1 - 1e-6)))
                if not _pair_clear(px, py, dvx, dvy, pos[j, 0], pos[j, 1], wx, wy, gap):
                    ok = False
                    if beside:
                        # Refused by a robot standing on the next point: from the line
                        # through this point square to theirs the way in keeps as far
                        # from it as the points lie.  Between touching points it is the
                        # only way in (a step a hair off it dips into the neighbour).
                        # Next candidate: sideways onto that line.
                        along = (px - goal[i, 0]) * ux + (py - goal[i, 1]) * uy
                        along /= spacing * spacing
                        sideways = -along * ux, -along * uy
                    break
            # A step shorter than its start's distance from the object (exact when
            # at least obj_min), by more than need and rounding, keeps clear of it
            # (the triangle inequality): the object's test could only say so.
            if ok and (
                (here >= obj_min and here - np.hypot(dvx, dvy) >= need * (1 + 1e-9) + 1e-9 * here)
                or segment_object_distance(px, py, px + dvx, py + dvy, poly, need) >= need
            ):
                move[i, 0], move[i, 1] = dvx, dvy
                code[i] = kind
                break
    return move, code


@numba.njit(cache=True)
def in_view(pos, target, active, poly, clearance):  # pragma: no cover - compiled
    """Whether each active robot could slide straight to its target ``clearance`` off the object."""
    out = np.ones(pos.shape[0], dtype=np.bool_)
    for i in range(pos.shape[0]):
        if active[i]:
            out[i] = (
                segment_object_distance(
                    pos[i, 0], pos[i, 1], target[i, 0], target[i, 1], poly, clearance
                )
                >= clearance
            )
    return out
