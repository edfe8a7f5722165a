"""``csgraph-dijkstra``: scipy.sparse.csgraph Dijkstra on the visibility graph.

One call for all robots over one sparse graph of vertices, robots and tasks; the
fast, independent reference the other path solvers are tested against.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

from blabench.paths import DIRECT, UNREACHED, PathTree
from blabench.visgraph import VisibilityGraph
from solvers.paths.base import PathSolver
from solvers.registry import register


def tree_from_predecessors(graph: VisibilityGraph, pred: np.ndarray) -> PathTree:
    """Turn (m, n + 2m) predecessors over [vertices, robots, tasks] into a PathTree."""
    n, m = graph.n, graph.m

    def code(p: np.ndarray) -> np.ndarray:
        return np.where(p < 0, UNREACHED, np.where(p < n, p, DIRECT)).astype(np.intp)

    return PathTree(
        graph.vertices, graph.robots, graph.tasks, code(pred[:, :n]), code(pred[:, n + m :])
    )


@register
class CsgraphDijkstra(PathSolver):
    """Dijkstra from every robot at once with ``scipy.sparse.csgraph.dijkstra``."""

    name = "csgraph-dijkstra"
    summary = "scipy.sparse.csgraph Dijkstra on the visibility graph (reference)"

    def prepare(self, instance, graph):
        n, m = graph.n, graph.m
        blocks = [  # (lengths, row offset, column offset): vertex, robot and task nodes
            (graph.vv, 0, 0),
            (graph.rv, n, 0),
            (graph.rt, n, n + m),
            (graph.tv.T, 0, n + m),
        ]
        rows, cols, vals = [], [], []
        for w, r0, c0 in blocks:
            i, j = np.nonzero(np.isfinite(w) & (w > 0))
            rows.append(i + r0)
            cols.append(j + c0)
            vals.append(w[i, j])
        size = n + 2 * m
        self._graph = graph
        self._csr = coo_array(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(size, size),
        ).tocsr()

    def solve(self):
        g = self._graph
        dist, pred = dijkstra(
            self._csr, directed=True, indices=np.arange(g.n, g.n + g.m), return_predecessors=True
        )
        tree = tree_from_predecessors(g, pred)
        lengths = dist[:, g.n + g.m :]
        # A sparse matrix cannot hold a zero-length edge (a robot standing on its task-point).
        direct = g.rt <= lengths
        tree.task_last[direct] = DIRECT
        return np.where(direct, g.rt, lengths), tree
