"""Formation runs: any motion controller driven through the shared world.

:func:`simulate` checks its inputs, builds a :class:`blabench.world.World`
and steps it with a controller — a ``solvers/motion`` plugin such as
``moment`` (the paper's artificial-moment controller) or ``orca`` — and
returns a :class:`Simulation`, scored by blabench's own metrics from the poses.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from blabench.assignment import Assignment
from blabench.errors import InvalidInstanceError
from blabench.instance import TOUCH, Instance, brief
from blabench.motion import nearest_boundary
from blabench.paths import PathCosts
from blabench.world import WORLD_OPTIONS, World

__all__ = ["Simulation", "simulate", "run_metrics", "check_inputs", "check_options"]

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
        Robot-steps shortened by the safety filter, spent waiting (no safe
        step), and spent held back by the arrival order.
    heading_error : ndarray, shape (m,)
        Final heading error of each arrived robot (NaN if it never arrived).
    arrival_heading_error : ndarray, shape (m,)
        Heading error at the moment each robot reached its task-point, before
        any turn in place (NaN if it never reached it): what the paper's
        heading claim is judged on.
    reach_step : ndarray of int, shape (m,)
        The step each robot reached its task-point (it then turns in place
        until ``arrival_step``), or -1.
    task_of_planned : ndarray of intp, shape (m,)
        The assignment as given; ``task_of`` differs after exchanges.
    counts : dict
        What the world's rules did: ``exchanges`` (task-points swapped by two
        mutually blocking robots, or by a robot that cannot move and a robot
        waiting for it in its way), ``overrides`` (cycles of waits broken),
        ``replans`` (routes re-planned after a robot lost sight of its
        waypoint, or round standing robots), ``sealed`` (no way round them),
        ``go_rounds`` (routes taken round the points of robots that would
        block them), ``yields`` (a robot in another's way let it pass first),
        ``steps_aside`` (robots that made room for a robot sealed in by standing
        robots, off their points or deeper in a row, or behind a yielder that
        could not step off),
        ``turn_steps`` (robot-steps turning in place), ``no_route``
        (no disc route at all: the robot heads straight for its point).
    stall_detail : dict
        Robot index → what its stall looked like.
    touch : float
        The overlap that counts as touching in :attr:`collisions`, in length
        units: 1e-9 DR (the instance format's).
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
    arrival_heading_error: FloatArray | None = None
    reach_step: npt.NDArray[np.int64] | None = None
    task_of_planned: npt.NDArray[np.intp] | None = None
    counts: dict[str, int] = field(default_factory=dict)
    stall_detail: dict[int, str] = field(default_factory=dict)
    touch: float = TOUCH

    @property
    def m(self) -> int:
        """Number of robots."""
        return len(self.task_of)

    @property
    def collisions(self) -> int:
        """How many of the two kinds of overlap occurred: robot–object, robot–robot (0, 1 or 2).

        Not a count of events (the contract's field); 0 whenever the safety filter
        held, which :func:`blabench.validate.motion_problems` checks step by step.
        An overlap of at most ``touch`` (1e-9 DR, by which the instance format
        lets discs touch) is touching, as that check judges it at any scale.
        """
        return int(self.min_object_clearance < -self.touch) + int(
            self.min_robot_clearance < -self.touch
        )

    @property
    def min_clearance(self) -> float:
        """The smaller of the two minimum clearances."""
        return min(self.min_object_clearance, self.min_robot_clearance)

    @property
    def detour(self) -> FloatArray:
        """Travelled over planned length per robot (>= 1)."""
        return np.divide(
            self.travelled, self.planned, out=np.ones_like(self.planned), where=self.planned > 0
        )

    @property
    def free_motion_bound(self) -> int:
        """Steps the longest planned path needs at SR a step: ceil(max planned / SR)."""
        return int(self.info.get("free_motion_bound", 0))

    def summary(self) -> dict[str, Any]:
        """The JSON summary of ``blabench simulate --json``."""
        reached = self.arrival_heading_error
        return {
            "status": self.status,
            "steps": self.steps,
            "collisions": self.collisions,
            "min_clearance": self.min_clearance,
            "travelled": self.travelled.tolist(),
            "planned": self.planned.tolist(),
            "controller": self.controller,
            "free_motion_bound": self.free_motion_bound,
            "task_of": self.task_of.tolist(),
            "task_of_planned": None
            if self.task_of_planned is None
            else np.asarray(self.task_of_planned).tolist(),
            "arrival_step": np.asarray(self.arrival_step).tolist(),
            "arrival_heading_error": None
            if reached is None
            else [None if np.isnan(e) else float(e) for e in reached],
            "stalled": {str(k): v for k, v in sorted(self.stalled.items())},
            "stall_detail": {str(k): v for k, v in sorted(self.stall_detail.items())},
            "counts": dict(self.counts),
        }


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
            f"has {task_of.size} entries for an instance of {m} robots",
            field="assignment",
            value=task_of.size,
        )
    if sorted(task_of.tolist()) != list(range(m)):
        raise InvalidInstanceError(
            "task_of is not a permutation of the task-points",
            field="assignment",
            value=task_of.tolist()[:10],
        )
    task_of = task_of.astype(np.intp)
    if costs.m != m:
        raise InvalidInstanceError(
            f"are {costs.m}x{costs.m} for an instance of {m} robots",
            field="path_costs",
            value=costs.m,
        )
    if costs.digest and costs.digest != instance.digest:
        raise InvalidInstanceError(
            f"were computed for another instance (digest {costs.digest[:12]}..., this one's is "
            f"{instance.digest[:12]}...)",
            field="path_costs",
            value=costs.digest,
        )
    chosen = costs.lengths[np.arange(m), task_of]
    given = np.asarray(assignment.costs, dtype=float)
    if given.shape != (m,) or not np.array_equal(given, chosen):
        i = 0 if given.shape != (m,) else int(np.flatnonzero(given != chosen)[0])
        raise InvalidInstanceError(
            "was not computed on these path costs: robot "
            f"{i}'s cost {brief(given.tolist()[i] if given.shape == (m,) else given.shape)} is "
            f"not path_costs.lengths[{i}, {int(task_of[i])}] = {chosen[i]!r}",
            field="assignment",
            index=i,
            value=given.tolist()[:10],
        )
    for i in range(m):
        p = costs.path(i, int(task_of[i]))
        if not (
            np.array_equal(p[0], instance.robots[i, :2])
            and np.array_equal(p[-1], instance.tasks[task_of[i], :2])
        ):
            raise InvalidInstanceError(
                "path_costs were computed for another instance: the path of robot "
                f"{i} does not join it to its task-point",
                field="path_costs",
                index=i,
            )
    return task_of


def run_metrics(instance: Instance, poses: np.ndarray) -> tuple[FloatArray, float, float]:
    """Travelled length per robot, and the smallest disc–object and disc–disc gaps seen."""
    p = instance.params
    travelled = np.linalg.norm(np.diff(poses[:, :, :2], axis=0), axis=2).sum(axis=0)
    poly = np.ascontiguousarray(instance.object)
    min_obj = (
        min(
            float(nearest_boundary(np.ascontiguousarray(step[:, :2]), poly)[0].min())
            for step in poses
        )
        - p.DR
    )
    min_rob = np.inf
    if instance.m > 1:
        for step in poses:
            nn, _ = cKDTree(step[:, :2]).query(step[:, :2], k=2)
            min_rob = min(min_rob, float(nn[:, 1].min()))
        min_rob -= 2 * p.DR
    return travelled, min_obj, min_rob


def check_options(
    options: dict[str, Any],
    allowed: dict[str, tuple[float, float, float]],
) -> dict[str, float]:
    """Options as numbers within their ranges, defaults filled in, or raise naming the key."""
    unknown = set(options) - set(allowed)
    if unknown:
        key = sorted(unknown, key=str)[0]
        raise InvalidInstanceError(
            f"unknown simulator option {key!r} (options: {', '.join(allowed)})",
            field=str(key),
            value=options[key],
        )
    for key, value in options.items():
        default, lo, hi = allowed[key]
        whole = isinstance(default, int)  # a count (patience) or a switch (align)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float | np.integer | np.floating)
            or not lo <= value <= hi
            or (whole and value != int(value))
        ):
            raise InvalidInstanceError(
                f"must be {'an integer' if whole else 'a number'} in "
                f"[{lo:g}, {hi:g}], got {brief(value)}",
                field=key,
                value=value,
            )
    return {k: float(options.get(k, d)) for k, (d, _, _) in allowed.items()}


def simulate(
    instance: Instance,
    assignment: Assignment,
    path_costs: PathCosts,
    *,
    controller: Any = "moment",
    max_steps: int | None = None,
    progress: Callable[[int, int, int], None] | None = None,
    **options: float,
) -> Simulation:
    """Drive every robot along its route to its task-point with a motion controller.

    Parameters
    ----------
    instance : Instance
    assignment : Assignment
        The task of each robot (``solvers.assign``).
    path_costs : PathCosts
        The planned paths (``solvers.path_costs`` of the same instance); their
        lengths are the planned lengths the run is compared with.
    controller : str or controller, default "moment"
        A motion method (``solvers.available("motion")``) or a controller
        object (:class:`blabench.world.Controller`).
    max_steps : int, optional
        Step cap; by default 8 times the steps of the longest planned path and of
        a queue (m robots passing one point a disc apart, ``m * ceil(2 DR / SR)``
        steps), plus 500.
    progress : callable, optional
        ``progress(step, aligned, max_steps)`` after every step: the robots on
        their task-points and turned to their headings so far (a progress bar).
    **options
        World options (:data:`blabench.world.WORLD_OPTIONS`) and the
        controller's own (its ``options``).

    Returns
    -------
    Simulation
        ``status`` is ``"formed"`` or ``"stalled"`` with each stuck robot's reason.

    Raises
    ------
    InvalidInstanceError
        If the assignment has the wrong length, is not a permutation or was not
        computed on ``path_costs``, or the path costs belong to another
        instance; on an unknown option, an option outside its range, a
        ``max_steps`` that is not an integer >= 1, or a controller that is not one.
    SolverError
        If the controller proposes a command that is not one (wrong length,
        NaN, negative lengths, an order that is not a permutation).
    """
    if progress is not None and not callable(progress):
        raise InvalidInstanceError(
            f"must be callable(step, aligned, max_steps), got {type(progress).__name__}",
            field="progress",
            value=type(progress).__name__,
        )
    if isinstance(controller, str):
        import solvers  # the plugins live above the model; only a name needs them

        controller = solvers.get("motion", controller)
    if not all(callable(getattr(controller, f, None)) for f in ("start", "command")):
        raise InvalidInstanceError(
            f"must be a motion method name or a controller with start(world, **options) and "
            f"command(world) (e.g. a solvers.motion.MotionSolver), got "
            f"{type(controller).__name__}",
            field="controller",
            value=type(controller).__name__,
        )
    own = dict(getattr(controller, "options", {}))
    checked = check_options(options, {**WORLD_OPTIONS, **own})
    world_opts = {k: checked[k] for k in WORLD_OPTIONS}
    ctrl_opts = {k: checked[k] for k in own}
    if max_steps is not None and (
        isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1
    ):
        raise InvalidInstanceError(
            f"must be an integer >= 1, got {brief(max_steps)}", field="max_steps", value=max_steps
        )
    task_of = check_inputs(instance, assignment, path_costs)
    p = instance.params
    m = instance.m
    planned_before = path_costs.lengths[np.arange(m), task_of]
    if max_steps is None:
        # Room for a queue: m robots through one passage a disc apart take
        # m * ceil(2 DR / SR) steps even at full speed, on top of the longest path.
        # A crowd files slower (16 robots out of a spiral one disc wide took 9 times
        # that); the cap only ends runs still making progress, as the stall judge
        # ends the others, so it is generous.
        queue = m * math.ceil(2 * p.DR / p.SR - 1e-9)
        max_steps = int(8 * (planned_before.max() / p.SR + queue)) + 500
    world = World(instance, task_of, path_costs.lengths, int(max_steps), **world_opts)
    controller.start(world, **ctrl_opts)
    timing = world.run(
        controller,
        None if progress is None else lambda step, aligned: progress(step, aligned, max_steps),
    )
    poses = np.asarray(world.poses)
    travelled, min_obj, min_rob = run_metrics(instance, poses)
    planned = path_costs.lengths[np.arange(m), world.task_of].copy()
    goal_heading = instance.tasks[world.task_of, 2]
    err = np.where(
        world.aligned,
        np.abs((poses[-1, :, 2] - goal_heading + np.pi) % (2 * np.pi) - np.pi),
        np.nan,
    )
    return Simulation(
        poses=poses,
        task_of=world.task_of.copy(),
        status="formed" if world.aligned.all() else "stalled",
        steps=world.step_no,
        arrival_step=world.arrival_step,
        stalled=dict(world.stalled),
        travelled=travelled,
        planned=planned,
        min_object_clearance=min_obj,
        min_robot_clearance=min_rob,
        shortened=world.counts["shortened"],
        waits=world.counts["waits"],
        holds=world.counts["holds"],
        heading_error=err,
        seconds=timing["seconds"],
        controller=getattr(controller, "method", type(controller).__name__),
        info={
            "max_steps": int(max_steps),
            **world_opts,
            **ctrl_opts,
            "free_motion_bound": int(math.ceil(planned_before.max() / p.SR - 1e-9)),
            "planned_max_before": float(planned_before.max()),
            "planned_sum_before": float(planned_before.sum()),
            "planned_max_after": float(planned.max()),
            "planned_sum_after": float(planned.sum()),
        },
        arrival_heading_error=world.reach_error.copy(),
        reach_step=world.reach_step.copy(),
        task_of_planned=world.task_of_planned,
        counts=dict(world.counts),
        stall_detail=dict(world.stall_detail),
        touch=TOUCH * p.DR,
    )
