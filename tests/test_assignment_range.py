"""Every assignment method exact over the float range, against brute force in exact arithmetic.

Matrices of m = 1..6 with entries from 1e-300 to 1e300 (log-uniform, mixed in
one matrix or at one scale), near the largest float, both signs, ties and inf;
each answer is compared with the optimum over all permutations: the maximum
and the descending cost vector exactly, sums as Python integers (exact),
rounded once like ``math.fsum``.  The ordinary run checks a few hundred
matrices per method (fewer for the MIP and LP); ``BLABENCH_FULL_RANGE=1``
checks 5,000 per method (``python tests/test_assignment_range.py`` prints the
counts).
"""

import itertools
import math
import os
import sys
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import solvers
from blabench.errors import BlabenchError, InfeasibleError, InvalidMatrixError
from blabench.validate import check_certificate

METHODS = ["linear", "linear[backend=lap]", "linear[backend=ortools]", "bottleneck",
           "bottleneck-linear", "bottleneck-linear[backend=scipy]",
           "bottleneck-linear[backend=lap]", "bottleneck-linear-mip",
           "bottleneck-linear-mip[backend=scip]", "bottleneck-linear-lp", "elimination"]
SLOW = {"bottleneck-linear-mip", "bottleneck-linear-mip[backend=scip]", "bottleneck-linear-lp"}
OBJECTIVE = {"linear": "sum", "bottleneck": "max", "elimination": "lex"}
BIG = np.finfo(float).max
_UNIT = 1 << 1074  # every finite float is an integer number of 2**-1074


def _exact(x):
    n, d = float(x).as_integer_ratio()
    return n * (_UNIT // d)


def _rounded(total):
    """An exact sum of units, rounded once to a float (as math.fsum, inf past the range)."""
    try:
        return float(Fraction(total, _UNIT))
    except OverflowError:
        return math.inf if total > 0 else -math.inf


def score(costs):
    """(max, rounded exact sum, descending vector) of the chosen costs."""
    costs = [float(c) for c in costs]
    return max(costs, default=0.0), _rounded(sum(map(_exact, costs))), sorted(costs, reverse=True)


def brute_force(cost):
    """The optimum of each objective over every permutation, or None if none is finite."""
    m = len(cost)
    scores = [score(cost[np.arange(m), p]) for p in itertools.permutations(range(m))
              if np.isfinite(cost[np.arange(m), p]).all()]
    if not scores:
        return None
    z = min(s[0] for s in scores)
    return {"sum": min(s[1] for s in scores), "max": z,
            "max-sum": (z, min(s[1] for s in scores if s[0] == z)),
            "lex": min(s[2] for s in scores)}


def range_matrices(count, seed=20260516):
    """Matrices over the float range: mixed and single scales, the top, signs, ties, inf."""
    rng = np.random.default_rng(seed)
    pool = np.array([1e-300, 3e-300, 1e300, 2e300, BIG, BIG / 2, 0.0, 1.0, -1e300, -3e-300])
    for k in range(count):
        m = int(rng.integers(1, 7))
        kind = k % 6
        if kind == 0:  # magnitudes log-uniform over 600 decades in one matrix
            c = 10.0 ** rng.uniform(-300, 300, (m, m))
        elif kind == 1:  # one scale
            c = rng.uniform(1, 10, (m, m)) * 10.0 ** rng.integers(-300, 301)
        elif kind == 2:  # ties among extreme values, both signs
            c = rng.choice(pool[:rng.integers(2, len(pool) + 1)], (m, m))
        elif kind == 3:  # small integers at one scale: many ties
            c = rng.integers(0, 4, (m, m)) * 10.0 ** rng.integers(-300, 301)
        elif kind == 4:  # near the largest float
            c = BIG * rng.uniform(0.5, 1, (m, m))
        else:  # mixed magnitudes, both signs
            c = 10.0 ** rng.uniform(-300, 300, (m, m)) * rng.choice([-1.0, 1.0], (m, m))
        c[rng.random((m, m)) < rng.choice([0.0, 0.2, 0.4])] = np.inf
        yield c


def objective(method):
    return OBJECTIVE.get(solvers.parse_method(method)[0], "max-sum")


def wrong_answers(method, matrices):
    """(wrong, checked) over the matrices: an answer off the optimum, or a raised error."""
    wrong = checked = 0
    for cost in matrices:
        truth = brute_force(cost)
        checked += 1
        if truth is None:
            try:
                solvers.assign(cost, method)
                wrong += 1
            except InfeasibleError:
                pass
            continue
        a = solvers.assign(cost, method)
        mx, total, vec = score(a.costs)
        got = {"sum": total, "max": mx, "max-sum": (mx, total), "lex": vec}[objective(method)]
        if got != truth[objective(method)]:
            wrong += 1
    return wrong, checked


def _runnable(method):
    try:
        solvers.get("assignment", method)
    except BlabenchError as exc:
        pytest.skip(str(exc))


@pytest.mark.parametrize("method", METHODS)
def test_range_against_brute_force(method):
    _runnable(method)
    count = 60 if method in SLOW else 300
    assert wrong_answers(method, range_matrices(count)) == (0, count)


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("BLABENCH_FULL_RANGE"), reason="BLABENCH_FULL_RANGE=1")
@pytest.mark.parametrize("method", METHODS)
def test_range_full(method):
    _runnable(method)
    assert wrong_answers(method, range_matrices(5000, seed=1)) == (0, 5000)


