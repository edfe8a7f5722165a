"""``visibility-dijkstra``: networkx Dijkstra on the visibility graph (the paper's comparison)."""

from __future__ import annotations

import networkx as nx
import numpy as np

from blabench.paths import DIRECT, UNREACHED, PathTree
from solvers.paths.base import PathSolver
from solvers.registry import register


@register
class VisibilityDijkstra(PathSolver):
    """One networkx single-source Dijkstra per robot over vertices and task-points.

    Nodes are ``("v", k)`` and ``("t", j)``; task-points are sinks (edges only
    into them: no path bends at a task-point).  Each robot is joined to the graph
    for its own search and removed after.
    """

    name = "visibility-dijkstra"
    summary = "networkx Dijkstra per robot on the visibility graph (the paper's comparison)"

    def prepare(self, instance, graph):
        g = nx.DiGraph()
        g.add_nodes_from(("v", k) for k in range(graph.n))
        g.add_nodes_from(("t", j) for j in range(graph.m))
        i, j = np.nonzero(np.isfinite(graph.vv) & (graph.vv > 0))
        g.add_weighted_edges_from(
            (("v", a), ("v", b), w)
            for a, b, w in zip(i.tolist(), j.tolist(), graph.vv[i, j].tolist(), strict=True)
        )
        t, k = np.nonzero(np.isfinite(graph.tv))
        g.add_weighted_edges_from(
            (("v", b), ("t", a), w)
            for a, b, w in zip(t.tolist(), k.tolist(), graph.tv[t, k].tolist(), strict=True)
        )
        self._g, self._graph = g, graph

    def solve(self):
        graph, g = self._graph, self._g
        n, m = graph.n, graph.m
        lengths = np.full((m, m), np.inf)
        vertex_prev = np.full((m, n), UNREACHED, dtype=np.intp)
        task_last = np.full((m, m), UNREACHED, dtype=np.intp)
        for i in range(m):
            src = ("r", i)
            k = np.flatnonzero(np.isfinite(graph.rv[i]))
            t = np.flatnonzero(np.isfinite(graph.rt[i]))
            g.add_weighted_edges_from(
                [(src, ("v", int(a)), graph.rv[i, a]) for a in k]
                + [(src, ("t", int(b)), graph.rt[i, b]) for b in t]
            )
            pred, dist = nx.dijkstra_predecessor_and_distance(g, src)
            g.remove_node(src)
            for (kind, idx), d in dist.items():
                if kind == "r":
                    continue
                p = pred[(kind, idx)][0]
                code = DIRECT if p[0] == "r" else p[1]
                if kind == "v":
                    vertex_prev[i, idx] = code
                else:
                    lengths[i, idx] = d
                    task_last[i, idx] = code
        return lengths, PathTree(graph.vertices, graph.robots, graph.tasks, vertex_prev, task_last)
