"""The artificial-moment motion controller: robots drive along their planned paths.

[reconstruction] The paper's moment equations were lost (``ALGORITHMS.md`` §3).
Here: an attractive point taken from the planned polyline (the paper's
Algorithm 3, as a waypoint that moves on along the path while the next one is
in clear view), an attractive moment towards it, repulsive moments from the
object within DS, coordinated moments from robots within DS (a keep-right
sidestep when two close on each other, separation otherwise), the heading set
along the resulting direction, and a step of SR along the PMDline through a
safety filter (:func:`blabench.motion.safety_filter`) that keeps every disc DR
from the object and 2 DR from every other disc over the whole swept step.

Arrival order in pockets (a hazard the paper does not discuss): a robot whose
task-point's disc would block another robot's planned path holds back until
that robot has arrived.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree

from blabench.assignment import Assignment
from blabench.errors import InvalidInstanceError
from blabench.instance import Instance, brief
from blabench.motion import ARRIVE, SHORT, WAIT, advance_waypoints, nearest_boundary, safety_filter
from blabench.paths import PathCosts

__all__ = ["Simulation", "simulate", "DEFAULTS", "route_waypoints", "run_metrics", "check_inputs"]

DEFAULTS: dict[str, float] = {
    "k_attract": 1.0,  # gain of the attractive moment
    "k_object": 0.6,  # gain of the repulsive moment from the object (within DS)
    "k_sidestep": 0.8,  # gain of the keep-right sidestep of two robots closing on each other
    "k_separate": 0.5,  # gain of the separation of robots closer than 2 DR + SR
    "corner_margin": 0.05,  # clearance of the corner waypoints beyond the task-point fence
    "max_turn": math.pi,  # the filter tries headings up to this far from the desired one
    "stuck_window": 25,  # steps without progress before a robot backs off from the object
    "escape_distance": 1.2,  # how far out it backs off, before it heads for its goal again
    "patience": 60,  # steps without any move before a stall is called a deadlock
    "livelock_window": 400,  # steps without progress before a stall is called a livelock
}
"""Controller gains and stall rules; override any of them as keyword options."""

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Simulation:
    """The run of a formation: trajectories and the figures the paper's claims need.

    Attributes
    ----------
    poses : ndarray, shape (steps + 1, m, 3)
        Every robot's ``x, y, heading`` after each step (row 0: the start).
    task_of : ndarray of intp, shape (m,)
    status : str
        ``"formed"`` when every robot stands on its task-point with its heading,
        else ``"stalled"``.
    steps : int
        Steps taken (to formation, when formed).
    arrival_step : ndarray of int, shape (m,)
        The step each robot arrived at, or -1.
    stalled : dict
        Robot index → why it never arrived (``"deadlock"``, ``"livelock"``,
        ``"step cap"``).
    travelled, planned : ndarray, shape (m,)
        Length driven and length of the planned shortest path, per robot.
    min_object_clearance, min_robot_clearance : float
        Smallest gap ever seen between a disc and the object, and between two
        discs (negative would be a collision).
    shortened, waits, holds : int
        Robot-steps shortened by the safety filter, spent waiting, and spent
        holding back for a deeper task-point.
    heading_error : ndarray, shape (m,)
        Final heading error of each arrived robot (NaN if it never arrived).
    seconds : float
    controller : str
    """

    poses: FloatArray
    task_of: npt.NDArray[np.intp]
    status: str
    steps: int
    arrival_step: npt.NDArray[np.int64]
    stalled: dict[int, str]
    travelled: FloatArray
    planned: FloatArray
    min_object_clearance: float
    min_robot_clearance: float
    shortened: int
    waits: int
    holds: int
    heading_error: FloatArray
    seconds: float = 0.0
    controller: str = "moment"
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def m(self) -> int:
        """Number of robots."""
        return len(self.task_of)

    @property
    def collisions(self) -> int:
        """Robot–object and robot–robot overlaps (0: the safety filter forbids them)."""
        tol = -1e-9
        return int(self.min_object_clearance < tol) + int(self.min_robot_clearance < tol)

    @property
    def min_clearance(self) -> float:
        """The smaller of the two minimum clearances."""
        return min(self.min_object_clearance, self.min_robot_clearance)

    @property
    def detour(self) -> FloatArray:
        """Travelled over planned length per robot (>= 1)."""
        return np.divide(self.travelled, self.planned, out=np.ones_like(self.planned),
                         where=self.planned > 0)

    def summary(self) -> dict[str, Any]:
        """The JSON summary of ``blabench simulate --json``."""
        return {"status": self.status, "steps": self.steps, "collisions": self.collisions,
                "min_clearance": self.min_clearance, "travelled": self.travelled.tolist(),
                "planned": self.planned.tolist()}


# ----------------------------------------------------------------------------- set-up


def check_inputs(instance: Instance, assignment: Assignment, costs: PathCosts) -> np.ndarray:
    """Check that an assignment and path costs belong to an instance; return ``task_of``.

    The path costs must carry the instance's digest (or none, when made by hand:
    then their paths must join its robots to its task-points), and the
    assignment's costs must be those path costs' entries of its pairs (so it was
    computed on them).
    """
    m = instance.m
    task_of = np.asarray(assignment.task_of)
    if task_of.shape != (m,):
        raise InvalidInstanceError(
            f"has {task_of.size} entries for an instance of {m} robots", field="assignment",
            value=task_of.size)
    if sorted(task_of.tolist()) != list(range(m)):
        raise InvalidInstanceError("task_of is not a permutation of the task-points",
                                   field="assignment", value=task_of.tolist()[:10])
    task_of = task_of.astype(np.intp)
    if costs.m != m:
        raise InvalidInstanceError(f"are {costs.m}x{costs.m} for an instance of {m} robots",
                                   field="path_costs", value=costs.m)
    if costs.digest and costs.digest != instance.digest:
        raise InvalidInstanceError(
            f"were computed for another instance (digest {costs.digest[:12]}..., this one's is "
            f"{instance.digest[:12]}...)", field="path_costs", value=costs.digest)
    chosen = costs.lengths[np.arange(m), task_of]
    given = np.asarray(assignment.costs, dtype=float)
    if given.shape != (m,) or not np.array_equal(given, chosen):
        i = 0 if given.shape != (m,) else int(np.flatnonzero(given != chosen)[0])
        raise InvalidInstanceError(
            "was not computed on these path costs: robot "
            f"{i}'s cost {brief(given.tolist()[i] if given.shape == (m,) else given.shape)} is "
            f"not path_costs.lengths[{i}, {int(task_of[i])}] = {chosen[i]!r}",
            field="assignment", index=i, value=given.tolist()[:10])
    for i in range(m):
        p = costs.path(i, int(task_of[i]))
        if not (np.array_equal(p[0], instance.robots[i, :2])
                and np.array_equal(p[-1], instance.tasks[task_of[i], :2])):
            raise InvalidInstanceError(
                "path_costs were computed for another instance: the path of robot "
                f"{i} does not join it to its task-point", field="path_costs", index=i)
    return task_of


def route_waypoints(instance: Instance, costs: PathCosts, task_of: np.ndarray, margin: float):
    """Each robot's attractive points: a point off every path vertex, then the task-point."""
    poly = instance.object
    to_prev = np.roll(poly, 1, axis=0) - poly
    to_next = np.roll(poly, -1, axis=0) - poly
    to_prev /= np.linalg.norm(to_prev, axis=1)[:, None]
    to_next /= np.linalg.norm(to_next, axis=1)[:, None]
    outward = -(to_prev + to_next)
    outward /= np.maximum(np.linalg.norm(outward, axis=1), 1e-12)[:, None]
    half = 0.5 * np.arccos(np.clip(np.einsum("ij,ij->i", to_prev, to_next), -1, 1))
    # Off the vertex along its outward bisector, so far that a disc there clears the
    # fence of robots standing on the task-points along both edges.
    fence = float(np.median(shapely.distance(shapely.Polygon(poly),
                                             shapely.points(instance.tasks[:, :2]))))
    clear = fence + 2 * instance.params.DR + margin
    off = np.minimum(clear / np.maximum(np.sin(half), 1e-3), 3 * clear)
    vertex_at = {tuple(v): k for k, v in enumerate(poly.tolist())}
    # The last waypoint before each task-point lies straight out from it, beyond
    # the fence, so robots step into their places from outside instead of
    # sliding along the fence through the places of others.
    goals = instance.tasks[task_of, :2]
    _, foot = nearest_boundary(np.ascontiguousarray(goals), np.ascontiguousarray(poly))
    normal = goals - foot
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-12)[:, None]
    approach = goals + (2 * instance.params.DR + 2 * margin) * normal
    points, last = [], []
    for i in range(instance.m):
        path = costs.path(i, int(task_of[i]))
        for v in path[1:-1].tolist():
            k = vertex_at.get(tuple(v))
            points.append(v if k is None else poly[k] + off[k] * outward[k])
        points += [approach[i], path[-1]]
        last.append(len(points) - 1)
    last = np.array(last, dtype=np.int64)
    first = np.concatenate([[0], last[:-1] + 1]).astype(np.int64)
    return np.asarray(points, dtype=float).reshape(-1, 2), first, last


