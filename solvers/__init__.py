"""Interchangeable solvers for blabench, one module per method.

Two families: ``paths`` (instance → :class:`blabench.paths.PathCosts`) and
``assignment``.  Methods are named ``name`` or ``name[k=v]``; see
:func:`available` for what can run here.

>>> import blabench, solvers
>>> inst = blabench.generate("comb", robots=5, seed=7)
>>> pc = solvers.path_costs(inst, method="two-direction")
>>> pc.lengths.shape
(5, 5)
"""

from __future__ import annotations

from typing import Any

from blabench.assignment import Assignment
from blabench.errors import InvalidInstanceError
from blabench.instance import Instance
from blabench.paths import PathCosts
from blabench.visgraph import VisibilityGraph
from solvers import assignment as _assignment  # noqa: F401 - registers the assignment solvers
from solvers import motion as _motion  # noqa: F401 - registers the motion controllers
from solvers import paths as _paths  # noqa: F401 - registers the path solvers
from solvers.registry import MethodInfo, available, get, parse_method, register

__all__ = [
    "MethodInfo",
    "assign",
    "available",
    "drive",
    "get",
    "parse_method",
    "path_costs",
    "register",
]


def path_costs(
    instance: Instance, method: str = "two-direction", graph: VisibilityGraph | None = None
) -> PathCosts:
    """The path cost matrix of an instance.

    Parameters
    ----------
    instance : blabench.Instance
    method : str
        A path method: ``two-direction`` (default), ``visibility-dijkstra``,
        ``csgraph-dijkstra``, ``extremitypathfinder``, ``pyvisgraph``, or a
        variant such as ``two-direction[variant=literal]``.
    graph : blabench.visgraph.VisibilityGraph, optional
        A visibility graph of this instance to reuse across methods.

    Returns
    -------
    PathCosts
        ``lengths`` (m, m) for ``solvers.assign``; ``path(i, j)`` for the
        simulator; the timings of the shared visibility work and of the search.

    Raises
    ------
    InvalidInstanceError
        If ``instance`` is not an Instance (a dict or a file name: make one with
        ``blabench.Instance.from_dict`` or ``blabench.load_instance`` first), or
        ``graph`` not a VisibilityGraph.
    """
    _expect("instance", instance, Instance)
    if graph is not None:
        _expect("graph", graph, VisibilityGraph)
    return get("paths", method).run(instance, graph)


def _expect(name: str, value: Any, kind: type) -> None:
    """Refuse an argument that is not a ``kind``, naming it and the type it got."""
    if not isinstance(value, kind):
        raise InvalidInstanceError(
            f"must be a blabench {kind.__name__}, got {type(value).__name__}",
            field=name,
            value=type(value).__name__,
        )


def assign(cost: Any, method: str = "bottleneck-linear") -> Assignment:
    """Assign one task-point to each robot.

    Parameters
    ----------
    cost : array_like, shape (m, m)
        Any square float matrix, e.g. ``PathCosts.lengths``; ``inf`` marks a
        forbidden pair.
    method : str
        ``bottleneck-linear`` (default, the paper's BT), ``linear``,
        ``bottleneck``, ``bottleneck-linear-mip``, ``bottleneck-linear-lp``,
        ``elimination``, or a variant such as ``linear[backend=lap]``.

    Returns
    -------
    Assignment
        ``task_of``, ``max_cost``, ``sum_cost``, ``sorted_costs``, ``status``,
        ``certificate`` (check it with ``blabench.validate.check_certificate``).
        An empty matrix, shape (0, 0), is an empty problem, as in scipy: its
        assignment is empty, ``max_cost`` and ``sum_cost`` are 0.0, and its
        certificate (empty duals) checks.

    Raises
    ------
    InvalidMatrixError
        If the matrix is not square or holds NaN, -inf or non-numbers.
    InfeasibleError
        If every assignment uses a forbidden entry.
    """
    return get("assignment", method).run(cost)


def drive(
    instance: Instance,
    assignment: Assignment,
    costs: PathCosts,
    controller: str = "moment",
    **options: Any,
):
    """Drive the robots to their task-points with a motion controller (``moment`` or ``orca``).

    Returns
    -------
    blabench.simulation.Simulation
    """
    return get("motion", controller).run(instance, assignment, costs, **options)