# 0, or magnitudes from 1e-300 to the largest float (the smallest normal floats beside
# the largest are refused: test_extremes_beyond_exact_sums_are_refused).
finite_floats = st.floats(allow_nan=False, allow_infinity=False, min_value=-BIG,
                          max_value=BIG).filter(lambda x: x == 0 or abs(x) >= 1e-300)


@given(arrays(float, st.tuples(st.integers(1, 5)).map(lambda t: (t[0], t[0])),
              elements=finite_floats | st.just(np.inf)))
@pytest.mark.parametrize("method", ["linear", "bottleneck-linear", "elimination"])
def test_range_property(method, cost):
    truth = brute_force(cost)
    if truth is None:
        with pytest.raises(InfeasibleError):
            solvers.assign(cost, method)
        return
    a = solvers.assign(cost, method)
    mx, total, vec = score(a.costs)
    assert {"sum": total, "max": mx, "max-sum": (mx, total), "lex": vec}[objective(method)] \
        == truth[objective(method)]
    if a.certificate is not None:
        assert check_certificate(cost, a)


# ------------------------------------------------------------------ the reported cases


CASES = [
    [[1e6, 2e6], [3e6, 1e6]],  # lap.lapmod's limit (the default method failed)
    [[2e6, 1.0], [1.0, 2e6]],  # lap.lapjv answered wrongly
    [[3e-300, 1e-300], [1e-300, 3e-300]],  # OR-Tools' scale overflowed
    [[1e308, 1.7e308], [1.7976931348623157e308, 1e308]],  # sums overflow
    [[1e-300, 1e300], [-1e300, -3e-300]],  # float sums cancel
]


@pytest.mark.parametrize("cost", CASES)
@pytest.mark.parametrize("method", METHODS)
def test_reported_cases(method, cost):
    _runnable(method)
    cost = np.array(cost)
    assert wrong_answers(method, [cost]) == (0, 1)
    a = solvers.assign(cost, method)
    if a.certificate is not None:
        assert check_certificate(cost, a)


def test_fallback_is_said():
    a = solvers.assign([[1e-300, 1e300], [1e300, 1.0]], "linear[backend=lap]")
    assert "1e6" in a.info["fallback"]
    b = solvers.assign(np.array(CASES[4]), "linear")
    assert "exact integer" in b.info["fallback"]


def test_extremes_beyond_exact_sums_are_refused():
    cost = np.array([[BIG, 5e-324], [5e-324, BIG]])
    with pytest.raises(InvalidMatrixError, match="span more than float sums"):
        solvers.assign(cost, "linear")


if __name__ == "__main__":  # the full count, method by method
    for name in sys.argv[1:] or METHODS:
        print(name, "wrong, checked:", wrong_answers(name, range_matrices(5000, seed=1)),
              flush=True)
