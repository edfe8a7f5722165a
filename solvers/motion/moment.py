"""``moment``: the paper's improved artificial-moment controller (Section 5, Algorithms 3-4).

[paper] Each robot feels an attractive moment from its attractive point, repulsive
moments from the object within DS and coordinated moments from robots within DS;
its PMDline turns along the total moment and it steps SR along it.

[reconstruction] The equations were lost; what is built here:

* **Attractive segment (Algorithm 3).**  A_st is the robot's current route point
  (the world moves it on while the next is in view).  Before the last route
  point, A_end lies ``lambda_a * DS`` from A_st, at the angle ``sgn * theta_a``
  from the direction robot -> A_st, sgn the route's turning sign at A_st, and
  ``theta_a = pi/2`` if the angle between A_st -> next point and A_st -> robot
  exceeds pi/2, else that angle + delta_theta.  At the last route point the
  attractive point is the task-point.  *Choice (the paper does not say which
  point of the segment attracts):* the point of A_st -> A_end farthest from
  A_st, of t = 1, 1/2, 1/4, 1/8, 0, that the robot's disc can slide to in a
  straight line; so the robot starts to round a corner before it reaches it,
  and never aims at a point it cannot see.
* **Moments as vectors.**  Attractive: ``k_attract`` times the unit vector to the
  attractive point.  Repulsive, for a robot within DS of the object (d from it)
  and not in the final approach to its task-point: along the outward normal n,
  ``k_object (DS - d) / (DS - DR)`` times the attraction's component into the
  object, ``max(0, -a.n)`` — it takes back part of a push into the object, and
  leaves motion along the object alone.  Coordinated, between moving robots within
  DS: the one farther from its goal steps aside to its right (``k_sidestep``)
  when the two close on each other, and both keep apart (``k_separate``)
  inside ``2 DR + SR`` otherwise.  The PMDline turns to the direction of the
  sum, and the world's safety filter takes the step.
* **Step length.**  *Choice:* the distance to the attractive point, clipped to
  [SR/4, SR], and cut short where the disc would touch a robot standing on its
  point (docs/algorithms/motion.rst says why, and when a robot steps exactly
  onto its route point instead).
* **Heading.**  A robot faces the way it moves.  *Choice (the reconstruction, docs/algorithms/
  motion.rst, asks for the approach along the PMDline "where the space allows"):* within DS of its
  task-point T and behind it along the task heading u by b, a robot aims at
  ``T - (b/2) u``, so it closes on T's PMDline and comes in along it, when its
  disc can slide there and on to T and that last leg passes 2 DR clear of every
  other task-point, to within 1e-9 DR (option ``align``; 0 turns it off).  Where it cannot (the
  heading runs along a dense fence, or points out of the object), it comes in
  as its route does and turns in place on T (the world, at most ``max_turn`` a
  step, counted).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.spatial import cKDTree

from blabench.motion import nearest_boundary, segment_object_distance
from blabench.world import Command
from solvers.motion.base import MotionSolver
from solvers.registry import register


@numba.njit(cache=True)
def attractive_points(
    pos, before, a_st, after, is_last, lam_ds, dtheta, poly, clearance
):  # pragma: no cover - compiled
    """The attractive point of each robot on its attractive segment (Algorithm 3).

    ``before``, ``a_st``, ``after``: the route points before, at and after A_st;
    the route's turning sign at A_st is that of before -> A_st -> after.
    """
    m = pos.shape[0]
    out = a_st.copy()
    for i in range(m):
        if is_last[i]:
            continue
        dx, dy = a_st[i, 0] - pos[i, 0], a_st[i, 1] - pos[i, 1]
        d = math.hypot(dx, dy)
        nx, ny = after[i, 0] - a_st[i, 0], after[i, 1] - a_st[i, 1]
        nn = math.hypot(nx, ny)
        bx, by = a_st[i, 0] - before[i, 0], a_st[i, 1] - before[i, 1]
        bb = math.hypot(bx, by)
        if d == 0 or nn == 0 or bb == 0:
            continue
        cross = (bx * ny - by * nx) / (bb * nn)
        if abs(cross) < math.sin(dtheta):
            continue  # the route goes straight on at A_st: no segment
        sgn = 1.0 if cross > 0 else -1.0
        ux, uy = dx / d, dy / d
        # angle between A_st -> next and A_st -> robot
        phi = math.acos(min(1.0, max(-1.0, (-ux * nx - uy * ny) / nn)))
        theta = math.pi / 2 if phi > math.pi / 2 else phi + dtheta
        c, s = math.cos(sgn * theta), math.sin(sgn * theta)
        ex = a_st[i, 0] + lam_ds * (c * ux - s * uy)
        ey = a_st[i, 1] + lam_ds * (s * ux + c * uy)
        t = 1.0
        for _ in range(4):
            px = a_st[i, 0] + t * (ex - a_st[i, 0])
            py = a_st[i, 1] + t * (ey - a_st[i, 1])
            if (
                segment_object_distance(pos[i, 0], pos[i, 1], px, py, poly, clearance) >= clearance
                and segment_object_distance(a_st[i, 0], a_st[i, 1], px, py, poly, clearance)
                >= clearance
                and segment_object_distance(px, py, after[i, 0], after[i, 1], poly, clearance)
                >= clearance
            ):
                out[i, 0], out[i, 1] = px, py
                break
            t /= 2
    return out


@register
class Moment(MotionSolver):
    """The paper's improved artificial-moment controller (reconstructed)."""

    name = "moment"
    summary = "artificial-moment controller: Algorithm 3's attractive segment, moments, world"
    options = {
        "k_attract": (1.0, 0.0, 1e6),  # gain of the attractive moment
        "k_object": (0.6, 0.0, 1e6),  # gain of the repulsive moment from the object
        "k_sidestep": (0.8, 0.0, 1e6),  # gain of the keep-right sidestep of closing robots
        "k_separate": (0.5, 0.0, 1e6),  # gain of the separation of robots inside 2 DR + SR
        "align": (1, 0, 1),  # 1: come in along the task-point's PMDline where there is room
    }

    def command(self, world) -> Command:
        p, o = world.params, self.opt
        pos, goal = world.pos, world.goal
        # Coordination is between robots on their way; one standing or held back by
        # the arrival order is an obstacle, left to the safety filter.
        active = ~world.reached & ~world.held
        before = np.where((world.cur > world.first)[:, None], world.route_point(world.cur - 1), pos)
        at = attractive_points(
            pos,
            np.ascontiguousarray(before),
            np.ascontiguousarray(world.waypoint),
            np.ascontiguousarray(world.next_waypoint()),
            world.cur == world.last,
            p.lambda_a * p.DS,
            p.delta_theta,
            world.polygon,
            p.DR * (1 + 1e-6),
        )
        if o["align"]:
            at = self._approach(world, at)
        to = at - pos
        attract = o["k_attract"] * to / np.maximum(np.linalg.norm(to, axis=1), 1e-300)[:, None]
        d_obj, near = nearest_boundary(pos, world.polygon)
        away = (pos - near) / np.maximum(d_obj, 1e-300)[:, None]
        final = np.linalg.norm(goal - pos, axis=1) < p.DS
        # The repulsive moment takes back part of the attraction's push into the
        # object (its normal component), more the nearer the object: it does not
        # shove a robot off a route that runs along the object.
        into = np.minimum(np.einsum("ij,ij->i", attract, away), 0)
        near_obj = np.clip((p.DS - d_obj) / (p.DS - p.DR), 0, 1) if p.DS > p.DR else 0.0
        weight = -o["k_object"] * near_obj * into * ~final
        vec = attract + weight[:, None] * away
        self._coordinate(world, vec, attract, active)
        # Not past the attractive point in one step (a robot swept past a narrow mouth
        # and back), but no shorter than SR/4 -- unless the robot, getting no closer,
        # was just re-planned for losing sight of its route point and aims at the new
        # one itself (not within a thousandth of DR, where routes drop their points):
        # then it steps onto it.  A robot a hair from a portal in a passage one disc
        # wide stepped SR/4 past it, lost it from view, was re-planned onto it and
        # stepped past it again.
        dist = np.linalg.norm(to, axis=1)
        onto = (at == world.waypoint).all(axis=1) & world.lost_view & (world.idle > 0)
        onto &= dist > 1e-3 * p.DR
        length = np.where(onto, np.minimum(dist, p.SR), np.clip(dist, p.SR / 4, p.SR))
        heading = np.where(onto, np.arctan2(to[:, 1], to[:, 0]), np.arctan2(vec[:, 1], vec[:, 0]))
        return Command(heading=heading, length=self._short_of_standing(world, heading, length))

    @staticmethod
    def _short_of_standing(world, heading, length):
        """Each step cut short where its disc would touch a robot standing on its point.

        A robot comes up to a standing disc in its way instead of stepping into it:
        the filter turns a full step into it aside as far as it must, which between
        two standing discs is to one side, then back to the other.  One touching the
        disc already (within a thousandth of DR) keeps its step, which the filter
        turns along the disc.
        """
        p, pos = world.params, world.pos
        movers, standing = np.flatnonzero(~world.reached), np.flatnonzero(world.reached)
        if not len(movers) or not len(standing):
            return length
        # Only (robot on its way, standing robot) pairs within a step of touching.
        near = cKDTree(pos[movers]).sparse_distance_matrix(
            cKDTree(pos[standing]), p.SR + 2 * p.DR, output_type="ndarray"
        )
        i, j = movers[near["i"]], standing[near["j"]]
        u = np.c_[np.cos(heading[i]), np.sin(heading[i])]
        w = pos[j] - pos[i]
        b = np.einsum("ij,ij->i", w, u)
        disc = b * b - (np.einsum("ij,ij->i", w, w) - 4 * p.DR * p.DR)
        t = np.where((b > 0) & (disc > 0), b - np.sqrt(np.maximum(disc, 0)), np.inf)
        t = np.where(t > 1e-3 * p.DR, t, np.inf)  # touching already: the filter slides it
        out = length.copy()
        np.minimum.at(out, i, t)
        return out

    def _approach(self, world, at):
        """In the final approach, aim at the task-point's PMDline where there is room.

        A robot within DS of its task-point, behind it along the task heading u by
        ``b``, aims at ``T - (b / 2) u`` (so it closes on that line and comes in
        along it) when its disc can slide there and on to T, and the last leg
        passes clear of every other task-point; else at T itself.
        """
        p = world.params
        pos, goal = world.pos, world.goal
        u = np.c_[np.cos(world.goal_heading), np.sin(world.goal_heading)]
        behind = np.einsum("ij,ij->i", goal - pos, u)
        near = (
            (world.cur == world.last)
            & ~world.reached
            & (np.linalg.norm(goal - pos, axis=1) < p.DS)
            & (behind > 0)
        )
        out = at.copy()
        idx = np.flatnonzero(near)
        if not len(idx):
            return out
        q = goal[idx] - 0.5 * behind[idx, None] * u[idx]
        ok = world.routes.clear(pos[idx], q) & world.routes.clear(q, goal[idx])
        others = (
            np.delete(world.instance.tasks[:, :2], world.task_of[idx], axis=0)
            if len(idx) == 1
            else None
        )
        for n, i in enumerate(idx.tolist()):
            if not ok[n]:
                continue
            rest = (
                others
                if others is not None
                else np.delete(world.instance.tasks[:, :2], world.task_of[i], axis=0)
            )
            if len(rest) and _segment_point_distance(q[n], goal[i], rest) < 2 * p.DR * (1 - 1e-9):
                continue
            out[i] = q[n]
        return out

    def _coordinate(self, world, vec, attract, active) -> None:
        """Add the coordinated moments of pairs of moving robots within DS."""
        p, o, pos = world.params, self.opt, world.pos
        pairs = cKDTree(pos).query_pairs(p.DS, output_type="ndarray")
        pairs = pairs[active[pairs[:, 0]] & active[pairs[:, 1]]] if len(pairs) else pairs
        if not len(pairs):
            return
        rank = np.empty(world.m, dtype=np.int64)
        rank[np.argsort(world.remaining, kind="stable")] = np.arange(world.m)
        # orient each pair (i, j) so that i gives way: j is nearer its goal
        swap = rank[pairs[:, 0]] < rank[pairs[:, 1]]
        i = np.where(swap, pairs[:, 1], pairs[:, 0])
        j = np.where(swap, pairs[:, 0], pairs[:, 1])
        d = pos[j] - pos[i]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        u = d / dist[:, None]
        closing = np.einsum("ij,ij->i", attract[i] - attract[j], u) > 0
        side = o["k_sidestep"] * (1 - dist / p.DS) * closing
        sep = o["k_separate"] * np.clip(1 - dist / (2 * p.DR + p.SR), 0, 1) * ~closing
        right = np.c_[u[:, 1], -u[:, 0]]
        np.add.at(vec, i, side[:, None] * right - sep[:, None] * u)
        np.add.at(vec, j, sep[:, None] * u)


def _segment_point_distance(a, b, points) -> float:
    """Smallest distance from the segment a-b to any of the points."""
    v = b - a
    vv = float(v @ v)
    t = np.clip(((points - a) @ v) / vv, 0, 1) if vv > 0 else np.zeros(len(points))
    return float(np.linalg.norm(a + t[:, None] * v - points, axis=1).min())
