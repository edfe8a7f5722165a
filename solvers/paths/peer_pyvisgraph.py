"""``pyvisgraph``: the public peer of that name, one query per pair."""

from __future__ import annotations

from solvers.paths.base import PerPairPeer
from solvers.registry import register


@register
class PyVisGraph(PerPairPeer):
    """pyvisgraph's ``VisGraph.shortest_path`` per pair (pure Python: small instances)."""

    name = "pyvisgraph"
    requirements = ("pyvisgraph", "tqdm")  # it imports tqdm without declaring it
    install = 'pip install "blabench[peers]" (or: pip install pyvisgraph tqdm)'
    summary = "public peer: pyvisgraph, one query per pair"
    max_queries = 10_000

    def prepare(self, instance, graph):
        import pyvisgraph as vg

        self._vg = vg
        g = vg.VisGraph()
        g.build(
            [[vg.Point(float(x), float(y)) for x, y in instance.object]], workers=1, status=False
        )
        self._g, self._instance = g, instance

    def query(self, start, goal):
        vg = self._vg
        points = self._g.shortest_path(vg.Point(*start), vg.Point(*goal))
        return [(p.x, p.y) for p in points]
