"""Thread counts of the compiled kernels: one for small work, or as a run asks."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

import numba

PARALLEL_WORK = 10_000
"""Below this much work (inner iterations, roughly), kernels run on the calling thread."""


@contextlib.contextmanager
def threads_for(work: float) -> Iterator[None]:
    """Run the numba kernels inside on one thread when ``work`` is small.

    Waking a second thread costs more than small work saves, and on a busy
    machine a parallel region can wait ~20 ms for a descheduled thread (measured
    here: a 23-robot two-direction search took 15 ms on two threads, 0.02 ms on one).
    """
    if work >= PARALLEL_WORK:
        yield
        return
    with _numba_threads(1):
        yield


@contextlib.contextmanager
def limited_threads(threads: int | str = "all") -> Iterator[None]:
    """Run numba's and BLAS's kernels inside on ``threads`` threads (``"all"``: as they are).

    A method timed on one thread against a single-threaded rival (scipy's
    Dijkstra, networkx) compares the methods, not how many cores each can use.
    """
    if threads == "all":
        yield
        return
    with _numba_threads(int(threads)), _blas().limit(limits=int(threads)):
        yield


@contextlib.contextmanager
def _numba_threads(threads: int) -> Iterator[None]:
    """Run numba's kernels inside on ``threads`` threads, restoring the count after."""
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        yield
    finally:
        numba.set_num_threads(before)


@functools.cache
def _blas():
    """The BLAS libraries loaded (found once: a fresh search takes ~2 ms, a limit 30 us)."""
    import scipy.linalg  # noqa: F401 - loads scipy's BLAS, if it has its own
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()
