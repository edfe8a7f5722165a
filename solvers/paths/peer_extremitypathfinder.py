"""``extremitypathfinder``: the public peer of that name, one query per pair.

The object is a hole (clockwise) in a boundary box (counter-clockwise) round the scene.
"""

from __future__ import annotations

from solvers.paths.base import PerPairPeer, frame
from solvers.registry import register


@register
class ExtremityPathfinder(PerPairPeer):
    """extremitypathfinder's ``PolygonEnvironment.find_shortest_path`` per pair."""

    name = "extremitypathfinder"
    requirements = ("extremitypathfinder",)
    install = 'pip install "blabench[peers]" (or: pip install extremitypathfinder)'
    summary = "public peer: extremitypathfinder, one query per pair"

    def prepare(self, instance, graph):
        from extremitypathfinder import PolygonEnvironment

        env = PolygonEnvironment()
        env.store(
            [tuple(p) for p in frame(instance)],
            [[tuple(p) for p in instance.object[::-1]]],
            validate=False,
        )
        env.prepare()
        self._env, self._instance = env, instance

    def query(self, start, goal):
        path, _length = self._env.find_shortest_path(start, goal)
        return path
