"""Assignments: which task-point each robot takes, with what proves it optimal."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from blabench.errors import InvalidMatrixError, plain

__all__ = ["Certificate", "Assignment", "all_finite", "as_cost_matrix", "rounded_sum"]

FloatArray = npt.NDArray[np.float64]
_LARGEST = plain(np.finfo(float).max)  # 1.7976931348623157e+308


def rounded_sum(values: Any) -> float:
    """The exact sum rounded once to a float (``math.fsum``), ``±inf`` past the float range."""
    values = [float(x) for x in np.ravel(values)]
    try:
        return math.fsum(values)
    except OverflowError:  # a partial sum overflowed: sum quarters (exact), then scale back
        return math.fsum(math.ldexp(x, -2) for x in values) * 4.0


def _first(bad: np.ndarray) -> tuple[int, ...]:
    return tuple(int(x) for x in np.argwhere(bad)[0])


def _real_entries(a: np.ndarray, field: str) -> np.ndarray:
    """The float64 values of an object matrix whose entries are all real numbers."""
    out = np.empty(a.shape)
    for idx, x in np.ndenumerate(a):
        if isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real):
            raise InvalidMatrixError(
                f"must be a numeric matrix, got dtype object with {type(x).__name__} {plain(x)}",
                field=field,
                index=idx,
                value=x,
            )
        try:
            out[idx] = float(x)
        except OverflowError:
            raise InvalidMatrixError(
                f"{plain(x)} is beyond the float range (largest {_LARGEST})",
                field=field,
                index=idx,
                value=x,
            ) from None
    return out


@numba.njit(cache=True, nogil=True)
def _nonfinite_at(a):  # pragma: no cover - compiled
    """The first flat (row-major) positions of a NaN, a -inf and a +inf, each -1 if none.

    One pass and no temporary (``np.isnan(a).any()`` would hold m**2 booleans).
    """
    nan = neg = pos = -1
    m, n = a.shape
    for i in range(m):
        for j in range(n):
            x = a[i, j]
            if not np.isfinite(x):
                k = i * n + j
                if x != x:
                    if nan < 0:
                        nan = k
                elif x < 0:
                    if neg < 0:
                        neg = k
                elif pos < 0:
                    pos = k
        if nan >= 0 and neg >= 0 and pos >= 0:
            break
    return nan, neg, pos


def all_finite(a: FloatArray) -> bool:
    """Whether a float64 matrix from :func:`as_cost_matrix` holds no ``inf`` (one pass, no copy)."""
    return a.size == 0 or max(_nonfinite_at(a)) < 0


def _converted(raw: np.ndarray, field: str) -> FloatArray:
    """The float64 values of an integer or float matrix, refused where they are not exact."""
    with np.errstate(over="ignore"):
        a = raw.astype(float)
    beyond = np.isinf(a) & np.isfinite(raw)  # e.g. a long double above 1.8e308
    if raw.dtype.kind in "iu":  # an integer the float rounds would change the answer
        inexact = a.astype(raw.dtype, casting="unsafe") != raw
        inexact |= np.abs(a) > 2.0**63  # (the cast back is undefined past int64)
        if inexact.any():
            idx = _first(inexact)
            raise InvalidMatrixError(
                f"{plain(raw[idx])} has no exact float (integers are exact up to 2**53)",
                field=field,
                index=idx,
                value=int(raw[idx]),
            )
    if beyond.any():
        idx = _first(beyond)
        raise InvalidMatrixError(
            f"{plain(raw[idx])} is beyond the float range (largest {_LARGEST})",
            field=field,
            index=idx,
            value=raw[idx],
        )
    return a


def as_cost_matrix(cost: Any, field: str = "cost") -> FloatArray:
    """Check and convert a cost matrix: square, real, no NaN, no -inf (``inf`` = forbidden).

    Integer and float matrices are accepted, and object matrices of real numbers
    within the float range; booleans, complex numbers, dates, durations and
    strings are not costs.

    Returns
    -------
    ndarray, shape (m, m), float64
        Read-only, C-contiguous: a view of ``cost`` itself when it is one already
        (a float64 PCM of m = 40000 is 12.8 GB, not to be held twice), else a copy.

    Raises
    ------
    InvalidMatrixError
        Naming the shape, the dtype, or the index and value of the first bad entry.
    """
    try:
        raw = np.asarray(cost)
    except (TypeError, ValueError) as exc:
        raise InvalidMatrixError(
            f"must be a numeric matrix ({exc})", field=field, value=type(cost).__name__
        ) from None
    if raw.ndim != 2 or raw.shape[0] != raw.shape[1]:
        raise InvalidMatrixError(
            f"must be square, got shape {raw.shape}", field=field, value=raw.shape
        )
    if raw.dtype == np.float64:
        a = np.ascontiguousarray(raw).view()  # a view: read-only below, the caller's not
    elif raw.dtype.kind == "O":
        a = _real_entries(raw, field)
    elif raw.dtype.kind in "iuf":
        a = _converted(raw, field)
    else:
        what = {"b": "booleans", "c": "complex numbers", "M": "dates", "m": "durations"}
        raise InvalidMatrixError(
            f"must be a numeric matrix of real costs, got dtype "
            f"{raw.dtype} ({what.get(raw.dtype.kind, 'not numbers')})",
            field=field,
            value=str(raw.dtype),
        )
    if a.size:
        nan, neg, _ = _nonfinite_at(a)
        for at, what in ((nan, "NaN"), (neg, "-inf")):
            if at >= 0:
                idx = tuple(int(x) for x in np.unravel_index(at, a.shape))
                raise InvalidMatrixError(
                    f"entries must not be {what}, got {plain(a[idx])}",
                    field=field,
                    index=idx,
                    value=float(a[idx]),
                )
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Certificate:
    """What proves an assignment optimal; check it with :func:`blabench.validate.check_certificate`.

    Attributes
    ----------
    bottleneck : float or None
        z*, the smallest possible maximum, when the method proves one.
    cover_rows, cover_cols : ndarray of bool, shape (m,), or None
        A vertex cover of fewer than m rows and columns that covers every entry
        below z* (König): so no assignment avoids entries >= z*.
    u, v : ndarray, shape (m,), or None
        LSAP dual potentials: ``u[i] + v[j] <= cost[i, j]`` on every allowed
        entry, with equality on the chosen ones, proving the sum minimal.
    allowed_max : float or None
        The duals speak of entries ``<= allowed_max`` (z* for bottleneck-linear);
        None means every finite entry.
    scale : int
        The duals are in units of ``2**scale``: they speak of ``cost * 2**-scale``
        (a power of two, so exact), which keeps their sums finite for entries
        near the largest float.
    """

    bottleneck: float | None = None
    cover_rows: npt.NDArray[np.bool_] | None = None
    cover_cols: npt.NDArray[np.bool_] | None = None
    u: FloatArray | None = None
    v: FloatArray | None = None
    allowed_max: float | None = None
    scale: int = 0


@dataclass(frozen=True, eq=False)
class Assignment:
    """One task-point per robot.

    Attributes
    ----------
    task_of : ndarray of intp, shape (m,)
        ``task_of[i]`` is the task-point of robot i.
    costs : ndarray, shape (m,)
        ``cost[i, task_of[i]]``, recomputed from the matrix.
    method : str
    status : str
        ``"optimal"``, or ``"feasible"`` when a solver stopped at its time limit.
    certificate : Certificate or None
    seconds : float
        Time of the solve itself.
    prepare_s, certificate_s : float
        Time of the checks and set-up before it, and of building the certificate.
    info : dict
        Method-specific figures (e.g. the scaling of an integer backend).
    """

    task_of: npt.NDArray[np.intp]
    costs: FloatArray
    method: str
    status: str = "optimal"
    certificate: Certificate | None = None
    seconds: float = 0.0
    prepare_s: float = 0.0
    certificate_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_task_of(cls, cost: FloatArray, task_of: npt.ArrayLike, **kwargs: Any) -> Assignment:
        """Build from the task of each robot, taking the costs from the matrix."""
        t = np.asarray(task_of, dtype=np.intp).copy()
        c = np.asarray(cost, dtype=float)[np.arange(len(t)), t] if len(t) else np.zeros(0)
        t.setflags(write=False)
        c.setflags(write=False)
        return cls(task_of=t, costs=c, **kwargs)

    @property
    def m(self) -> int:
        """Number of robots."""
        return len(self.task_of)

    @property
    def max_cost(self) -> float:
        """The longest path: the time the formation takes (0.0 for no robot, m = 0)."""
        return float(self.costs.max()) if self.m else 0.0

    @property
    def sum_cost(self) -> float:
        """The total path length (the exact sum, rounded once; 0.0 for m = 0)."""
        return rounded_sum(self.costs)

    @property
    def sorted_costs(self) -> FloatArray:
        """The chosen costs in descending order (what the elimination method minimises)."""
        return np.sort(self.costs)[::-1]

    @property
    def robot_of(self) -> npt.NDArray[np.intp]:
        """The inverse permutation: ``robot_of[j]`` is the robot on task-point j."""
        inv = np.empty(self.m, dtype=np.intp)
        inv[self.task_of] = np.arange(self.m)
        return inv
