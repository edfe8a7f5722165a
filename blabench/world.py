"""The simulator's world: robots, routes, arrival order and the swept safety check.

The world knows no controller.  Each step a controller (a ``solvers/motion``
plugin, see :class:`Controller`) looks at the world and proposes a
:class:`Command` — a direction and a step length per robot; the world then

1. keeps every robot's **disc route** (:class:`blabench.routes.DiscRoutes`) up
   to date: the current waypoint moves on while the next one is in view, and a
   robot whose waypoint is no longer in view (pushed off its route) is
   re-planned from where it stands;
2. derives the **arrival order** from geometry: robot j *waits for* robot k
   while k's remaining route passes j's task-point so that j standing there
   would be in its way: within 2 DR (k's disc would hit j's), or within
   ``(2 + block_margin) DR`` and closer, by the margin, than k will stand from
   it on its own point (a route that only *ends* next to j's point is not
   blocked: the instance keeps task-points' discs apart).  Two robots that wait
   for each other exchange their task-points (robots are identical; once per
   pair); every other cycle of waits is broken, one robot in each going first
   (:meth:`World._break_cycles` says which), until none is left.  A robot
   whose way round the points of all the robots that would block it costs at
   most ``detour`` DR more takes it, and they need not wait.  A waiting robot
   stays off the routes of the robots it waits for and of every robot on its
   way, stepping away from them if it is too close (from a robot's on its way
   first).  A robot that
   took no step exchanges task-points with a robot in its way (one within a
   step, nearer its task-point than it is, waiting for it or standing on its
   route): in a slot, or against a wall
   with robots behind it, a waiter has nowhere to step away to; a robot on its
   way swaps only if that shortens their summed straight distances to their
   points (in a queue going one way, swapping with the robot ahead would churn),
   and a robot that made no progress for half its ``patience`` behind a waiter
   that waits for it exchanges with that waiter whatever the lengths, and then
   yields to it.  Two robots on
   their way that hold each other up (one stands on the other's route, within
   a step, neither progressing) exchange task-points if that shortens the sum
   of their straight distances to them; otherwise the one in the other's way
   goes first (if each is, the one nearer its goal) and the other *yields*:
   it waits for it until its route has passed the spot where it yielded.  A
   robot sealed in by standing robots (no route round them) asks those within
   a step of it to *step aside*: off their points, waiting for it until it has
   arrived (a row behind them, standing or waiting, closes up, one disc deeper
   each);
3. moves the robots through the **safety filter**
   (:func:`blabench.motion.safety_filter`): the first candidate step, at most
   ``max_deviation`` from the proposed direction (else straight along its
   route, or onto its route point), whose swept disc keeps DR from the object
   and 2 DR from every other disc over the whole step;
4. lets a robot that reaches its task-point **turn in place** by at most
   ``max_turn`` a step to the task heading (a moving robot faces the way it
   moves, so the heading on arrival is earned, and the turning steps count);
5. flags a robot that makes no progress along its route for ``patience``
   steps on its way (steps held by the order pause the count), by itself:
   ``deadlock`` if it barely moved, ``livelock`` if it moved without getting
   closer, ``waits`` if any robot it waits for is flagged (to a fixed point);
   each flag's detail says what the robot was doing, and so does a "step cap".
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import shapely
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from blabench.errors import SolverError
from blabench.instance import TOUCH, Instance
from blabench.motion import (
    ARRIVE,
    SHORT,
    WAIT,
    advance_waypoints,
    in_view,
    safety_filter,
)
from blabench.proximity import points_near_segments, points_nearer_than, polyline_distances
from blabench.routes import DiscRoutes

__all__ = ["World", "Command", "Controller", "WORLD_OPTIONS"]

FloatArray = npt.NDArray[np.float64]

WORLD_OPTIONS: dict[str, tuple[float, float, float]] = {
    "max_turn": (math.pi / 6, 1e-9, math.pi),  # largest turn in place per step (rad)
    "max_deviation": (math.pi / 2, 0.0, math.pi),  # largest deviation the filter may take
    "block_margin": (0.1, 0.0, 10.0),  # in DR: j blocks k within (2 + margin) DR of k's route
    "patience": (150, 1, 1e6),  # steps without progress before a robot is flagged
    "detour": (2.0, 0.0, 1e6),  # in DR: longest detour taken round blocking points (a disc)
}
"""World options: default and closed range (angles in radians, lengths in DR)."""

ROUND_TRIES = 8
"""Most robots whose way round their blockers' points is tried in one step."""


@dataclass
class Command:
    """What a controller proposes for one step.

    Attributes
    ----------
    heading : ndarray, shape (m,)
        Direction each robot wants to move in.
    length : ndarray, shape (m,), optional
        Step length each wants, at most SR (default SR).
    order : ndarray of intp, shape (m,), optional
        The order in which the safety filter decides (default: nearest its goal
        first, so that robots about to arrive are not held up).
    """

    heading: FloatArray
    length: FloatArray | None = None
    order: npt.NDArray[np.intp] | None = None


