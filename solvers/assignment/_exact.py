"""Keeping every LSAP backend exact over the whole float range.

Multiplying a matrix by a power of two changes no comparison between sums, and
it is exact while no entry falls below the normal range.  So each backend works
on a copy scaled into the range it handles: scipy and the duals on one whose
sums of 4m entries stay finite, ``lap`` below its fixed ``LARGE`` (1e6), the
integer backends on integers.  A backend whose range cannot hold the entries
exactly, or fails, gives way to scipy, and ``info["fallback"]`` says why.
Whatever answers, its duals then make it optimal in exact arithmetic
(``_duals``): rounding to integers can tie two sums and a MIP or LP solver
works to tolerances, so a cycle only exact sums see is cancelled there.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from blabench.errors import InvalidMatrixError, SolverError, plain


class OutOfRange(Exception):
    """A backend cannot take these entries exactly (its message says why)."""


def scale_exponent(values: np.ndarray, bits: int) -> int:
    """The k that puts the largest finite ``|values * 2**-k|`` in ``[2**(bits-1), 2**bits)``."""
    finite = np.abs(values[np.isfinite(values)])
    top = float(finite.max()) if finite.size else 0.0
    return int(np.frexp(top)[1]) - bits if top else 0


def scaled(values: np.ndarray, k: int) -> np.ndarray | None:
    """``values * 2**-k``, or None if an entry would lose bits below the normal range."""
    if k == 0:
        return values
    out = np.ldexp(values, -k)
    if k > 0 and not np.array_equal(np.ldexp(out, k), values):
        return None
    return out


def safe_bits(m: int) -> int:
    """Entries below ``2**safe_bits(m)`` in magnitude sum 4m at a time without overflow."""
    return 1021 - m.bit_length()


def safe_scaled(cost: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, int]:
    """The matrix divided by the power of two that keeps sums of its ``allowed`` values finite.

    Returns
    -------
    scaled : ndarray
        The same matrix when no scaling is needed (k = 0).
    k : int
        ``scaled = cost * 2**-k``.

    Raises
    ------
    InvalidMatrixError
        If the allowed entries hold both values near the largest float and
        subnormal values that the division would round.
    """
    k = max(0, scale_exponent(allowed, safe_bits(len(cost))))
    out = scaled(cost, k)
    if out is None:
        values = np.abs(allowed[np.isfinite(allowed) & (allowed != 0)])
        raise InvalidMatrixError(
            f"entries from {plain(values.max())} down to {plain(values.min())} span more than "
            "float sums can hold exactly (entries this close to the largest float cannot sit "
            "beside subnormal ones)",
            field="cost",
            value=float(values.min()),
        )
    return out, k


LAP_BITS = 19  # lap's LARGE is 1e6 > 2**19: forbidden entries and reduced costs stay below it
LAP_LIMIT = "lap is exact only for costs below its LARGE = 1e6"


def in_range(values: np.ndarray, bits: int, nonnegative: bool = False) -> np.ndarray:
    """The values scaled by a power of two below ``2**bits`` (shifted to >= 0 first if asked).

    Raises
    ------
    OutOfRange
        If the shift or the scaling would round an entry.
    """
    finite = values[np.isfinite(values)]
    lo = float(finite.min()) if finite.size else 0.0
    if nonnegative and lo < 0:
        s = values - lo  # exact only if the error term of this sum (TwoSum) is zero
        back = s - values
        if ((values - (s - back)) + (-lo - back)).any():
            raise OutOfRange("shifting these entries to non-negative ones rounds them")
        values = s
    out = scaled(values, scale_exponent(values, bits))
    if out is None:
        raise OutOfRange("these entries do not scale into that range exactly")
    return out


def integer_costs(values: np.ndarray, bits: int) -> tuple[np.ndarray, int, bool]:
    """The values as integers below ``2**bits``: ``rint(values * 2**-k)``.

    Returns
    -------
    ints : ndarray of int64 (0 where a value is not finite)
    k : int
    exact : bool
        Whether every finite value is exactly ``ints * 2**k``.
    """
    k = scale_exponent(values, bits)
    finite = np.isfinite(values)
    x = np.ldexp(np.where(finite, values, 0.0), -k)
    ints = np.rint(x)
    return ints.astype(np.int64), k, bool(np.array_equal(ints, x))


def scipy_lsap(cost: np.ndarray) -> np.ndarray:
    """The minimum-sum assignment by scipy (inf = forbidden): the task of each row."""
    rows, cols = linear_sum_assignment(cost)
    return cols[np.argsort(rows)]


def checked(
    name: str,
    limit: str,
    solve: Callable[[], np.ndarray],
    duals: Callable[[np.ndarray], tuple],
    fallback: Callable[[], np.ndarray],
    info: dict,
    exact: Callable[[], tuple] | None = None,
) -> tuple[np.ndarray, tuple]:
    """A backend's answer, made optimal and proved by its duals, or scipy's and a note why.

    Parameters
    ----------
    name, limit : str
        The backend and what limits it (for the note).
    solve : callable
        The backend; it raises :class:`OutOfRange` if it cannot take the entries,
        :class:`SolverError` if it fails.
    duals : callable
        ``task_of -> (task_of, (u, v), notes)`` (``_duals``): the optimum reached
        from ``task_of``, proved in exact arithmetic, raising :class:`SolverError`
        if ``task_of`` is not an assignment of allowed entries.
    fallback : callable
        scipy on the same problem.
    info : dict
        Gets ``"fallback"`` when the answer is not the backend's,
        ``"cycles_cancelled"`` when the backend's answer was not optimal, and
        ``"repaired"`` when only exact arithmetic showed it.
    exact : callable, optional
        :func:`exact_lsap` on the same problem, which then answers instead
        (for entries whose float sums can cancel: :func:`may_cancel`).

    Returns
    -------
    task_of, (u, v)
    """
    if exact is not None:
        info["fallback"] = (
            "exact integer arithmetic: float sums of these entries (both "
            "signs, beyond 2**53 in range) can cancel"
        )
        return exact()
    try:
        task_of, uv, notes = duals(solve())
    except OutOfRange as exc:
        note = f"{limit}, and {exc}"
    except SolverError as exc:
        note = f"{limit}; {name} failed here ({exc})"
    else:
        info.update(notes)
        return task_of, uv
    info["fallback"] = f"scipy: {note}"
    task_of, uv, notes = duals(fallback())
    info.update(notes)
    return task_of, uv


def may_cancel(values: np.ndarray, m: int) -> bool:
    """Whether float sums of these entries can cancel and hide a better assignment.

    Without negative entries every potential is bounded by the sums compared,
    so rounding stays a few ulps of them; entries that are integers in units
    small enough that all sums of 4m of them are exact floats never round.
    Otherwise huge entries of both signs can cancel below their rounding.
    """
    finite = values[np.isfinite(values)]
    return bool((finite < 0).any()) and not integer_costs(finite, 53 - (4 * m).bit_length())[2]


def exact_lsap(cost: np.ndarray) -> tuple[np.ndarray, tuple]:
    """The minimum-sum assignment (inf = forbidden) in exact integer arithmetic, with its duals.

    The Hungarian method (successive shortest paths, O(m**3) in Python) on
    the entries as Python integers (units of 2**-1074, so every float is one);
    it needs a perfect matching of finite entries.  Its duals are exact,
    rounded to floats at the end.
    """
    m = len(cost)
    one = 1 << 1074
    c = [
        [None if not np.isfinite(x) else x.as_integer_ratio() for x in row] for row in cost.tolist()
    ]
    c = [[None if x is None else x[0] * (one // x[1]) for x in row] for row in c]
    u, v = [0] * (m + 1), [0] * (m + 1)  # index 0: the row being added / the virtual column
    row_of, way = [0] * (m + 1), [0] * (m + 1)
    for i in range(1, m + 1):
        row_of[0], j0 = i, 0
        low, used = [None] * (m + 1), [False] * (m + 1)
        while row_of[j0]:
            used[j0] = True
            i0, step, j1 = row_of[j0], None, 0
            for j in range(1, m + 1):
                if used[j]:
                    continue
                x = c[i0 - 1][j - 1]
                if x is not None and (low[j] is None or x - u[i0] - v[j] < low[j]):
                    low[j], way[j] = x - u[i0] - v[j], j0
                if low[j] is not None and (step is None or low[j] < step):
                    step, j1 = low[j], j
            for j in range(m + 1):
                if used[j]:
                    u[row_of[j]] += step
                    v[j] -= step
                elif low[j] is not None:
                    low[j] -= step
            j0 = j1
        while j0:  # flip the augmenting path
            j1 = way[j0]
            row_of[j0] = row_of[j1]
            j0 = j1
    task_of = np.empty(m, dtype=np.intp)
    for j in range(1, m + 1):
        task_of[row_of[j] - 1] = j - 1
    return task_of, (np.array([x / one for x in u[1:]]), np.array([x / one for x in v[1:]]))
