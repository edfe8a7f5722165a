"""The path-solver family: instance in, :class:`blabench.paths.PathCosts` out."""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from blabench.errors import SolverError, SolverUnavailableError
from blabench.instance import Instance
from blabench.memory import PeakMemory
from blabench.paths import PathCosts, PathTree
from blabench.threads import limited_threads
from blabench.visgraph import VisibilityGraph, check_graph, visibility_graph
from solvers.base import Solver

__all__ = ["PathSolver", "PerPairPeer", "frame"]


class PathSolver(Solver):
    """Base class of path solvers.

    Graph methods (``uses_visibility_graph``) get the shared
    :class:`~blabench.visgraph.VisibilityGraph` in ``prepare``; peers get only
    the instance and build their own structures.  ``solve`` returns the (m, m)
    lengths and either a :class:`~blabench.paths.PathTree` or per-pair polylines.
    """

    family: ClassVar[str] = "paths"
    uses_visibility_graph: ClassVar[bool] = True

    def prepare(self, instance: Instance, graph: VisibilityGraph | None) -> None:
        """Untimed set-up for one instance."""
        raise NotImplementedError  # pragma: no cover - interface

    def run(self, instance: Instance, graph: VisibilityGraph | None = None) -> PathCosts:
        """Compute the path cost matrix of an instance, timing each stage.

        Parameters
        ----------
        instance : Instance
        graph : VisibilityGraph, optional
            A visibility graph of this instance to reuse (its build time is still
            reported as ``visibility_s``); one of another instance is refused
            with an :class:`~blabench.errors.InvalidInstanceError`.  Without
            one, a graph method builds it, on the ``threads`` the method asks for.
        """
        reason = self.skip(instance)
        if reason:
            raise SolverUnavailableError(
                f"{self.method} skips {instance.name or 'this instance'}: {reason}"
            )
        with limited_threads(self.params["threads"]):
            return self._run(instance, graph)

    def _run(self, instance: Instance, graph: VisibilityGraph | None) -> PathCosts:
        memory = {}
        if self.uses_visibility_graph and graph is None:
            peak = PeakMemory().start()
            graph = visibility_graph(instance)
            memory["visibility"] = peak.stop()
        elif graph is not None:
            check_graph(graph, instance)
        peak = PeakMemory().start()
        t0 = time.perf_counter()
        self.prepare(instance, graph if self.uses_visibility_graph else None)
        t1 = time.perf_counter()
        memory["prepare"] = peak.stop()
        peak = PeakMemory().start()
        t1b = time.perf_counter()  # (the memory mark's reads are in neither phase)
        lengths, paths = self.solve()
        t2 = time.perf_counter()
        memory["search"] = peak.stop()
        lengths = np.asarray(lengths, dtype=float)
        if lengths.shape != (instance.m, instance.m) or _has_nan(lengths):
            raise SolverError(
                f"{self.method} returned lengths of shape {lengths.shape} "
                f"(expected {(instance.m, instance.m)}) or NaN"
            )
        tree = paths if isinstance(paths, PathTree) else None
        return PathCosts(
            lengths=lengths,
            method=self.method,
            visibility_s=graph.build_s if graph is not None else 0.0,
            prepare_s=t1 - t0,
            search_s=t2 - t1b,
            tree=tree,
            polylines=None if tree is not None else paths,
            digest=instance.digest,
            memory=memory,
        )


def _has_nan(a: np.ndarray, rows: int = 1 << 24) -> bool:
    """Whether a 2-d float array holds a NaN, a few rows at a time (not an m x m bool copy)."""
    step = max(1, rows // max(1, a.shape[1]))
    return any(np.isnan(a[r : r + step]).any() for r in range(0, len(a), step))


class PerPairPeer(PathSolver):
    """A public peer called one query per (robot, task) pair, the way a user would.

    Subclasses build their environment in ``prepare`` and answer ``query``.
    """

    uses_visibility_graph: ClassVar[bool] = False
    max_queries: ClassVar[int] = 250_000
    # As shipped, the peers are not exact: measured, pyvisgraph is up to 27 % off on an
    # instance shifted by 1e5 and extremitypathfinder finds no path for a quarter of the
    # pairs shifted by 1e9; the runner compares them with the reference PCM.
    exact: ClassVar[bool] = False

    def skip(self, instance: Instance) -> str | None:
        """Decline instances whose m**2 queries would take too long."""
        if instance.m**2 > self.max_queries:
            return f"{instance.m**2} queries exceed this peer's limit of {self.max_queries}"
        return None

    def query(self, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray:
        """The (k, 2) polyline of one shortest path."""
        raise NotImplementedError  # pragma: no cover - interface

    def solve(self):
        robots, tasks = self._instance.robots[:, :2], self._instance.tasks[:, :2]
        m = len(robots)
        lengths = np.full((m, m), np.inf)
        polylines = []
        for i in range(m):
            row = []
            for j in range(m):
                start, goal = tuple(robots[i]), tuple(tasks[j])
                try:
                    line = np.asarray(self.query(start, goal), dtype=float).reshape(-1, 2)
                except Exception as exc:  # noqa: BLE001 - a peer's own failure, named
                    raise SolverError(
                        f"{self.name} failed on robot {i}, task {j}: {type(exc).__name__}: {exc}"
                    ) from None
                if len(line) < 2 and start == goal:  # a robot already on its task-point
                    line = np.array([start, goal])
                if len(line) >= 2:
                    lengths[i, j] = np.linalg.norm(np.diff(line, axis=0), axis=1).sum()
                row.append(line)
            polylines.append(tuple(row))
        return lengths, tuple(polylines)


def frame(instance: Instance, pad: float = 2.0) -> np.ndarray:
    """A counter-clockwise box round the object, robots and tasks (for peers that need one)."""
    pts = np.vstack([instance.object, instance.robots[:, :2], instance.tasks[:, :2]])
    (x0, y0), (x1, y1) = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    return np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
