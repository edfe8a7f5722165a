"""Validators that recompute results from the raw data (public, for users and tests).

They share no code with the solvers: path checks use shapely's exact DE-9IM
predicates, not the visibility kernel of :mod:`blabench.geometry`.
"""

from __future__ import annotations

import numpy as np
import shapely

from blabench.instance import Instance
from blabench.paths import PathCosts

__all__ = ["path_problems", "is_valid_path_costs"]


def path_problems(instance: Instance, costs: PathCosts, *, rtol: float = 1e-9,
                  bends_at_vertices: bool = True, pairs=None) -> list[str]:
    """Everything wrong with the paths of a PCM, as readable lines (empty when all is well).

    Each polyline must start at its robot, end at its task-point, bend only at
    polygon vertices (when ``bends_at_vertices``), not enter the object's
    interior, and be exactly as long as its entry in ``costs.lengths``.

    Parameters
    ----------
    pairs : iterable of (i, j), optional
        The pairs to check (default: all m**2).
    """
    poly = shapely.Polygon(instance.object)
    vertices = {tuple(v) for v in instance.object.tolist()}
    problems = []
    lines, where = [], []
    m = instance.m
    for i, j in pairs if pairs is not None else ((i, j) for i in range(m) for j in range(m)):
        p = costs.path(i, j)
        tag = f"path({i}, {j})"
        if not np.array_equal(p[0], instance.robots[i, :2]):
            problems.append(f"{tag} starts at {p[0].tolist()}, not at robot {i}")
        if not np.array_equal(p[-1], instance.tasks[j, :2]):
            problems.append(f"{tag} ends at {p[-1].tolist()}, not at task {j}")
        if bends_at_vertices:
            stray = [q for q in p[1:-1].tolist() if tuple(q) not in vertices]
            if stray:
                problems.append(f"{tag} bends at {stray[0]}, not a polygon vertex")
        length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        want = float(costs.lengths[i, j])
        if not abs(length - want) <= rtol * max(1.0, abs(want)):
            problems.append(f"{tag} is {length!r} long but lengths[{i}, {j}] = {want!r}")
        for a, b in zip(p[:-1], p[1:], strict=True):
            if not np.array_equal(a, b):
                lines.append(shapely.LineString([a, b]))
                where.append(tag)
    if lines:
        enters = shapely.relate_pattern(np.array(lines, dtype=object), poly, "T********")
        for k in np.flatnonzero(enters)[:20]:
            problems.append(f"{where[k]}: segment {lines[k].wkt} enters the object")
    return problems


def is_valid_path_costs(instance: Instance, costs: PathCosts, **kwargs) -> bool:
    """Whether :func:`path_problems` finds nothing."""
    return not path_problems(instance, costs, **kwargs)
