"""Path cost matrices: the lengths of the shortest object-avoiding paths, and the paths."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from blabench.errors import InvalidInstanceError

__all__ = ["PathTree", "PathCosts", "LastVertices", "DIRECT", "UNREACHED"]

DIRECT = -1
"""Predecessor code: the robot itself (the segment from the robot is direct)."""
UNREACHED = -2
"""Predecessor code: no path was found."""

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


class LastVertices:
    """The last vertex of each robot's path to each task-point, found when asked for.

    What ``PathTree.task_last`` holds for a search that does not keep it (an (m, m)
    matrix of indices is 12.8 GB at m = 40000): from each robot's lengths to the
    vertices, the vertices each task-point sees and the task-points each robot
    sees, the same rule that made the lengths picks the same vertex -- the direct
    segment if the robot sees the task-point, else the first of its seen vertices
    (in increasing order) with the least ``dist[i, k] + |k task|``.

    ``last[i, j]`` is one entry; ``np.asarray(last)`` the whole (m, m) matrix.
    """

    def __init__(
        self,
        dist: FloatArray,
        indptr: IntArray,
        nbr: IntArray,
        wgt: FloatArray,
        rt_indptr: IntArray,
        rt_indices: npt.NDArray[np.int32],
    ):
        self._dist, self._indptr, self._nbr, self._wgt = dist, indptr, nbr, wgt
        self._rt_indptr, self._rt_indices = rt_indptr, rt_indices

    @property
    def shape(self) -> tuple[int, int]:
        """(m, m)."""
        return len(self._dist), len(self._indptr) - 1

    def _one(self, i: int, j: int) -> int:
        seen = self._rt_indices[self._rt_indptr[i] : self._rt_indptr[i + 1]]
        at = np.searchsorted(seen, j)
        if at < len(seen) and seen[at] == j:
            return DIRECT
        e = slice(self._indptr[j], self._indptr[j + 1])
        via = self._dist[i, self._nbr[e]] + self._wgt[e]
        if not len(via) or not np.isfinite(via.min()):
            return UNREACHED
        return int(self._nbr[e][np.argmin(via)])  # the first least, as the search's `<`

    def __getitem__(self, key):
        if (
            isinstance(key, tuple)
            and len(key) == 2
            and all(isinstance(k, int | np.integer) for k in key)
        ):
            m, mt = self.shape
            i, j = (
                int(k) + size if k < 0 else int(k) for k, size in zip(key, (m, mt), strict=True)
            )
            if not (0 <= i < m and 0 <= j < mt):
                raise IndexError(f"index {key} out of range for shape {self.shape}")
            return self._one(i, j)
        return np.asarray(self)[key]

    def __array__(self, dtype=None, copy=None):
        m, mt = self.shape
        out = np.array(
            [[self._one(i, j) for j in range(mt)] for i in range(m)], dtype=np.intp
        ).reshape(m, mt)
        return out if dtype is None else out.astype(dtype)


@dataclass(frozen=True, eq=False)
class PathTree:
    """Shortest-path trees of every robot over the polygon's vertices.

    Attributes
    ----------
    vertices, robots, tasks : ndarray, shapes (n, 2), (m, 2), (m, 2)
    vertex_prev : ndarray of intp, shape (m, n)
        For robot i, the vertex before vertex k on its shortest path to k, or
        ``DIRECT`` when k is reached straight from the robot.
    task_last : ndarray of intp, shape (m, m), or LastVertices
        For robot i, the last vertex of its path to task j, or ``DIRECT``
        (:class:`LastVertices` finds each entry when asked for).
    """

    vertices: FloatArray
    robots: FloatArray
    tasks: FloatArray
    vertex_prev: IntArray
    task_last: IntArray | LastVertices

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
    memory : dict
        For each phase (``visibility``, built here, ``prepare``, ``search``) the
        process's resident set at its start and its peak during it, in MiB:
        ``{"search": {"start_mb": ..., "peak_mb": ...}, ...}``
        (:class:`blabench.memory.PeakMemory`; ``None`` where it cannot be read).
    """

    lengths: FloatArray
    method: str
    visibility_s: float = 0.0
    prepare_s: float = 0.0
    search_s: float = 0.0
    tree: PathTree | None = None
    polylines: tuple[tuple[FloatArray, ...], ...] | None = field(default=None, repr=False)
    digest: str = ""
    memory: dict[str, dict[str, float | None]] = field(default_factory=dict, repr=False)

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
