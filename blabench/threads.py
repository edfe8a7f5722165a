"""Thread count of the compiled (numba) kernels for small work."""

from __future__ import annotations

import contextlib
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
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)