class Controller(Protocol):
    """A motion controller: ``start`` once, then a ``command`` every step."""

    name: str

    def start(self, world: World, **options: float) -> None:
        """Set up for a run (the world's routes are ready; ``options`` checked)."""

    def command(self, world: World) -> Command:
        """The proposed step of every robot (ignored for robots that are not ``moving``)."""


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class World:
    """The shared state of a formation run; see the module docstring for a step.

    Parameters
    ----------
    instance : Instance
    task_of : ndarray of intp, shape (m,)
        Each robot's task-point (it may change by exchanges).
    planned_lengths : ndarray, shape (m, m)
        The path cost matrix the assignment was made on (for the planned
        length of a robot after an exchange).
    max_steps : int
    **options
        :data:`WORLD_OPTIONS`.
    """

    def __init__(
        self,
        instance: Instance,
        task_of: np.ndarray,
        planned_lengths: np.ndarray,
        max_steps: int,
        **options: float,
    ) -> None:
        self.instance = instance
        self.params = p = instance.params
        self.m = m = instance.m
        self.options = {k: v[0] for k, v in WORLD_OPTIONS.items()} | options
        self.polygon = np.ascontiguousarray(instance.object)
        self.max_steps = max_steps
        self.task_of = np.array(task_of, dtype=np.intp)
        self.planned_lengths = planned_lengths
        self.task_of_planned = self.task_of.copy()
        self.pos = instance.robots[:, :2].copy()
        self.heading = instance.robots[:, 2].copy()
        self.reached = np.zeros(m, bool)  # stands on its task-point
        self.aligned = np.zeros(m, bool)  # ... facing its heading: arrived
        self.reach_step = np.full(m, -1, np.int64)
        self.arrival_step = np.full(m, -1, np.int64)
        self.reach_error = np.full(m, np.nan)
        self.routes = DiscRoutes(self.polygon, instance.tasks[:, :2], p.DR)
        self.step_no = 0
        self.counts = dict.fromkeys(
            (
                "shortened",
                "waits",
                "holds",
                "turn_steps",
                "replans",
                "exchanges",
                "overrides",
                "no_route",
                "sealed",
                "go_rounds",
                "yields",
                "steps_aside",
            ),
            0,
        )
        # robot * (number of task-points) + task-point: the points each robot tried round
        self._round_tried = np.zeros(0, np.int64)  # (sorted)
        self.no_route = np.zeros(m, bool)  # no disc route from where it was last planned
        self.lost_view = np.zeros(m, bool)  # re-planned this step: its route point out of view
        self._fine_routes: DiscRoutes | None = None
        self._tight_routes: DiscRoutes | None = None
        self._version = 0  # of positions and routes, for the cached remaining routes
        self._route_cache = None  # (version, what _route_store returns)
        self._avoid_tried = np.zeros(m, np.int64)
        self._avoid_from = np.full((m, 2), np.nan)  # where each robot last tried
        # (a < b, a's task-point, b's, rule): each exchange once, so the exchanges end
        self._exchanged: set[tuple[int, int, int, int, str]] = set()
        self._free_lengths: tuple[int, dict[tuple[int, int], float]] = (-1, {})  # step's
        self._waiting = (np.zeros(0, np.intp), np.zeros(0, np.intp))
        self._pairs = self._waiting  # _blocks's last pairs, before the waits kept on
        self.waits_for: list[list[int]] = [[] for _ in range(m)]
        self.held = np.zeros(m, bool)
        self._stuck = np.zeros(m, bool)  # on its way, but it took no step
        self.stalled: dict[int, str] = {}
        self._yields: dict[int, tuple[int, FloatArray]] = {}  # j: (k it yields to, where)
        self._aside: dict[int, tuple[int, int]] = {}  # j: (k it makes room for, depth)
        self._for_yield: dict[int, int] = {}  # j making room behind a yielder: the yielder
        self._turned: set[tuple[int, int]] = set()  # pairs whose yield was turned round
        self._went_first: set[int] = set()  # the robots released in cycles last step
        self._closer = np.ones(m, bool)  # made progress in the last step (see _judge)
        # The standing robots on a robot's route when no route round them was found.
        self.sealed_by: dict[int, list[int]] = {}
        self.stall_detail: dict[int, str] = {}
        self._best = np.full(m, np.inf)
        self._idle = np.zeros(m, np.int64)  # steps on its way since it last got closer
        self._moved_since = np.zeros(m)
        self.poses = [np.c_[self.pos, self.heading]]
        # The route store: every route planned, one after another (cur, first and
        # last index it); _wp and _after are views of buffers that grow by doubling.
        self._wp_buffer, self._after_buffer = np.zeros((1024, 2)), np.zeros(1024)
        self._wp, self._after = self._wp_buffer[:0], self._after_buffer[:0]
        self.cur = np.zeros(m, np.int64)
        self.last = np.zeros(m, np.int64)
        self.first = np.zeros(m, np.int64)
        for i in range(m):
            self._plan(i)

    # --------------------------------------------------------------------- routes

    @property
    def goal(self) -> FloatArray:
        """Each robot's task-point, (m, 2)."""
        return self.instance.tasks[self.task_of, :2]

    @property
    def _contact(self) -> float:
        """Closer than this, a disc on a route would hit one standing on a point.

        2 DR, to a thousandth of DR: route points lie that close to their places.
        """
        return 2 * self.params.DR * (1 - 1e-3)

    @property
    def _a_step(self) -> float:
        """Within this of each other two robots are within a step of each other's discs."""
        return 2 * (self.params.DR + self.params.SR)

    @property
    def goal_heading(self) -> FloatArray:
        """Each robot's task heading, (m,)."""
        return self.instance.tasks[self.task_of, 2]

    @property
    def waypoint(self) -> FloatArray:
        """Each robot's current route point, (m, 2)."""
        return self._wp[self.cur]

    def route_of(self, i: int) -> FloatArray:
        """Robot i's route from its current waypoint to its task-point."""
        return self._wp[self.cur[i] : self.last[i] + 1]

    def route_point(self, index: np.ndarray) -> FloatArray:
        """Route points by their index in the world's route store (``cur``, ``first``, ``last``)."""
        return self._wp[index]

    def next_waypoint(self) -> FloatArray:
        """Each robot's route point after the current one (the current one at the end)."""
        return self._wp[np.minimum(self.cur + 1, self.last)]

    @property
    def remaining(self) -> FloatArray:
        """Length of each robot's remaining route, (m,)."""
        return np.linalg.norm(self.waypoint - self.pos, axis=1) + self._after[self.cur]

    @property
    def idle(self) -> np.ndarray:
        """Steps each robot has been on its way since it last got closer, (m,)."""
        return self._idle

    def _plan(
        self,
        i: int,
        avoid: FloatArray | None = None,
        radius: float | None = None,
        longest: float = np.inf,
    ) -> bool:
        """(Re-)plan robot i's disc route from where it stands; False if there is none.

        With ``avoid`` (centres of discs) the route keeps ``radius`` from them
        (default 2 DR); when there is no such route, or it is longer than
        ``longest``, the old one is kept.
        """
        route = self.routes.route(
            self.pos[i], int(self.task_of[i]), avoid, radius, None if np.isinf(longest) else longest
        )
        if avoid is not None and (route is None or _length(route) > longest):
            return False
        if route is None:
            route = self._fine_route(i, int(self.task_of[i]))
        self.no_route[i] = route is None
        if route is None:  # boxed in by the grown object: head straight for the goal
            self.counts["no_route"] += 1
            route = np.array([self.pos[i], self.goal[i]])
        # The first point is where it stands; a portal or arc point a hair from it would
        # give the controller a direction of rounding noise.
        # Not when the line past it comes nearer the object than DR: in a slot a hair
        # over 2 DR wide, a robot 9e-5 DR off the centre line would then aim along
        # the slot from there, which no step can follow (tester-35's tight_slot).
        near = np.linalg.norm(route - self.pos[i], axis=1) <= 1e-3 * self.params.DR
        skip = max(int(np.argmin(near)) if not near.all() else len(route) - 1, 1)
        if skip > 1 and skip < len(route):
            mine = np.ones(1, bool)
            past = route[skip : skip + 1]
            if not in_view(
                self.pos[i : i + 1], past, mine, self.polygon, self.params.DR * (1 - 1e-9)
            )[0]:
                skip = 1
        route = route[min(skip, len(route) - 1) :]
        seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
        after = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
        self.first[i] = len(self._wp)
        self.cur[i] = self.first[i]
        self._store(route, after)
        self.last[i] = len(self._wp) - 1
        self._version += 1
        return True

    def _fine_route(self, i: int, task: int) -> FloatArray | None:
        """Robot i's free disc route to a task-point by the fine router (None if none).

        For the gaps the coarse router closes: a robot pushed into one (in a
        passage one disc wide, say) has a route by the fine one only; and for a
        mouth under 2.006 DR, which the fine one closes, by the tight one.
        """
        if self._fine_routes is None:
            self._fine_routes = DiscRoutes(
                self.polygon, self.instance.tasks[:, :2], self.params.DR, fine=True
            )
        route = self._fine_routes.route(self.pos[i], task)
        if route is None:  # a mouth under 2.006 DR: the tight router's gaps stay open
            if self._tight_routes is None:
                self._tight_routes = DiscRoutes(
                    self.polygon, self.instance.tasks[:, :2], self.params.DR, tight=True
                )
            route = self._tight_routes.route(self.pos[i], task)
        return route

    def _store(self, route: FloatArray, after: FloatArray) -> None:
        """Append a route and its remaining lengths to the route store (no copy of it)."""
        n, q = len(self._wp), len(route)
        if n + q > len(self._after_buffer):  # a copy only when the buffers double
            wp, rest = np.zeros((2 * (n + q), 2)), np.zeros(2 * (n + q))
            wp[:n], rest[:n] = self._wp, self._after
            self._wp_buffer, self._after_buffer = wp, rest
        self._wp_buffer[n : n + q], self._after_buffer[n : n + q] = route, after
        self._wp, self._after = self._wp_buffer[: n + q], self._after_buffer[: n + q]

    def _update_routes(self) -> None:
        p = self.params
        moving = ~self.reached
        advance_waypoints(
            self.pos,
            moving,
            self.cur,
            self.last,
            self._wp,
            self.polygon,
            p.DR * (1 + 1e-6),
            p.SR / 2,
            np.ascontiguousarray(self.pos[self.reached]),
            2 * p.DR * (1 - 1e-9),
        )
        self._version += 1
        lost = moving & ~in_view(self.pos, self.waypoint, moving, self.polygon, p.DR * (1 - 1e-9))
        self.lost_view = lost
        for i in np.flatnonzero(lost):
            self._plan(int(i))
            self.counts["replans"] += 1
        self._avoid_standing()

    def _avoid_standing(self) -> None:
        """Re-plan round the standing robots any route that one of them blocks.

        Tried again for a robot only when more robots stand than at its last try,
        or when it took no step and stands elsewhere than then: a robot pushed off
        a route planned round them, touching one whose disc its leg now crosses,
        stood there for good (the last robot into a comb 2.6 DR wide).
        """
        p = self.params
        standing = np.flatnonzero(self.reached)
        movers = np.flatnonzero(~self.reached)
        if not len(standing) or not len(movers):
            return
        si, blocked = self._near_routes(self.pos[standing], 2 * p.DR * (1 + 1e-3))
        for k in _unique(blocked).tolist():
            moved = self._stuck[k] and (self.pos[k] != self._avoid_from[k]).any()
            if self._avoid_tried[k] >= len(standing) and not moved:
                continue
            self._avoid_tried[k] = len(standing)
            self._avoid_from[k] = self.pos[k]
            if self._plan(k, self.pos[standing]):
                self.counts["replans"] += 1
                self.sealed_by.pop(k, None)
            else:
                self.counts["sealed"] += 1
                self.sealed_by[k] = standing[si[blocked == k]].tolist()

    # --------------------------------------------------------------------- order

    def _route_coords(self) -> tuple[FloatArray, np.ndarray]:
        """Every robot's remaining route as one array of points, and each point's robot."""
        n = self.last - self.cur + 2  # the position, then the route from the current point
        index = np.repeat(np.arange(self.m), n)
        at = np.arange(len(index)) - np.repeat(np.cumsum(n) - n, n)  # 0 .. n-1 in each
        src = np.where(at == 0, -1, np.repeat(self.cur - 1, n) + at)
        coords = np.where((src < 0)[:, None], self.pos[index], self._wp[np.maximum(src, 0)])
        return coords, index

    def _remaining_routes(self, robots: np.ndarray | None = None) -> np.ndarray:
        """Shapely linestrings of the robots' remaining routes (default all), position first."""
        coords, start, *_ = self._route_store()
        robots = np.arange(self.m) if robots is None else np.asarray(robots, dtype=np.intp)
        n = start[robots + 1] - start[robots]
        at = np.repeat(start[robots] - np.cumsum(n) + n, n) + np.arange(n.sum())
        return shapely.linestrings(coords[at], indices=np.repeat(np.arange(len(robots)), n))

    def _route_distance(self, points: FloatArray, robots: Any) -> FloatArray:
        """Distance from each point to a robot's remaining route (``robots``: one, or one each).

        ``shapely.distance`` to the robot's line of :meth:`_remaining_routes`, bit
        for bit (:func:`blabench.proximity.polyline_distances`), with no shapely
        geometry made.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        coords, start, *_ = self._route_store()
        return polyline_distances(pts, coords, start, np.broadcast_to(robots, len(pts)))

    def _route_store(self) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, np.ndarray]:
        """The remaining routes: their points, where each robot's begin; their segments.

        ``coords, start, a, b, owner``: robot k's route (position first) is
        ``coords[start[k]:start[k + 1]]``, the points of its line in
        :meth:`_remaining_routes`; segment s runs from ``a[s]`` to ``b[s]`` on
        ``owner[s]``'s.  Kept until positions or routes change (several
        questions a step ask it).
        """
        if self._route_cache is None or self._route_cache[0] != self._version:
            coords, index = self._route_coords()
            start = np.searchsorted(index, np.arange(self.m + 1))
            same = index[:-1] == index[1:]
            segments = (coords[:-1][same], coords[1:][same], index[:-1][same])
            self._route_cache = (self._version, coords, start, *segments)
        return self._route_cache[1:]

    def _near_routes(
        self, points: FloatArray, radius: float, among: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (point index, robot k): the point lies within ``radius`` of k's remaining route.

        Only robots not on their points count (and of those only ``among``, a
        mask, if given).  The routes are cut into their segments, each of which
        visits only the grid cells of the points near it
        (:func:`blabench.proximity.points_near_segments`): a long route's box
        would hold most of the scene.
        """
        _, _, a, b, owner = self._route_store()
        active = ~self.reached if among is None else ~self.reached & among
        # shapely.dwithin's answers (the same distance, operation for operation), by a grid
        return points_near_segments(points, a, b, owner, active, radius)

    def _blocks(self, changed: set[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (j, k): j, standing on its task-point, would block k's remaining route.

        With ``changed``, the robots whose route or task-point changed since the
        last call (in this step's order), only the pairs with one of them are
        found again: the others' depend on nothing that changed.  (The pairs
        come in another order then; every rule that reads them is of sets.)
        """
        movers = np.flatnonzero(~self.reached)
        if len(movers) < 2:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        reach = (2 + self.options["block_margin"]) * self.params.DR
        if changed is None:
            j, k = self._passing(movers, None, reach)
        else:
            new = np.zeros(self.m, bool)
            new[list(changed)] = True
            j, k = self._pairs
            keep = ~new[j] & ~new[k]
            j1, k1 = self._passing(movers, new, reach)  # all points, the changed routes
            j2, k2 = self._passing(movers[new[movers]], ~new, reach)  # and the reverse
            j, k = np.concatenate([j[keep], j1, j2]), np.concatenate([k[keep], k1, k2])
        self._pairs = (j, k)
        # Hysteresis: a wait lasts until k's route has moved a step's length clear of
        # j's point, so that a route nudged back and forth does not flip it each step.
        pj, pk = self._waiting
        still = ~self.reached[pj] & ~self.reached[pk]
        pj, pk = pj[still], pk[still]
        if len(pj):
            known = _among(pj * self.m + pk, j * self.m + k)
            pj, pk = self._passes(pj[~known], pk[~known], reach + 2 * self.params.SR)
            j, k = np.concatenate([j, pj]), np.concatenate([k, pk])
        return j, k

    def _passing(
        self, js: np.ndarray, among: np.ndarray | None, reach: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (j, k) of :meth:`_passes`, j of ``js`` and k of ``among`` (a mask, or all)."""
        gi, k = self._near_routes(self.goal[js], reach, among)
        j = js[gi]
        keep = j != k
        return self._passes(j[keep], k[keep], reach)

    def _passes(self, j: np.ndarray, k: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """The pairs whose k passes j's task-point within ``reach`` on its way.

        k's disc on its route would hit j standing on its point (closer than
        2 DR, to a thousandth of DR: route points lie that close to their
        places), or k passes within ``reach`` of that point *and* closer, by the
        block margin, than k will stand from it on its own point.  A route that
        merely ends next to j's point (neighbouring points in a slot or along a
        fence, the instance keeping their discs apart) is not blocked: without
        this rule such neighbours each "block" the other, and the cycle's
        tie-break could send the shallow one in first, sealing the deep one.
        """
        if not len(j):
            return j, k
        p, goal = self.params, self.goal
        end = _norms(goal[j] - goal[k])
        # d < contact, or d < reach and d < end - margin: d below the larger bound
        below = np.maximum(
            self._contact, np.minimum(reach, end - self.options["block_margin"] * p.DR)
        )
        coords, start, *_ = self._route_store()
        keep = points_nearer_than(goal[j], coords, start, k, below)  # shapely.distance's
        return j[keep], k[keep]

    def _go_round(self, j: np.ndarray, k: np.ndarray) -> set[int]:
        """Re-plan robots round the points of the robots that would block them, if cheap; those.

        Robot k takes a route that keeps the block distance from the points of
        all the robots that would block it (and from the standing robots) when
        it is at most ``detour`` DR longer than its remaining route; they then
        need not wait for it.  Tried again for k only when a task-point it has not
        tried round yet blocks it (a set that came and went made robots shuttle).
        """
        p = self.params
        reach = (2 + self.options["block_margin"]) * p.DR * (1 + 1e-6)
        standing = self.pos[self.reached]
        rem = self.remaining
        changed: set[int] = set()
        order = np.argsort(k, kind="stable")
        j, k = j[order], k[order]
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
        ends = [*starts[1:].tolist(), len(k)]
        # A robot is tried again only if a point that blocks it is new to it: a set
        # that comes and goes is no news.
        codes = k.astype(np.int64) * len(self.instance.tasks) + self.task_of[j]
        news = np.add.reduceat(~_among(codes, self._round_tried), starts) > 0
        # The robots with the least way left first (the nearest to their blockers, and
        # the cheapest searches); the others next step: it bounds a step's time at large m.
        news = np.flatnonzero(news)
        first = news[np.argsort(rem[k[starts[news]]], kind="stable")[:ROUND_TRIES]]
        tried = [self._round_tried]
        for s in first.tolist():
            r, blockers = int(k[starts[s]]), j[starts[s] : ends[s]]
            tried.append(codes[starts[s] : ends[s]])
            avoid = np.vstack([self.goal[blockers], standing])
            if self._plan(r, avoid, reach, rem[r] + self.options["detour"] * p.DR):
                self.counts["go_rounds"] += 1
                changed.add(r)
                pj, pk = self._waiting
                self._waiting = (pj[pk != r], pk[pk != r])
        self._round_tried = _unique(np.concatenate(tried))
        return changed

    def _exchange(self, j: np.ndarray, k: np.ndarray, hold_ups: list[tuple[int, int]]) -> set[int]:
        """Exchange the task-points of robots that block each other; the robots that did.

        Four rules exchange a pair (robots are identical).  Each rule makes a
        given exchange (a giving task-point s to b for t) once, so a pair may
        swap back once (they may have changed places since) but the exchanges
        end:

        * mutual waiters: j waits for k and k for j;
        * a robot in the way: k could not move at all last step, and j, not on
          its point, stands within a step of k's disc and nearer k's task-point
          (straight) than k's remaining route is long, and either waits for k
          or stands on k's remaining route (within 2 DR of it: k cannot pass
          it).  j cannot keep off k's route there (a wall or other robots
          behind it), or the two meet head-on in a passage one disc wide, so j
          goes on to k's point and k takes j's.  A j on its way (not a
          waiter) swaps only if that shortens their summed straight distances,
          and any j only if it lowers the sum of their squared route lengths
          (:meth:`_squares_fall`: in a queue, the deeper point goes to the
          robot ahead, and never back);
        * a hold-up (:meth:`_hold_ups`), when the exchange shortens the sum of the
          two robots' straight distances to their task-points (one of them is
          on the other's way in, the other on its way out);
        * a deadlock (:meth:`_deadlocks`): a robot that made no progress for half
          its patience behind a waiter, waiting for it, that could not keep off
          its route; no other rule exchanges them back, and the robot that was
          stuck yields to the waiter (a yield not turned round).
        """
        m = self.m
        code = j.astype(np.int64) * m + k
        back = _among(code, _unique(k.astype(np.int64) * m + j))  # k waits for j too
        mutual = _unique(code[back & (j < k)])  # by a, then b
        pairs = [(int(c) // m, int(c) % m, "mutual") for c in mutual.tolist()]
        a, b = self._in_the_way(j, k)
        if len(a):
            fresh = np.array(
                [
                    self._key(x, y, "in the way") not in self._exchanged
                    for x, y in zip(a.tolist(), b.tolist(), strict=True)
                ],
                bool,
            )
            a, b = a[fresh], b[fresh]
            # For each stuck robot, the robot in its way nearest it of those whose
            # exchange with it lowers their summed squared route lengths (searched
            # in that order, as few route lengths as need be).
            by = np.lexsort((np.linalg.norm(self.pos[a] - self.pos[b], axis=1), b))
            first: dict[int, int] = {}
            for x, y in zip(a[by].tolist(), b[by].tolist(), strict=True):
                if y not in first and self._squares_fall(x, y):
                    first[y] = x
            pairs += [(x, y, "in the way") for y, x in first.items()]
        pairs += [(x, y, "deadlock") for x, y in self._deadlocks(j, k)]
        goal, pos = self.goal, self.pos
        for a, b in hold_ups:
            now = np.linalg.norm(pos[[a, b]] - goal[[a, b]], axis=1).sum()
            if np.linalg.norm(pos[[a, b]] - goal[[b, a]], axis=1).sum() < now:
                pairs.append((a, b, "hold-up"))
        busy: set[int] = set()
        for a, b, rule in pairs:
            pair, key = (a, b), self._key(a, b, rule)
            if key in self._exchanged or busy & set(pair):
                continue
            self._exchanged.add(key)
            busy |= set(pair)
            self.task_of[[a, b]] = self.task_of[[b, a]]
            if rule == "deadlock":  # not undone by another rule (the squares rise, say)
                self._exchanged |= {self._key(a, b, r) for r in ("mutual", "in the way", "hold-up")}
                for y in (a, b):  # nor held by the yield the waiter could not make
                    if self._yields.get(y, (-1,))[0] in (a, b):
                        del self._yields[y]
                # The waiter goes first: the robot that was stuck yields to it, and
                # makes room (the yield is not turned round).  Else the waiter,
                # wedged where it was, could wait for it again (its new point next
                # to where the other stands).
                self._yields[b] = (a, self.pos[b].copy())
                self._turned.add((min(a, b), max(a, b)))
                self.counts["yields"] += 1
            self._best[[a, b]] = np.inf  # progress is judged on the new routes
            self._plan(a)
            self._plan(b)
            self.counts["exchanges"] += 1
        if busy:  # their waits were about the old task-points
            pj, pk = self._waiting
            gone = np.zeros(m, bool)
            gone[list(busy)] = True
            keep = ~gone[pj] & ~gone[pk]
            self._waiting = (pj[keep], pk[keep])
        return busy

    def _deadlocks(self, j: np.ndarray, k: np.ndarray) -> list[tuple[int, int]]:
        """Pairs (a, b): a waits for b and stands in its way, b stuck for half its patience.

        b made no progress for ``patience / 2`` steps (it stood still, or
        shuttled); a, waiting for b (or yielding to it), stands within a step of
        b's disc and within 2 DR of b's route (b cannot pass it).  The waiter could
        not keep off b's way (in the pocket of a bend, say) and the in-the-way
        exchange did not fire: their summed squared route lengths would not
        fall, as the waiter backed off along b's way.  Exchanged, the waiter
        goes first: b yields to it (:meth:`_exchange`).
        """
        idle = np.flatnonzero(~self.reached & (self._idle >= self.options["patience"] / 2))
        if not len(idle):
            return []
        b, a = self._on_route_near(idle, np.flatnonzero(self.held & ~self.reached))
        yj, yk = self._yield_pairs()  # a yielder waits for it too
        known = _unique(np.concatenate([j * self.m + k, yj * self.m + yk]).astype(np.int64))
        waits = _among(a.astype(np.int64) * self.m + b, known)
        return [
            (x, y)
            for x, y in zip(a[waits].tolist(), b[waits].tolist(), strict=True)
            if self._key(x, y, "deadlock") not in self._exchanged
        ]

    def _in_the_way(self, j: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (a, b): a stands in the way of b, which is held up by it.

        a is within a step of b's disc, nearer b's task-point than b's remaining
        route is long, and waits for b or stands within 2 DR of b's route; b
        took no step last step, or (a being a waiter, which should have kept off
        b's route and could not) b made no progress in it.
        """
        stuck = self._stuck & ~self.reached
        slow = ~self._closer & ~self.reached & ~self.held
        blocked = np.flatnonzero(stuck | slow)
        if not len(blocked):
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        wait = (stuck | slow)[k] & ~self.reached[j]
        x, others = self._on_route_near(blocked, np.flatnonzero(~self.reached))
        a = np.concatenate([j[wait], others]).astype(np.intp)
        b = np.concatenate([k[wait], x]).astype(np.intp)
        pos, goal = self.pos, self.goal
        close = np.linalg.norm(pos[a] - pos[b], axis=1) <= self._a_step
        ahead = np.linalg.norm(pos[a] - goal[b], axis=1) < self.remaining[b]
        close &= stuck[b] | self.held[a]
        # A robot on its way in the other's way (not a waiter, which cannot step off):
        # only a swap that shortens their summed straight distances to their points; in
        # a queue going one way the robot ahead is nearer everyone's point, and
        # swapping with it would churn.
        now = np.linalg.norm(pos[a] - goal[a], axis=1) + np.linalg.norm(pos[b] - goal[b], axis=1)
        swap = np.linalg.norm(pos[a] - goal[b], axis=1) + np.linalg.norm(pos[b] - goal[a], axis=1)
        close &= self.held[a] | (swap < now)
        code = _unique((a * self.m + b)[close & ahead])
        return code // self.m, code % self.m

    def _on_route_near(
        self, robots: np.ndarray, among: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (x, y): robot y, of ``among``, within a step of x's disc and on x's route.

        On it: within 2 DR of x's remaining route, where x's disc cannot pass y's.
        """
        balls = cKDTree(self.pos[among]).query_ball_point(self.pos[robots], self._a_step)
        x = np.repeat(robots, [len(nb) for nb in balls])  # each robot, by each near it
        y = among[np.concatenate(balls).astype(np.intp)] if len(x) else x
        apart = y != x
        x, y = x[apart], y[apart]
        on = self._route_distance(self.pos[y], x) < 2 * self.params.DR
        return x[on], y[on]

    def _squares_fall(self, a: int, b: int) -> bool:
        """Whether exchanging a's and b's task-points lowers the sum of their squared route lengths.

        The free disc routes from where they stand.  In a queue the exchange that
        gives the deeper point to the robot ahead lowers it and the exchange back
        raises it (for points along one line, the summed squares are least when
        the order of robots and points agrees), so a pair in a passage cannot undo
        an exchange while they keep their order.
        """
        ta, tb = int(self.task_of[a]), int(self.task_of[b])
        now = self._free_length(a, ta) ** 2 + self._free_length(b, tb) ** 2
        return self._free_length(a, tb) ** 2 + self._free_length(b, ta) ** 2 < now

    def _free_length(self, i: int, task: int) -> float:
        """Length of robot i's disc route to a task-point, ignoring the robots (inf if none).

        Kept for the step (the robots have not moved): a stuck robot's candidates
        ask for its own length each.
        """
        if self._free_lengths[0] != self.step_no:
            self._free_lengths = (self.step_no, {})
        lengths = self._free_lengths[1]
        if (i, task) not in lengths:
            route = self.routes.route(self.pos[i], task)
            if route is None:  # as _plan finds it
                route = self._fine_route(i, task)
            lengths[i, task] = np.inf if route is None else _length(route)
        return lengths[i, task]

    def _key(self, a: int, b: int, rule: str) -> tuple[int, int, int, int, str]:
        lo, hi = min(a, b), max(a, b)
        return lo, hi, int(self.task_of[lo]), int(self.task_of[hi]), rule

    def _step_aside(self) -> None:
        """Robots in the way of a robot sealed in by standing robots make room for it.

        k is sealed by standing robots (no disc route round them,
        :meth:`_avoid_standing`) and made no progress in the last step; each of
        them within a step of k's disc stops standing and *makes room* for k:
        it waits for k until k has reached its point, keeping
        ``(2 + block_margin) DR`` off k's route (and off no other route, only off
        the points of the robots on their way).
        Where two points guard a passage one disc wide (either side of a
        T-junction, say) the robot standing on one seals the other's way, and
        only a step aside lets the second robot by.  A robot making room that
        the robots behind it stop (it took no step) makes them
        (:meth:`_behind_of`) make room too, one disc deeper:
        ``(2 + block_margin + 2 d) DR`` off k's route at depth d, so a row of
        robots in a passage closes up.
        So do the robots behind a yielder (:meth:`_yields_now`) that could not
        step off the route of the robot it yields to, one disc deeper than it,
        until the yield ends.
        Once for a robot, k and their points, so the rule ends.
        """
        # Room made behind a yielder is made until the yield ends, not k's arrival.
        ended = {
            j
            for j, y in self._for_yield.items()
            if self._yields.get(y, (-1,))[0] != self._aside[j][0]
        }
        self._aside = {
            j: kd for j, kd in self._aside.items() if not self.reached[kd[0]] and j not in ended
        }
        self._for_yield = {j: y for j, y in self._for_yield.items() if j in self._aside}
        new: list[tuple[int, int, int, int]] = []  # (j, k, depth, the yielder behind which)
        for k, sealers in self.sealed_by.items():
            if self.reached[k] or self._closer[k]:
                continue
            close = [
                j for j in sealers if np.linalg.norm(self.pos[j] - self.pos[k]) <= self._a_step
            ]
            new += [(j, k, 0, -1) for j in close if self.reached[j]]
        # Robots making room for k, or yielding to it, that could not step off its
        # route (they took no step): the standing and held robots behind them make
        # room, one disc deeper.
        pushed = [
            (j, k, d, self._for_yield.get(j, -1))
            for j, (k, d) in self._aside.items()
            if self._stuck[j] and self.held[j]
        ]
        pushed += [
            (j, k, 0, j) for j, (k, _) in self._yields.items() if self._stuck[j] and self.held[j]
        ]
        for j, k, depth, via in pushed:
            if not self.reached[k]:
                new += [(s, k, depth + 1, via) for s in self._behind_of(j, k, via)]
        for j, k, depth, via in new:
            key = self._key(j, k, "step aside")
            if key in self._exchanged:
                continue
            self._exchanged.add(key)
            self._aside[j] = (k, depth)
            if via >= 0:
                self._for_yield[j] = via
            else:
                self._for_yield.pop(j, None)
            self.counts["steps_aside"] += 1
            if self.reached[j]:  # off its point
                self.reached[j] = self.aligned[j] = False
                self.arrival_step[j] = -1
                self._best[j], self._idle[j] = np.inf, 0
                self._plan(j)
                self.sealed_by.pop(k, None)  # not sealed by standing robots now

    def _behind_of(self, j: int, k: int, head: int = -1) -> list[int]:
        """The robots behind j: touching it, farther than j from k's route.

        Standing or held robots.  In a row behind a yielder, ``head``, also those
        farther than j from it, and robots on their way that took no step (queued
        behind the row): k's route may pass on the far side of a wall, nearer the
        row's far end than j (a spiral's outer turn behind a row in its inner
        one).  Touching: within 2 DR + SR of j, a step (SR) short of touching or
        closer.
        """
        p = self.params
        rows = self.reached | self.held
        in_row = head >= 0 and head != j  # behind a yielder, not the yielder itself
        others = np.flatnonzero(rows | self._stuck if in_row else rows)
        touching = np.linalg.norm(self.pos[others] - self.pos[j], axis=1) <= 2 * p.DR + p.SR
        behind = others[touching & (others != j) & (others != k) & (others != head)]
        if not len(behind):
            return []
        deeper = self._route_distance(self.pos[behind], k) > self._route_distance(self.pos[j], k)
        deeper &= rows[behind]
        if in_row:
            from_head = np.linalg.norm(self.pos[behind] - self.pos[head], axis=1)
            deeper |= from_head > np.linalg.norm(self.pos[j] - self.pos[head])
        return behind[deeper].tolist()

    def _update_order(self) -> None:
        """Who waits for whom this step; robots that block each other exchange task-points."""
        m = self.m
        self._step_aside()
        j, k = self._blocks()
        rounded = self._go_round(j, k) if len(j) and self.options["detour"] > 0 else set()
        if rounded:
            j, k = self._blocks(rounded)
        hold_ups = self._hold_ups()
        swapped = self._exchange(j, k, hold_ups)
        if swapped:
            j, k = self._blocks(swapped)
            hold_ups = [(a, b) for a, b in hold_ups if not swapped & {a, b}]
        yj, yk = self._yields_now(hold_ups)
        aj = np.array(list(self._aside), dtype=np.intp)
        ak = np.array([k for k, _ in self._aside.values()], dtype=np.intp)
        j, k = np.concatenate([j, yj, aj]), np.concatenate([k, yk, ak])
        code = _unique(j.astype(np.int64) * m + k)  # a pair may come from two rules
        j, k = (code // m).astype(np.intp), (code % m).astype(np.intp)  # by j, then k
        if len(j):
            j, k = self._break_cycles(j, k)
        bounds = [0, *np.searchsorted(j, np.arange(1, m)).tolist(), len(j)]
        waited = k.tolist()  # robot a waits for waited[bounds[a]:bounds[a + 1]]
        self.waits_for = [waited[bounds[a] : bounds[a + 1]] for a in range(m)]
        self.held = (np.bincount(j, minlength=m) > 0) & ~self.reached
        self._waiting = (j, k)

    def _hold_ups(self) -> list[tuple[int, int]]:
        """Pairs (a, b) of robots on their way that hold each other up; a goes first.

        They are within a step of each other's discs, one (or each) stands
        within 2 DR of the other's remaining route (that one cannot pass it),
        neither is held, and neither made progress in the last step (beat its
        best remaining length by a quarter step, as the judge counts it).  The
        one that stands in the other's way goes first (it is ahead); if each is
        in the other's way, the one nearer its task-point does.
        """
        p = self.params
        idle = np.flatnonzero(~self.reached & ~self._closer & ~self.held)
        if len(idle) < 2:
            return []
        out = []
        rem = self.remaining
        pairs = idle[cKDTree(self.pos[idle]).query_pairs(self._a_step, output_type="ndarray")]
        if not len(pairs):
            return []
        first, second = pairs[:, 0], pairs[:, 1]
        a_way = (self._route_distance(self.pos[first], second) < 2 * p.DR).tolist()
        b_way = (self._route_distance(self.pos[second], first) < 2 * p.DR).tolist()
        for a, b, a_in_way, b_in_way in zip(
            first.tolist(), second.tolist(), a_way, b_way, strict=True
        ):
            if a_in_way and b_in_way:
                out.append((a, b) if rem[a] <= rem[b] else (b, a))
            elif a_in_way or b_in_way:
                out.append((a, b) if a_in_way else (b, a))
        return out

    def _yields_now(self, hold_ups: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (j, k): j yields to k, which holds it up; j waits for it.

        Of two robots that hold each other up (:meth:`_hold_ups`) and did not
        exchange, the one that does not go first yields: it waits for the other,
        keeping off its route, until the other's remaining route no longer
        passes within the block distance (and a step) of the spot where it
        yielded.  Without this, two robots entering a mouth one disc wide from
        either side (or a symmetric pair under a reciprocal controller) hold
        each other off forever.  A yield that cannot be made is turned round
        (once for a pair) only when no robot stands behind the yielder to make
        room for it (:meth:`_step_aside`).  A yield to a robot that yields to a
        third is dropped: the robot in a mouth yielded to one that yielded to a
        third, which the robot in the mouth blocked.
        """
        p = self.params
        reach = (2 + self.options["block_margin"]) * p.DR + 2 * p.SR
        keep = {}
        for j, (k, spot) in self._yields.items():
            if self.reached[j] or self.reached[k]:
                continue
            if self._route_distance(spot, k)[0] < reach:
                keep[j] = (k, spot)
        # A yield that cannot be made (the yielder took no step and still stands on
        # the other's way), with no robot behind the yielder that could make room
        # for it (:meth:`_step_aside`), is turned round, once for a pair.
        for j, (k, _) in list(keep.items()):
            pair = (min(j, k), max(j, k))
            if (
                self._stuck[j]
                and k not in keep
                and pair not in self._turned
                and self._route_distance(self.pos[j], k)[0] < 2 * p.DR
                and not self._behind_of(j, k)
            ):
                self._turned.add(pair)
                del keep[j]
                keep[k] = (j, self.pos[k].copy())
        # A yield to a robot that yields to a third makes way for none that goes first.
        keep = {j: y for j, y in keep.items() if keep.get(y[0], (j,))[0] == j}
        self._yields = keep
        for k, j in hold_ups:
            if j in self._yields or k in self._yields:
                continue
            self._yields[j] = (k, self.pos[j].copy())
            self.counts["yields"] += 1
        return self._yield_pairs()

    def _yield_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The yields as pairs (j, k): j yields to k."""
        yj = np.array(list(self._yields), dtype=np.intp)
        yk = np.array([k for k, _ in self._yields.values()], dtype=np.intp)
        return yj, yk

    def _break_cycles(self, j: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Break every cycle of waits (j waits for k): in each, one robot goes first.

        It is chosen by these rules, each narrowing the last while any robot is
        left: one that would seal no other robot of the cycle in, standing on its
        point (its point within 2 DR of that robot's route, and no disc route
        round it and the standing robots); not one that gives way to another
        robot of the cycle (a yielder, or a robot making room whose point would
        seal the robot it makes room for: released, it went back and sealed it
        again); the one that went first in a cycle last step (as robots move, who
        would seal whom changes, and a choice flipping each step let neither
        pass); the one nearest its goal.  Repeated until no cycle is left (one
        robot's release need not break every cycle through the others), so every
        chain of waits ends at a robot on its way, which is judged by itself.
        The pairs left keep their order.
        """
        m, rem = self.m, self.remaining
        touch = self._contact
        standing = self.pos[self.reached]
        sealed: dict[tuple[int, int], bool] = {}  # (a, b): a standing would seal b in

        def seals_in(a: int, b: int) -> bool:
            if (a, b) not in sealed:
                avoid = np.vstack([self.goal[a], standing])
                sealed[a, b] = self.routes.route(self.pos[b], int(self.task_of[b]), avoid) is None
            return sealed[a, b]

        released: set[int] = set()
        while True:
            w = coo_array((np.ones(len(j)), (j, k)), shape=(m, m)).tocsr()
            n, label = connected_components(w, directed=True, connection="strong")
            cycles = np.flatnonzero(np.bincount(label, minlength=n) > 1)
            if not len(cycles):
                self._went_first = released
                return j, k
            seals = np.zeros(m, bool)
            inside = label[j] == label[k]
            pj, pk = j[inside], k[inside]
            near = self._route_distance(self.goal[pj], pk) < touch
            for a, b in zip(pj[near].tolist(), pk[near].tolist(), strict=True):
                seals[a] = seals[a] or seals_in(a, b)
            for c in cycles.tolist():
                members = np.flatnonzero(label == c)
                free = members[~seals[members]]
                pool = free if len(free) else members
                giving = np.zeros(len(pool), bool)
                for at, x in enumerate(pool.tolist()):
                    if x in self._yields:
                        giving[at] = label[self._yields[x][0]] == c
                    elif x in self._aside:
                        y = self._aside[x][0]
                        giving[at] = label[y] == c and seals_in(x, y)
                if (~giving).any():
                    pool = pool[~giving]
                again = np.array([x in self._went_first for x in pool.tolist()], bool)
                if again.any():  # the choice holds while it may
                    pool = pool[again]
                first = int(pool[np.argmin(rem[pool])])
                released.add(first)
                keep = (j != first) | (label[k] != c)
                j, k = j[keep], k[keep]
                self.counts["overrides"] += 1

    def _hold_moves(self, heading: FloatArray, length: FloatArray) -> np.ndarray:
        """Held robots wait off the others' routes, or step away from them; mask of waiters."""
        p = self.params
        parked = np.zeros(self.m, bool)
        held = np.flatnonzero(self.held)
        if not len(held):
            return parked
        clear = np.full(self.m, (2 + self.options["block_margin"]) * p.DR)
        making_room = np.full(self.m, -1)  # the robot each makes room for
        for j, (k, depth) in self._aside.items():  # a row making room closes up
            clear[j] += 2 * p.DR * depth
            making_room[j] = k
        # A held robot keeps off the routes of the robots it waits for, and off the
        # route of every robot on its way (not held), so that it blocks nobody.
        # Only routes within clear + SR matter: a spatial query finds them.
        hi, k = self._near_routes(self.pos[held], clear[held].max() + p.SR)
        j = held[hi]
        wj, wk = self._waiting  # this step's waits
        waited = _among(j * self.m + k, wj * self.m + wk)
        keep = (j != k) & (~self.held[k] | waited)
        # A robot making room for k keeps off k's route only: the routes back to
        # their points of the robots ahead of it in the row are not in the way.
        # But it keeps as far off the point of a robot on its way: standing within
        # 2 DR of it, it would seal that point.
        on_point = ~self.held[k] & (np.linalg.norm(self.pos[j] - self.goal[k], axis=1) < clear[j])
        keep &= (making_room[j] < 0) | (k == making_room[j]) | on_point
        j, k = j[keep], k[keep]
        if not len(j):
            return parked
        d = self._route_distance(self.pos[j], k)
        starts = np.flatnonzero(np.r_[True, j[1:] != j[:-1]])  # the pairs come by robot
        nearest = np.full(self.m, np.inf)
        nearest[j[starts]] = np.minimum.reduceat(d, starts)
        parked = self.held & (nearest >= clear) & (nearest < clear + p.SR)
        close = self.held & (nearest < clear)
        if not close.any():
            return parked
        # Too close: step straight away from the nearest route it must keep off, of
        # a robot on its way if there is one (a held robot's route can wait).
        by = np.flatnonzero(d < clear[j])  # (every j is held)
        by = by[np.lexsort((d[by], self.held[k[by]], j[by]))]
        first = by[np.r_[True, j[by][1:] != j[by][:-1]]]  # each robot's pair to step off
        r = j[first]
        lines = shapely.shortest_line(shapely.points(self.pos[r]), self._remaining_routes(k[first]))
        foot = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 1]
        away = self.pos[r] - foot
        ok = np.linalg.norm(away, axis=1) > 1e-12 * p.DR
        heading[r[ok]] = np.arctan2(away[ok, 1], away[ok, 0])
        length[r[ok]] = np.minimum(p.SR, clear[r[ok]] - d[first][ok])
        parked[r[~ok]] = True
        return parked

    # --------------------------------------------------------------------- the step

    def _checked(self, command: Any) -> tuple[FloatArray, FloatArray, np.ndarray | None]:
        """The command's arrays, checked (a controller's slip must not reach compiled code)."""
        name = f"controller command (step {self.step_no + 1})"
        if not isinstance(command, Command):
            raise SolverError(
                f"{name}: expected a blabench.world.Command, got {type(command).__name__}"
            )
        m, out = self.m, []
        for what, value in (("heading", command.heading), ("length", command.length)):
            if value is None and what == "length":
                out.append(np.full(m, self.params.SR))
                continue
            try:
                a = np.array(value, dtype=float)
            except (TypeError, ValueError) as exc:
                raise SolverError(f"{name}: {what} is not numbers ({exc})") from None
            if a.shape != (m,) or not np.isfinite(a).all():
                raise SolverError(
                    f"{name}: {what} must be {m} finite numbers, got shape "
                    f"{a.shape}" + ("" if a.shape != (m,) else " with NaN or inf")
                )
            if what == "length" and (a < 0).any():
                raise SolverError(f"{name}: length must be >= 0, got {a.min():g}")
            out.append(np.minimum(a, self.params.SR) if what == "length" else a)
        order = None
        if command.order is not None:
            order = np.asarray(command.order)
            if (
                order.shape != (m,)
                or not np.issubdtype(order.dtype, np.integer)
                or not np.array_equal(np.sort(order), np.arange(m))
            ):
                raise SolverError(f"{name}: order must be a permutation of the {m} robots")
            order = order.astype(np.int64)
        return out[0], out[1], order

    def step(self, command: Command) -> None:
        """Apply one command: filter, move, arrive, turn, and judge progress."""
        p, m = self.params, self.m
        heading, length, order = self._checked(command)
        self.step_no += 1
        parked = self._hold_moves(heading, length)
        turning = self.reached & ~self.aligned
        moving = ~self.reached & ~parked
        rem = self.remaining
        if order is None:
            order = np.argsort(rem, kind="stable").astype(np.int64)
        reach = 2 * p.DR + 2 * p.SR + 1e-9 * p.DR
        tree = cKDTree(self.pos)
        ptr, nbr = _neighbour_csr(tree, m, reach)
        # Whole increments of delta_theta up to max_deviation, to the digits delta_theta
        # is given in (the default 0.0349066 for 2 degrees: 45 of them make 90): rounded
        # to the nearest, delta_theta = pi turned a blocked robot round at full step.
        max_turns = math.floor(self.options["max_deviation"] / p.delta_theta * (1 + 1e-5))
        goal = np.ascontiguousarray(self.goal)
        # The last resort of a robot on its way: straight along its route (in view).
        to_wp = self.waypoint - self.pos
        fallback = np.where(self.held, heading, np.arctan2(to_wp[:, 1], to_wp[:, 0]))
        fallback_to = np.where(self.held, 0.0, np.hypot(to_wp[:, 0], to_wp[:, 1]))
        move, code = safety_filter(
            self.pos,
            heading,
            length,
            goal,
            ~self.held,
            moving,
            order,
            ptr,
            nbr,
            self.polygon,
            p.DR,
            p.SR,
            p.delta_theta,
            max_turns,
            fallback,
            fallback_to,
        )
        moved = np.any(move != 0, axis=1)
        # Stuck: on its way, and took no step (the filter found none, or the
        # controller proposed none).
        self._stuck = moving & ((code == WAIT) | ~moved)
        self.pos = self.pos + move
        self._version += 1
        self.heading = np.where(moved, np.arctan2(move[:, 1], move[:, 0]), self.heading)
        now = code == ARRIVE
        self.pos[now] = goal[now]
        self.reached |= now
        self.reach_step[now] = self.step_no
        self.reach_error[now] = np.abs(_wrap(self.heading[now] - self.goal_heading[now]))
        # Robots that stood on their points at the start of the step turn in place
        # towards the task heading (one that just stepped on starts next step).
        err = _wrap(self.goal_heading - self.heading)
        limit = self.options["max_turn"]
        done = turning & (np.abs(err) <= limit)
        self.heading = np.where(turning, self.heading + np.clip(err, -limit, limit), self.heading)
        self.heading[done] = self.goal_heading[done]
        self.counts["turn_steps"] += int(turning.sum())
        facing = now & (np.abs(err) <= 1e-9)  # facing it already, to rounding
        self.heading[facing] = self.goal_heading[facing]
        newly = done | facing
        self.aligned |= newly
        self.arrival_step[newly] = self.step_no
        self.counts["shortened"] += int((code == SHORT).sum())
        self.counts["waits"] += int(((code == WAIT) & moving).sum())
        self.counts["holds"] += int((self.held & ~self.reached).sum())
        self.poses.append(np.c_[self.pos, self.heading])
        self._judge(np.linalg.norm(move, axis=1), rem)

    def _judge(self, step_len: FloatArray, rem_before: FloatArray) -> None:
        """Per-robot progress: flag robots that get no closer for ``patience`` steps.

        A robot on its way is flagged by itself: ``deadlock`` if it barely
        moved meanwhile, ``livelock`` if it moved without getting closer.  A
        robot held by the order is excused while it waits, but it waits until
        *every* robot it waits for has passed, so it is flagged ``waits`` as
        soon as one of them is flagged (to a fixed point: a chain of waiters
        behind a stalled robot is flagged whole, whatever the robots' numbers).
        """
        p = self.params
        rem = self.remaining
        better = rem < self._best - p.SR / 4
        self._closer = better
        excused = self.reached | self.held  # standing, turning or waiting by the order
        self._moved_since += step_len
        self._best = np.where(better, rem, self._best)
        # Steps on its way without progress: a step held by the order pauses the
        # count and does not restart it (a robot held on and off is judged too).
        self._idle = np.where(better, 0, self._idle + ~excused)
        self._moved_since[better | self.reached] = 0.0
        patience = self.options["patience"]
        stalled: dict[int, str] = {}
        detail: dict[int, str] = {}
        self.stalled, self.stall_detail = stalled, detail  # filled in place, read by doing()
        for i in np.flatnonzero(~excused & (self._idle >= patience)).tolist():
            kind = "livelock" if self._moved_since[i] > 2 * p.SR else "deadlock"
            stalled[i] = kind
            detail[i] = f"{kind}: {self.doing(i)}"
        waiting = np.flatnonzero(self.held & ~self.reached).tolist()
        grew = bool(stalled)  # (no robot flagged, no waiter to flag: the usual step)
        while grew:
            grew = False
            for i in waiting:
                if i not in stalled and any(k in stalled for k in self.waits_for[i]):
                    stalled[i] = "waits"
                    detail[i] = f"waits: {self.doing(i)}"
                    grew = True

    def doing(self, i: int) -> str:
        """What robot i is doing, in words (for a stall's detail)."""
        p = self.params
        rem = float(self.remaining[i])
        xy = ", ".join(f"{v:.4g}" for v in self.pos[i])  # 4 digits at any scale
        at = f"at [{xy}], {rem:.4g} from its task-point"
        if self.reached[i]:
            return f"on its task-point, turning to its heading {at}"
        if self.held[i]:
            # why it waits for each: it yields to one, makes room for one, or stands
            # clear of the routes that pass its task-point
            special = {}
            if i in self._yields:
                special[self._yields[i][0]] = "yielding: they hold each other up"
            if i in self._aside:
                special[self._aside[i][0]] = "making room for it"
            passing = [k for k in self.waits_for[i] if k not in special]
            whys = [f"robot {k} ({why})" for k, why in special.items() if k in self.waits_for[i]]
            flagged = [k for k in self.waits_for[i] if k in self.stalled]
            if i in self._aside and rem <= TOUCH * p.DR:
                # Not out of place: it gave its point up and is yet to step off.
                at += " (it stepped off its point to make room, and has not moved yet)"
            return (
                "waiting for "
                + "; ".join(
                    ([f"robots {passing} (their routes pass its task-point)"] if passing else [])
                    + whys
                )
                + (f", stalled: {flagged}" if flagged else "")
                + f", {at}"
            )
        text = f"no progress for {int(self._idle[i])} steps {at}"
        if self._moved_since[i] > 2 * p.SR:
            text += f", moving {self._moved_since[i]:.4g} meanwhile"
        if i in self.sealed_by:
            text += f"; sealed by standing robots {self.sealed_by[i]} (no route round them)"
        if self.no_route[i]:
            text += (
                "; no disc route from there (routes keep 1.00003 DR off the "
                "object: a gap under 2.00006 DR is closed to them)"
            )
        if self._stuck[i]:
            text += "; it took no step last step"
            way = self._in_its_way(i)
            if way:
                text += "; in its way: " + ", ".join(way)
        return text

    def _in_its_way(self, i: int) -> list[str]:
        """The robots within a step of robot i's disc that stand on its route, in words."""
        _, on = self._on_route_near(np.array([i]), np.arange(self.m))
        state = np.where(self.reached[on], "standing", np.where(self.held[on], "waiting", "moving"))
        return [f"robot {j} ({s})" for j, s in zip(on.tolist(), state.tolist(), strict=True)]

    # --------------------------------------------------------------------- the run

    def run(
        self, controller: Controller, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        """Step a started controller until all have arrived, all left are flagged, or the cap.

        ``progress(step, aligned)`` is called after every step (the robots on their
        points and turned to their headings so far).
        """
        start = time.perf_counter()
        while self.step_no < self.max_steps and not self.aligned.all():
            self._update_routes()
            self._update_order()
            self.step(controller.command(self))
            if progress is not None:
                progress(self.step_no, int(self.aligned.sum()))
            if self.stalled and len(self.stalled) == int((~self.aligned).sum()):
                break
        if not self.aligned.all():
            for i in np.flatnonzero(~self.aligned).tolist():
                if i not in self.stalled:
                    self.stalled[i] = "step cap"
                    self.stall_detail[i] = f"step cap {self.max_steps} reached: {self.doing(i)}"
        return {"seconds": time.perf_counter() - start}


def _norms(d: FloatArray) -> FloatArray:
    """``np.linalg.norm(d, axis=1)`` of 2-d vectors, bit for bit, without its slow reduce."""
    return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])


def _unique(codes: np.ndarray) -> np.ndarray:
    """``np.unique(codes)`` by a sort (numpy's hashing costs ms at 20 000 integers)."""
    codes = np.sort(codes)
    return codes[np.r_[True, codes[1:] != codes[:-1]]] if len(codes) else codes


def _among(codes: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``np.isin(codes, known)``, by a table of the codes' range when it is small.

    numpy's own choice between its table and a sort is made for a denser range
    than pair codes have (j m + k at m = 500: 20 000 codes in 250 000), and its
    sort costs ms there; a binary search serves ranges too wide for a table.
    """
    if len(codes) and len(known):
        span = int(known.max()) - int(known.min())
        if span <= 64 * (len(codes) + len(known)) + 65_536:
            return np.isin(codes, known, kind="table")
    known = np.sort(known)
    at = np.minimum(np.searchsorted(known, codes), max(len(known) - 1, 0))
    return known[at] == codes if len(known) else np.zeros(len(codes), bool)


def _length(route: FloatArray) -> float:
    return float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())


def _neighbour_csr(tree: cKDTree, m: int, radius: float):
    pairs = tree.query_pairs(radius, output_type="ndarray")
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), int)
    both = both[np.argsort(both[:, 0], kind="stable")]
    ptr = np.searchsorted(both[:, 0], np.arange(m + 1)).astype(np.int64)
    return ptr, both[:, 1].astype(np.int64)
