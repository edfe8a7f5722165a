"""Path cost matrices: the lengths of the shortest object-avoiding paths, and the paths."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from blabench.errors import InvalidInstanceError

__all__ = ["PathTree", "PathCosts", "DIRECT", "UNREACHED"]

DIRECT = -1
"""Predecessor code: the robot itself (the segment from the robot is direct)."""
UNREACHED = -2
"""Predecessor code: no path was found."""

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class PathTree:
    """Shortest-path trees of every robot over the polygon's vertices.

    Attributes
    ----------
    vertices, robots, tasks : ndarray, shapes (n, 2), (m, 2), (m, 2)
    vertex_prev : ndarray of intp, shape (m, n)
        For robot i, the vertex before vertex k on its shortest path to k, or
        ``DIRECT`` when k is reached straight from the robot.
    task_last : ndarray of intp, shape (m, m)
        For robot i, the last vertex of its path to task j, or ``DIRECT``.
    """

    vertices: FloatArray
    robots: FloatArray
    tasks: FloatArray
    vertex_prev: IntArray
    task_last: IntArray

    def path(self, i: int, j: int) -> FloatArray:
        """The (k, 2) polyline from robot i to task j."""
        chain = []
        k = int(self.task_last[i, j])
        if k == UNREACHED:
            raise ValueError(f"task {j} was not reached from robot {i}")
        while k != DIRECT:
            chain.append(k)
            k = int(self.vertex_prev[i, k])
            if k == UNREACHED or len(chain) > len(self.vertices):
                raise ValueError(f"broken predecessor chain from robot {i} to task {j}")
        return np.vstack([self.robots[i], self.vertices[chain[::-1]], self.tasks[j]])


@dataclass(frozen=True, eq=False)
class PathCosts:
    """The path cost matrix (PCM) of an instance, with its paths and timings.

    Attributes
    ----------
    lengths : ndarray, shape (m, m), float64
        ``lengths[i, j]`` is the length of the shortest path from robot i to
        task-point j that does not enter the object.  Feed it to
        ``solvers.assign``.
    method : str
        The path solver that made it, e.g. ``"two-direction"``.
    visibility_s : float
        Seconds of the shared visibility work (the same for every graph method).
    prepare_s : float
        Seconds of the method's own untimed set-up (e.g. building its graph).
    search_s : float
        Seconds of the search itself: what the paper's efficiency claim is about.
    digest : str
        The :attr:`~blabench.Instance.digest` of the instance they were computed
        for ("" when made by hand); the simulator refuses them for any other.
    """

    lengths: FloatArray
    method: str
    visibility_s: float = 0.0
    prepare_s: float = 0.0
    search_s: float = 0.0
    tree: PathTree | None = None
    polylines: tuple[tuple[FloatArray, ...], ...] | None = field(default=None, repr=False)
    digest: str = ""

    def __post_init__(self) -> None:
        lengths = np.asarray(self.lengths, dtype=float)
        if lengths.ndim != 2 or lengths.shape[0] != lengths.shape[1]:
            raise InvalidInstanceError(
                f"must be square, got shape {lengths.shape}", field="lengths", value=lengths.shape
            )
        lengths.setflags(write=False)
        object.__setattr__(self, "lengths", lengths)

    @property
    def m(self) -> int:
        """Number of robots."""
        return len(self.lengths)

    @property
    def total_s(self) -> float:
        """End-to-end seconds: visibility, set-up and search."""
        return self.visibility_s + self.prepare_s + self.search_s

    def path(self, i: int, j: int) -> FloatArray:
        """The shortest path from robot i to task-point j.

        Returns
        -------
        ndarray, shape (k, 2)
            The polyline: the robot's position, the polygon vertices it bends at,
            the task-point.
        """
        if not (0 <= i < self.m and 0 <= j < self.m):
            raise IndexError(f"robot {i}, task {j} out of range for m = {self.m}")
        if self.tree is not None:
            return self.tree.path(i, j)
        if self.polylines is not None:
            return np.asarray(self.polylines[i][j], dtype=float)
        raise ValueError(f"method {self.method!r} kept no paths")
