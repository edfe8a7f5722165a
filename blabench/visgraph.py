"""The visibility graph of an instance: the shared input of the path solvers.

Every visibility-graph path solver starts from the same matrices, built once with
the blocked rule of :mod:`blabench.geometry`, so solvers differ only in their
search and the time of this shared work is reported apart from it.  The runner
saves it once per instance (:func:`save_graph`) and its cells reload it
(:func:`load_graph`).
"""

from __future__ import annotations

import functools
import os
import time
import zipfile
from dataclasses import dataclass
from typing import BinaryIO

import numba
import numpy as np
import numpy.typing as npt
from scipy.spatial.distance import cdist

from blabench.errors import CacheError, InvalidInstanceError
from blabench.geometry import point_vertex_visibility, vertex_visibility, visible_pairs
from blabench.instance import Instance

__all__ = ["VisibilityGraph", "visibility_graph", "save_graph", "load_graph", "check_graph"]

FloatArray = npt.NDArray[np.float64]


def _lengths(a: FloatArray, b: FloatArray, visible: npt.NDArray[np.bool_]) -> FloatArray:
    d = cdist(a, b)
    d[~visible] = np.inf
    return d


@numba.njit(cache=True)
def _dense_rows(indptr, indices, r0, r1, width):  # pragma: no cover - compiled
    """Rows r0..r1 of sparse boolean rows as a dense (r1 - r0, width) block."""
    out = np.zeros((r1 - r0, width), dtype=np.bool_)
    for i in range(r0, r1):
        for e in range(indptr[i], indptr[i + 1]):
            out[i - r0, indices[e]] = True
    return out


@dataclass(frozen=True, eq=False)
class VisibilityGraph:
    """Which robots, polygon vertices and task-points see each other, and the edge lengths.

    Kept compact: the vertex-vertex lengths (n x n), which robots and task-points
    see which vertices (bools, m x n), and the task-points each robot sees (sparse
    rows: a robot sees well under 1 % of the task-points round a large object, and
    a dense m x m matrix would be 12.8 GB of lengths at m = 40000).  The dense
    length matrices ``rv``, ``tv`` and ``rt`` are made from them when first asked
    for (``inf`` where blocked, the coordinates' distances elsewhere, as
    ``scipy.spatial.distance.cdist`` gives them) and kept.

    Attributes
    ----------
    vertices, robots, tasks : ndarray, shapes (n, 2), (m, 2), (m, 2)
    vv : ndarray, shape (n, n)
        Vertex-vertex lengths, symmetric, 0 on the diagonal, ``inf`` where blocked.
    rv_seen, tv_seen : ndarray of bool, shape (m, n)
        Which vertices each robot, each task-point sees.
    rt_indptr, rt_indices : ndarray of int64, shape (m + 1,); ndarray of int32
        Robot i sees task-points ``rt_indices[rt_indptr[i]:rt_indptr[i + 1]]``
        (increasing).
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
    rv_seen: npt.NDArray[np.bool_]
    tv_seen: npt.NDArray[np.bool_]
    rt_indptr: npt.NDArray[np.int64]
    rt_indices: npt.NDArray[np.int32]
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

    @functools.cached_property
    def rv(self) -> FloatArray:
        """Robot-vertex lengths, shape (m, n), ``inf`` where blocked."""
        return _lengths(self.robots, self.vertices, self.rv_seen)

    @functools.cached_property
    def tv(self) -> FloatArray:
        """Task-vertex lengths, shape (m, n), ``inf`` where blocked."""
        return _lengths(self.tasks, self.vertices, self.tv_seen)

    @functools.cached_property
    def rt(self) -> FloatArray:
        """Robot-task lengths of the direct segments, shape (m, m), ``inf`` where blocked."""
        return _lengths(self.robots, self.tasks, self.rt_rows(0, self.m))

    def rt_rows(self, r0: int, r1: int) -> npt.NDArray[np.bool_]:
        """Rows r0..r1 of the robot-task visibility, dense: shape (r1 - r0, m)."""
        return _dense_rows(self.rt_indptr, self.rt_indices, r0, r1, len(self.tasks))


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
    rv = point_vertex_visibility(r, v)
    tv = point_vertex_visibility(t, v)
    indptr, indices = visible_pairs(r, t, v)
    return VisibilityGraph(
        v, r, t, vv, rv, tv, indptr, indices, time.perf_counter() - start, digest=instance.digest
    )


_MATRICES = ("vv", "rv", "tv", "rt")
_BLOCK_BYTES = 1 << 24  # rows of the robot-task bits saved or loaded at a time


def _rt_bits(graph: VisibilityGraph) -> npt.NDArray[np.uint8]:
    m = graph.m
    rows = max(1, _BLOCK_BYTES // max(1, m))
    out = np.empty((m, (m + 7) // 8), dtype=np.uint8)
    for r0 in range(0, m, rows):
        r1 = min(m, r0 + rows)
        out[r0:r1] = np.packbits(graph.rt_rows(r0, r1), axis=1)
    return out


def _rt_from_bits(bits: npt.NDArray[np.uint8], m: int) -> tuple[np.ndarray, np.ndarray]:
    rows = max(1, _BLOCK_BYTES // max(1, m))
    counts = np.zeros(m + 1, dtype=np.int64)
    found = []
    for r0 in range(0, m, rows):
        seen = np.unpackbits(bits[r0 : r0 + rows], axis=1, count=m).astype(bool)
        counts[r0 + 1 : r0 + 1 + len(seen)] = seen.sum(axis=1)
        found.append(np.nonzero(seen)[1].astype(np.int32))
    return np.cumsum(counts), (np.concatenate(found) if found else np.zeros(0, np.int32))


def save_graph(graph: VisibilityGraph, path: str | os.PathLike | BinaryIO) -> None:
    """Save a visibility graph as its visibility bits (``.npz``); see :func:`load_graph`.

    Only which pairs see each other is stored (one bit a pair: 0.5 MB at m = 2000),
    with the digest of its instance; the lengths are the coordinates' distances,
    recomputed on loading.
    """
    np.savez(
        path,
        build_s=graph.build_s,
        digest=np.str_(graph.digest),
        vv=np.packbits(np.isfinite(graph.vv), axis=1),
        rv=np.packbits(graph.rv_seen, axis=1),
        tv=np.packbits(graph.tv_seen, axis=1),
        rt=_rt_bits(graph),
    )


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
        raise CacheError(
            f"not a saved visibility graph ({type(exc).__name__}: {exc})",
            field="graph",
            value=str(source),
            **where,
        ) from None
    if digest != instance.digest:
        raise CacheError(
            f"saved for another instance (digest {digest[:12]}..., this one's "
            f"is {instance.digest[:12]}...)",
            field="digest",
            value=digest,
            **where,
        )
    for k, (a, b) in points.items():
        if bits[k].dtype != np.uint8 or bits[k].shape != (len(a), (len(b) + 7) // 8):
            raise CacheError(
                f"shape {bits[k].shape} is not that of {len(a)} x {len(b)} visibility bits",
                field=k,
                value=bits[k].shape,
                **where,
            )
    seen = {
        k: np.unpackbits(bits[k], axis=1, count=len(v)).astype(bool) for k in ("vv", "rv", "tv")
    }
    return VisibilityGraph(
        v,
        r,
        t,
        _lengths(v, v, seen["vv"]),
        seen["rv"],
        seen["tv"],
        *_rt_from_bits(bits["rt"], len(t)),
        build_s=build_s,
        digest=instance.digest,
    )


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
            f"one's is {instance.digest[:12]}...)",
            field="graph",
            value=graph.digest,
        )