def _holds(instance: Instance, wp, first, last, task_of) -> list[list[int]]:
    """For each robot, the robots that must arrive before it steps onto its task-point.

    Robot j waits for robot i when j's task-point lies in a pocket of the object
    and its disc would stand in i's way: within 2 DR of i's route (its waypoints
    up to the one before its own task-point).  Mutual cases cannot be ordered
    and are left to the controller.
    """
    m = instance.m
    routes = np.array([shapely.LineString(np.vstack([instance.robots[i, :2],
                                                     wp[first[i]:last[i]]]))
                       for i in range(m)])
    goals = shapely.points(instance.tasks[task_of, :2])
    blocks = shapely.distance(routes[:, None], goals[None, :]) < 2 * instance.params.DR
    # Only task-points in pockets (inside the convex hull) can seal a way: elsewhere
    # a robot goes round a standing one.
    hull = shapely.convex_hull(shapely.Polygon(instance.object))
    blocks &= shapely.contains(hull, goals)[None, :]
    np.fill_diagonal(blocks, False)
    blocks &= ~blocks.T
    return [np.flatnonzero(blocks[:, j]).tolist() for j in range(m)]


def run_metrics(instance: Instance, poses: np.ndarray) -> tuple[FloatArray, float, float]:
    """Travelled length per robot, and the smallest disc–object and disc–disc gaps seen."""
    p = instance.params
    travelled = np.linalg.norm(np.diff(poses[:, :, :2], axis=0), axis=2).sum(axis=0)
    poly = np.ascontiguousarray(instance.object)
    min_obj = min(float(nearest_boundary(np.ascontiguousarray(step[:, :2]), poly)[0].min())
                  for step in poses) - p.DR
    min_rob = np.inf
    if instance.m > 1:
        for step in poses:
            nn, _ = cKDTree(step[:, :2]).query(step[:, :2], k=2)
            min_rob = min(min_rob, float(nn[:, 1].min()))
        min_rob -= 2 * p.DR
    return travelled, min_obj, min_rob


