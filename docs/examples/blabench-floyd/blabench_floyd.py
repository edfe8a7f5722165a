"""An example blabench plugin: the path cost matrix by Floyd-Warshall on the visibility graph.

Registered through the entry point ``floyd-warshall`` of the group ``blabench.solvers``
(see ``pyproject.toml`` beside this file).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import floyd_warshall

from blabench.paths import DIRECT, UNREACHED, PathTree
from solvers.paths import PathSolver


class FloydWarshall(PathSolver):
    """All-pairs shortest paths between the polygon's vertices, then robots and tasks joined."""

    name = "floyd-warshall"
    parameters = {"directed": ("no", "yes")}  # a parameter grid: the first value is the default
    summary = "Floyd-Warshall on the visibility graph (an example plugin)"

    def prepare(self, instance, graph):
        """Keep the shared visibility graph (untimed)."""
        self.graph = graph

    def solve(self):
        """The (m, m) lengths and the shortest-path tree of every robot (timed)."""
        g = self.graph
        n = g.n
        vv = np.where(np.isfinite(g.vv), g.vv, 0.0)  # csgraph: 0 is "no edge"
        d, pred = floyd_warshall(
            vv, directed=self.params["directed"] == "yes", return_predecessors=True
        )
        # robot i -> vertex k: through the best vertex h the robot sees first
        through = g.rv[:, :, None] + d[None, :, :]  # (m, h, k)
        first = through.argmin(axis=1)  # (m, n)
        to_vertex = through.min(axis=1)
        k = np.arange(n)
        prev = np.where(first == k, DIRECT, pred[first, k])
        prev = np.where(np.isfinite(to_vertex), prev, UNREACHED).astype(np.intp)
        # robot i -> task j: straight if it sees it, else through the best last vertex
        via = to_vertex[:, None, :] + g.tv[None, :, :]  # (m, j, k)
        last = via.argmin(axis=2).astype(np.intp)
        lengths = via.min(axis=2)
        direct = g.rt <= lengths
        lengths = np.where(direct, g.rt, lengths)
        last = np.where(direct, DIRECT, last)
        return lengths, PathTree(g.vertices, g.robots, g.tasks, prev, last)
