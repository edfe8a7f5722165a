"""``bottleneck-linear``: the paper's BT — minimum maximum z*, then minimum sum.

Threshold search with Hopcroft–Karp finds z*; the LSAP is then solved on the
entries <= z* only.  That restricted graph is usually sparse (about 20 entries
a row on a geometric m = 2000 matrix), so a sparse LSAP solves it:

* backend ``lap``: the sparse Jonker–Volgenant ``lap.lapmod``.  It takes
  costs in [0, 1e6): the entries are shifted and scaled by a power of two
  into that range where that is exact, else scipy solves it (and
  ``info["fallback"]`` says why);
* backend ``scipy`` (and ``auto``, with or without ``lap``): the compiled
  sparse shortest-augmenting-path kernel of ``_sparse_lsap``, numba being a
  core dependency already.  Measured in the same run at m = 500, 1000, 2000
  (geometric, one thread) it took 0.73, 0.78 and 0.54 times lapmod's time end
  to end, so ``auto`` takes it whether ``lap`` is installed or not.  scipy
  itself has no usable sparse LSAP (its dense one works over all m**2
  entries, hardly faster with the rest forbidden;
  ``min_weight_full_bipartite_matching`` is 20x slower than that: see
  ``_sparse_lsap``), so its dense LSAP, the rest forbidden, is only the
  fallback where the kernel fails.

``info["restricted_lsap"]`` names what solved it.  The duals then prove the sum, any negative
cycle they meet cancelled first, exactly (``_duals``; ``info["repaired"]``).
The certificate is the König cover proving z* and the duals proving the sum.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from blabench.assignment import Certificate
from solvers.assignment._duals import lsap_duals
from solvers.assignment._exact import (
    LAP_BITS,
    LAP_LIMIT,
    checked,
    exact_lsap,
    in_range,
    may_cancel,
    safe_scaled,
    scipy_lsap,
)
from solvers.assignment._matching import bottleneck_threshold
from solvers.assignment._sparse_lsap import sparse_lsap
from solvers.assignment.base import AssignmentSolver
from solvers.assignment.bottleneck import bottleneck_certificate
from solvers.registry import register


def lap_sparse(cost: np.ndarray, graph) -> np.ndarray:
    """``lap.lapmod`` on the entries of a CSR graph, shifted to >= 0 and scaled below 2**19.

    Raises
    ------
    OutOfRange
        If the shift or the scaling would round an entry.
    """
    import lap

    indptr, cols = graph
    m = len(cost)
    values = cost[np.repeat(np.arange(m), np.diff(indptr)), cols]
    values = in_range(values, LAP_BITS - (4 * m).bit_length(), nonnegative=True)
    _, x, _ = lap.lapmod(m, values, indptr, cols)
    return np.asarray(x)


@register
class BottleneckLinear(AssignmentSolver):
    """Lexicographic (max, sum): z* by threshold search, then LSAP on entries <= z*."""

    name = "bottleneck-linear"
    objective = "max-then-sum"
    parameters = {"backend": ("auto", "scipy", "lap")}
    parameter_requirements = {("backend", "lap"): ("lap",)}
    summary = "the paper's BT: min max, then min sum (threshold + restricted LSAP)"

    def solve(self):
        self._z, _, self._below, graph = bottleneck_threshold(self.cost)
        backend = self.params["backend"]
        if backend == "auto":  # the kernel: faster than lapmod where both run
            backend = "scipy"
        info = {
            "bottleneck": self._z,
            "lsap_backend": backend,
            "restricted_entries": int(graph[1].size),
        }
        task_of, self._duals, self._scale = restricted_lsap(
            self.cost, self._z, graph, backend, info
        )
        return task_of, "optimal", info

    def certify(self, task_of):
        cover = bottleneck_certificate(self._z, self._below)
        return dataclasses.replace(
            sum_certificate(self, task_of),
            bottleneck=self._z,
            cover_rows=cover.cover_rows,
            cover_cols=cover.cover_cols,
        )


def sum_certificate(self, task_of) -> Certificate:
    """The duals proving the sum minimal over the entries <= z* (a solver's ``certify``)."""
    u, v = self._duals
    return Certificate(u=u, v=v, allowed_max=self._z, scale=self._scale)


def restricted_lsap(cost: np.ndarray, z: float, graph, backend: str, info: dict, solve=None):
    """The minimum-sum assignment of the entries <= z (CSR ``graph``), proved by its duals.

    Parameters
    ----------
    backend : str
        ``"lap"`` (``lap.lapmod``), ``"scipy"`` (the sparse kernel of
        ``_sparse_lsap``), or the name of ``solve``.
    solve : callable, optional
        ``scaled cost -> task_of``, another backend (a MIP, an LP); scipy takes
        over where it fails, and ``info`` says so (``_exact.checked``).

    Returns
    -------
    task_of, (u, v), scale
        The duals are in units of ``2**scale``.
    """
    indptr, cols = graph
    rows = np.repeat(np.arange(len(cost)), np.diff(indptr))
    values = cost[rows, cols]
    scaled, scale = safe_scaled(cost, values)
    if scale:
        info["scaled_by"] = f"2**-{scale}"
    name, solver = backend, None
    if solve is not None:
        limit = f"{backend} works to tolerances"
    elif backend == "lap":
        solve, limit, solver = (lambda c: lap_sparse(c, graph)), LAP_LIMIT, "lap.lapmod"
    else:
        name, limit, solver = (
            "the kernel",
            "the sparse LSAP kernel works in floats",
            "sparse shortest augmenting paths (numba)",
        )

        def solve(c):
            return sparse_lsap(indptr, cols, c[rows, cols])

    def restricted():
        return np.where(cost <= z, scaled, np.inf)

    exact = (lambda: exact_lsap(restricted())) if may_cancel(values, len(cost)) else None
    task_of, duals = checked(
        name,
        limit,
        lambda: solve(scaled),
        lambda t: lsap_duals(scaled, indptr, cols, t),
        lambda: scipy_lsap(restricted()),
        info,
        exact,
    )
    if solver and "fallback" not in info:
        info["restricted_lsap"] = solver
    return task_of, duals, scale