def _neighbour_csr(tree: cKDTree, m: int, radius: float):
    pairs = tree.query_pairs(radius, output_type="ndarray")
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), int)
    both = both[np.argsort(both[:, 0], kind="stable")]
    ptr = np.searchsorted(both[:, 0], np.arange(m + 1)).astype(np.int64)
    return ptr, both[:, 1].astype(np.int64)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


# ----------------------------------------------------------------------------- the run


def simulate(instance: Instance, assignment: Assignment, path_costs: PathCosts, *,
             max_steps: int | None = None, **options: float) -> Simulation:
    """Drive every robot along its planned path to its task-point.

    Parameters
    ----------
    instance : Instance
    assignment : Assignment
        The task of each robot (``solvers.assign``).
    path_costs : PathCosts
        The planned paths (``solvers.path_costs`` of the same instance).
    max_steps : int, optional
        Step cap; by default 4 times the longest planned path in steps, plus 500.
    **options
        Gains and stall rules, see :data:`DEFAULTS`.

    Returns
    -------
    Simulation
        ``status`` is ``"formed"`` or ``"stalled"`` with each stuck robot's reason.

    Raises
    ------
    InvalidInstanceError
        If the assignment has the wrong length, is not a permutation or was not
        computed on ``path_costs``, or the path costs belong to another
        instance; on an unknown option, an option outside [0, 1e6] (``max_turn``
        [0, pi]), or a ``max_steps`` that is not an integer >= 1.
    """
    unknown = set(options) - set(DEFAULTS)
    if unknown:
        key = sorted(unknown)[0]
        raise InvalidInstanceError(f"unknown simulator option {key!r} (options: "
                                   f"{', '.join(DEFAULTS)})", field=key, value=options[key])
    for key, value in options.items():
        hi = math.pi if key == "max_turn" else 1e6
        if (isinstance(value, bool) or not isinstance(value, int | float)
                or not 0 <= value <= hi):
            raise InvalidInstanceError(f"must be a number in [0, {hi:g}], got {brief(value)}",
                                       field=key, value=value)
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(
            max_steps, int | np.integer) or max_steps < 1):
        raise InvalidInstanceError(f"must be an integer >= 1, got {brief(max_steps)}",
                                   field="max_steps", value=max_steps)
    opt = {**DEFAULTS, **options}
    start = time.perf_counter()
    task_of = check_inputs(instance, assignment, path_costs)
    p = instance.params
    m, poly = instance.m, np.ascontiguousarray(instance.object)
    planned = path_costs.lengths[np.arange(m), task_of].copy()
    if max_steps is None:
        max_steps = int(4 * planned.max() / p.SR) + 500
    goal = np.ascontiguousarray(instance.tasks[task_of, :2])
    goal_heading = instance.tasks[task_of, 2]
    wp, first, last = route_waypoints(instance, path_costs, task_of, opt["corner_margin"])
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    after = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])  # path length from each wp
    waiting_for = _holds(instance, wp, first, last, task_of)
    cur = first.copy()
    pos = instance.robots[:, :2].copy()
    heading = instance.robots[:, 2].copy()
    arrived = np.zeros(m, dtype=bool)
    arrival_step = np.full(m, -1, dtype=np.int64)
    poses = [np.c_[pos, heading]]
    shortened = waits = holds = 0
    still, best_rem, best_at = 0, np.inf, 0
    own_best = np.full(m, np.inf)
    own_best_at = np.zeros(m, dtype=np.int64)
    escape_at = np.zeros((m, 2))
    escape_until = np.zeros(m, dtype=np.int64)
    escapes = 0
    max_turns = int(round(opt["max_turn"] / p.delta_theta))
    reach = 2 * p.DR + 2 * p.SR + 1e-9  # discs that could touch within one step
    stalled: dict[int, str] = {}
    step = 0
    for step in range(1, max_steps + 1):
        active = ~arrived
        advance_waypoints(pos, active, cur, last, wp, poly, p.DR * (1 + 1e-6), p.SR)
        # A robot that has made no progress for a while backs off from the object to
        # get round the robots already standing (a local minimum of the moments).
        stuck = active & (step - own_best_at > opt["stuck_window"]) & (step >= escape_until)
        if stuck.any():
            _, foot = nearest_boundary(pos[stuck], poly)
            out = pos[stuck] - foot
            out /= np.maximum(np.linalg.norm(out, axis=1), 1e-12)[:, None]
            escape_at[stuck] = pos[stuck] + opt["escape_distance"] * out
            escape_until[stuck] = step + int(opt["escape_distance"] / p.SR) + 3
            cur[stuck] = first[stuck]  # afterwards, find the way along the route again
            own_best_at[stuck] = step + int(opt["escape_distance"] / p.SR) + 3
            escapes += int(stuck.sum())
        escaping = active & (step < escape_until)
        # A robot held back for a deeper task-point goes back to, and waits at, the
        # waypoint before its approach (outside the pocket); without one it waits.
        held = active & np.array([any(not arrived[a] for a in waiting_for[r])
                                  for r in range(m)])
        hold_at = np.where(last - first >= 2, last - 2, -1)
        route = np.where(held & (hold_at >= 0), np.minimum(cur, hold_at), cur)
        target = np.where(escaping[:, None], escape_at, wp[route])
        to_target = target - pos
        dist_target = np.linalg.norm(to_target, axis=1)
        attract = opt["k_attract"] * to_target / np.maximum(dist_target, 1e-12)[:, None]
        d_obj, near = nearest_boundary(pos, poly)
        away = (pos - near) / np.maximum(d_obj, 1e-12)[:, None]
        final = np.linalg.norm(goal - pos, axis=1) < p.DS
        pushing = np.einsum("ij,ij->i", attract, away) < 0
        weight = opt["k_object"] * np.clip((p.DS - d_obj) / p.DS, 0, 1) * (pushing & ~final)
        vec = attract + weight[:, None] * away
        remaining = np.linalg.norm(wp[cur] - pos, axis=1) + after[cur]
        better = remaining < own_best - p.SR / 4
        own_best = np.where(better, remaining, own_best)
        own_best_at = np.where(better, step, own_best_at)
        rank = np.empty(m, dtype=np.int64)
        rank[np.argsort(remaining, kind="stable")] = np.arange(m)  # 0: nearest its goal
        tree = cKDTree(pos)
        pairs = tree.query_pairs(p.DS, output_type="ndarray")
        # Coordination is between moving robots; an arrived one is a static
        # obstacle, left to the safety filter.
        pairs = pairs[active[pairs[:, 0]] & active[pairs[:, 1]]] if len(pairs) else pairs
        if len(pairs):
            # orient each pair (i, j) so that i gives way: j is nearer its goal
            swap = rank[pairs[:, 0]] < rank[pairs[:, 1]]
            i = np.where(swap, pairs[:, 1], pairs[:, 0])
            j = np.where(swap, pairs[:, 0], pairs[:, 1])
            d = pos[j] - pos[i]
            dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
            u = d / dist[:, None]
            closing = np.einsum("ij,ij->i", attract[i] - attract[j], u) > 0
            # the robot giving way sidesteps to its right; robots too close separate
            side = opt["k_sidestep"] * (1 - dist / p.DS) * closing
            sep = opt["k_separate"] * np.clip(1 - dist / (2 * p.DR + p.SR), 0, 1) * ~closing
            right = np.c_[u[:, 1], -u[:, 0]]
            np.add.at(vec, i, side[:, None] * right - sep[:, None] * u)
            np.add.at(vec, j, sep[:, None] * u)
        desired = np.arctan2(vec[:, 1], vec[:, 0])
        parked = held & ~escaping & ((hold_at < 0) | (
            np.linalg.norm(wp[np.maximum(hold_at, 0)] - pos, axis=1) <= p.SR))
        moving = active & ~parked
        holds += int(held.sum())
        order = np.argsort(rank).astype(np.int64)
        ptr, nbr = _neighbour_csr(tree, m, reach)
        move, code = safety_filter(pos, desired, goal, active & ~held, moving, order, ptr, nbr,
                                   poly, p.DR, p.SR, p.delta_theta, max_turns)
        moved = np.any(move != 0, axis=1)
        step_len = np.linalg.norm(move, axis=1)
        pos = pos + move
        heading = np.where(moved, np.arctan2(move[:, 1], move[:, 0]), heading)
        now = code == ARRIVE
        pos[now] = goal[now]
        heading[now] = goal_heading[now]  # a turn in place on the task-point
        arrived |= now
        arrival_step[now] = step
        shortened += int((code == SHORT).sum())
        waits += int(((code == WAIT) & active).sum())
        poses.append(np.c_[pos, heading])
        if arrived.all():
            break
        still = 0 if moved.any() else still + 1
        rem = float((remaining - step_len).clip(0)[~arrived].sum())
        if rem < best_rem - p.SR / 10:
            best_rem, best_at = rem, step
        if still >= opt["patience"]:
            stalled = dict.fromkeys(np.flatnonzero(~arrived).tolist(), "deadlock")
            break
        if step - best_at >= opt["livelock_window"]:
            stalled = dict.fromkeys(np.flatnonzero(~arrived).tolist(), "livelock")
            break
    if not arrived.all() and not stalled:
        stalled = dict.fromkeys(np.flatnonzero(~arrived).tolist(), "step cap")
    poses = np.asarray(poses)
    travelled, min_obj, min_rob = run_metrics(instance, poses)
    err = np.where(arrived, np.abs(_wrap(poses[-1, :, 2] - goal_heading)), np.nan)
    return Simulation(
        poses=poses, task_of=task_of, status="formed" if arrived.all() else "stalled",
        steps=step, arrival_step=arrival_step, stalled=stalled, travelled=travelled,
        planned=planned, min_object_clearance=min_obj, min_robot_clearance=min_rob,
        shortened=shortened, waits=waits,
        holds=holds, heading_error=err, seconds=time.perf_counter() - start,
        info={"max_steps": max_steps, "escapes": escapes, **opt},
    )
