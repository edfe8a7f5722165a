"""The visibility graph of an instance: the shared input of the path solvers.

Every visibility-graph path solver starts from the same matrices, built once with
the blocked rule of :mod:`blabench.geometry`, so solvers differ only in their
search and the time of this shared work is reported apart from it.  The runner
saves it once per instance (:func:`save_graph`) and its cells reload it
(:func:`load_graph`).
"""

from __future__ import annotations

import os
import time
import zipfile
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np
import numpy.typing as npt
from scipy.spatial.distance import cdist

from blabench.errors import CacheError, InvalidInstanceError
from blabench.geometry import point_point_visibility, point_vertex_visibility, vertex_visibility
from blabench.instance import Instance

__all__ = ["VisibilityGraph", "visibility_graph", "save_graph", "load_graph", "check_graph"]

FloatArray = npt.NDArray[np.float64]


def _lengths(a: FloatArray, b: FloatArray, visible: npt.NDArray[np.bool_]) -> FloatArray:
    d = cdist(a, b)
    d[~visible] = np.inf
    return d


@dataclass(frozen=True, eq=False)
class VisibilityGraph:
    """Edge lengths between robots, polygon vertices and task-points; ``inf`` where blocked.

    Attributes
    ----------
    vertices, robots, tasks : ndarray, shapes (n, 2), (m, 2), (m, 2)
    vv : ndarray, shape (n, n)
        Vertex–vertex lengths, symmetric, 0 on the diagonal.
    rv : ndarray, shape (m, n)
        Robot–vertex lengths.
    tv : ndarray, shape (m, n)
        Task–vertex lengths.
    rt : ndarray, shape (m, m)
        Robot–task lengths of the direct segments.
    build_s : float
        Seconds taken to build it.
    digest : str
        The :attr:`~blabench.Instance.digest` of the instance it was built for
        (the path solvers refuse it for any other).
    """

    vertices: FloatArray
    robots: FloatArray
    tasks: FloatArray
    vv: FloatArray
    rv: FloatArray
    tv: FloatArray
    rt: FloatArray
    build_s: float
    digest: str = ""

    @property
    def n(self) -> int:
        """Number of polygon vertices."""
        return len(self.vertices)

    @property
    def m(self) -> int:
        """Number of robots."""
        return len(self.robots)


def visibility_graph(instance: Instance) -> VisibilityGraph:
    """Build the visibility graph of an instance (vertex, robot and task visibility).

    Returns
    -------
    VisibilityGraph
    """
    start = time.perf_counter()
    v = instance.object
    r = instance.robots[:, :2]
    t = instance.tasks[:, :2]
    vv = _lengths(v, v, vertex_visibility(v))
    rv = _lengths(r, v, point_vertex_visibility(r, v))
    tv = _lengths(t, v, point_vertex_visibility(t, v))
    rt = _lengths(r, t, point_point_visibility(r, t, v))
    return VisibilityGraph(v, r, t, vv, rv, tv, rt, time.perf_counter() - start,
                           digest=instance.digest)


_MATRICES = ("vv", "rv", "tv", "rt")


def save_graph(graph: VisibilityGraph, path: str | os.PathLike | BinaryIO) -> None:
    """Save a visibility graph as its visibility bits (``.npz``); see :func:`load_graph`.

    Only which pairs see each other is stored (one bit a pair: 0.5 MB at m = 2000),
    with the digest of its instance; the lengths are the coordinates' distances,
    recomputed on loading.
    """
    np.savez(path, build_s=graph.build_s, digest=np.str_(graph.digest), **{
        k: np.packbits(np.isfinite(getattr(graph, k)), axis=1) for k in _MATRICES})


def load_graph(path: str | os.PathLike | BinaryIO, instance: Instance) -> VisibilityGraph:
    """The visibility graph of ``instance`` saved by :func:`save_graph`.

    Its lengths are bit for bit those :func:`visibility_graph` builds, and its
    ``build_s`` the seconds that building took.

    Raises
    ------
    CacheError
        If the file is damaged (truncated, not an NPZ, missing arrays) or was saved
        for another instance (its digest or its shapes differ); the caller can
        rebuild the graph.
    """
    v, r, t = instance.object, instance.robots[:, :2], instance.tasks[:, :2]
    points = {"vv": (v, v), "rv": (r, v), "tv": (t, v), "rt": (r, t)}
    source = path if isinstance(path, str | os.PathLike) else getattr(path, "name", None)
    where = {"source": None if source is None else str(source)}
    try:
        with np.load(path, allow_pickle=False) as saved:
            bits = {k: np.asarray(saved[k]) for k in _MATRICES}
            build_s, digest = float(saved["build_s"]), str(saved["digest"])
    # A truncated or foreign file fails in zipfile, numpy's header parser or a lookup.
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
        raise CacheError(f"not a saved visibility graph ({type(exc).__name__}: {exc})",
                         field="graph", value=str(source), **where) from None
    if digest != instance.digest:
        raise CacheError(f"saved for another instance (digest {digest[:12]}..., this one's "
                         f"is {instance.digest[:12]}...)", field="digest", value=digest, **where)
    lengths = {}
    for k, (a, b) in points.items():
        if bits[k].dtype != np.uint8 or bits[k].shape != (len(a), (len(b) + 7) // 8):
            raise CacheError(
                f"shape {bits[k].shape} is not that of {len(a)} x {len(b)} visibility bits",
                field=k, value=bits[k].shape, **where)
        visible = np.unpackbits(bits[k], axis=1, count=len(b)).astype(bool)
        lengths[k] = _lengths(a, b, visible)
    return VisibilityGraph(v, r, t, **lengths, build_s=build_s, digest=instance.digest)


def check_graph(graph: VisibilityGraph, instance: Instance) -> None:
    """Refuse a visibility graph that was not built for ``instance``.

    Raises
    ------
    InvalidInstanceError
        Naming both digests (a graph made by hand, without one, is refused too).
    """
    if graph.digest != instance.digest:
        raise InvalidInstanceError(
            f"was built for another instance (digest {graph.digest[:12] or 'none'}..., this "
            f"one's is {instance.digest[:12]}...)", field="graph", value=graph.digest)
