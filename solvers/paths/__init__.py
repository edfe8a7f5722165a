"""Path solvers: the path cost matrix of an instance.

Importing this package registers every built-in path solver; the peers import
their optional packages only when they run.
"""

from solvers.paths import (  # noqa: F401 - imported to register
    csgraph_dijkstra,
    peer_extremitypathfinder,
    peer_pyvisgraph,
    two_direction,
    visibility_dijkstra,
)
from solvers.paths.base import PathSolver

__all__ = ["PathSolver"]
