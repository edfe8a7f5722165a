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

import blabench
import solvers
from blabench.errors import BlabenchError, InfeasibleError, InvalidMatrixError
from blabench.validate import check_certificate
from solvers.assignment._exact import exact_lsap

METHODS = [
    "linear",
    "linear[backend=lap]",
    "linear[backend=ortools]",
    "bottleneck",
    "bottleneck-linear",
    "bottleneck-linear[backend=scipy]",
    "bottleneck-linear[backend=lap]",
    "bottleneck-linear-mip",
    "bottleneck-linear-mip[backend=scip]",
    "bottleneck-linear-lp",
    "elimination",
]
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
    scores = [
        score(cost[np.arange(m), p])
        for p in itertools.permutations(range(m))
        if np.isfinite(cost[np.arange(m), p]).all()
    ]
    if not scores:
        return None
    z = min(s[0] for s in scores)
    return {
        "sum": min(s[1] for s in scores),
        "max": z,
        "max-sum": (z, min(s[1] for s in scores if s[0] == z)),
        "lex": min(s[2] for s in scores),
    }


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
            c = rng.choice(pool[: rng.integers(2, len(pool) + 1)], (m, m))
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
finite_floats = st.floats(
    allow_nan=False, allow_infinity=False, min_value=-BIG, max_value=BIG
).filter(lambda x: x == 0 or abs(x) >= 1e-300)


@given(
    arrays(
        float,
        st.tuples(st.integers(1, 5)).map(lambda t: (t[0], t[0])),
        elements=finite_floats | st.just(np.inf),
    )
)
@pytest.mark.parametrize("method", ["linear", "bottleneck-linear", "elimination"])
def test_range_property(method, cost):
    truth = brute_force(cost)
    if truth is None:
        with pytest.raises(InfeasibleError):
            solvers.assign(cost, method)
        return
    a = solvers.assign(cost, method)
    mx, total, vec = score(a.costs)
    assert {"sum": total, "max": mx, "max-sum": (mx, total), "lex": vec}[
        objective(method)
    ] == truth[objective(method)]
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
# Two assignments 1-2 ulps of the sum apart: float duals prove either (seed 1 of the full run).
ULP_TIES = {
    "linear[backend=ortools]": [  # integers rounded (1e187 is no multiple of 2**586)
        [
            [1e187, np.inf, 2e187, np.inf, 1e187],
            [3e187, np.inf, 0.0, 0.0, 1e187],
            [np.inf, 3e187, np.inf, 1e187, np.inf],
            [np.inf, 2e187, 3e187, 0.0, np.inf],
            [np.inf, 1e187, 3e187, np.inf, 1e187],
        ],
        [
            [3.0000000000000004e91, 2e91, 1e91, 2e91, np.inf],
            [3.0000000000000004e91, 2e91, 1e91, 2e91, np.inf],
            [0.0, 2e91, 3.0000000000000004e91, 0.0, 1e91],
            [2e91, 3.0000000000000004e91, 3.0000000000000004e91, 3.0000000000000004e91, np.inf],
            [0.0, 3.0000000000000004e91, 0.0, np.inf, 2e91],
        ],
    ],
    "bottleneck-linear-lp": [  # HiGHS' tolerance
        [
            [
                3.867773988052822e176,
                5.31290160736574e-214,
                1.0684584993662659e24,
                2.1029424288759537e-228,
                2.682088939021595e146,
                1.1442180803854007e-105,
            ],
            [
                4.172623896432344e-86,
                2.001871526242387e-238,
                5.219572485144856e170,
                1.0680533254923453e215,
                2.309258844848544e194,
                3.6834888944300976e220,
            ],
            [
                7.419751786045687e103,
                3.0833636293224066e-175,
                6.135431377157739e-292,
                1.8022574686196318e211,
                1.3858267955327803e110,
                4.675291039417191e-102,
            ],
            [
                4.644847667465555e276,
                5.327354300976227e-168,
                6.6493646971458065e-133,
                1.0405188890676132e-101,
                1.3143861466269415e-61,
                2.2510428031862933e142,
            ],
            [
                1.0666855818321084e-137,
                6.625143308246867e-138,
                3.705142396421034e161,
                4.611329325855908e-179,
                1.251116847820212e-153,
                2.745850014003186e275,
            ],
            [
                6.080012922639947e253,
                1.324364353184209e-274,
                3.143910634999481e-266,
                3.5234859854436535e22,
                4.165941944321946e252,
                2.000954471536781e296,
            ],
        ],
    ],
}
CASES += [case for cases in ULP_TIES.values() for case in cases]


@pytest.mark.parametrize("cost", CASES)
@pytest.mark.parametrize("method", METHODS)
def test_reported_cases(method, cost):
    _runnable(method)
    cost = np.array(cost)
    assert wrong_answers(method, [cost]) == (0, 1)
    a = solvers.assign(cost, method)
    if a.certificate is not None:
        assert check_certificate(cost, a)


@pytest.mark.parametrize(
    ("method", "cost"), [(method, c) for method, cases in ULP_TIES.items() for c in cases]
)
def test_ulp_ties_are_repaired_exactly(method, cost):
    _runnable(method)
    cost = np.array(cost)
    a = solvers.assign(cost, method)
    assert wrong_answers(method, [cost]) == (0, 1)
    assert a.info["repaired"].startswith("exact: ") and check_certificate(cost, a)


def _exact_sum(cost, task_of):
    return sum(_exact(x) for x in cost[np.arange(len(cost)), task_of])


@pytest.mark.parametrize("seed", [3, 11])
def test_geometric_pcms_are_exactly_optimal(seed):
    # Paths around an object share their ends: many sums tie but for rounding, and
    # float duals prove an assignment an ulp worse (about 1 in 3 of these, before).
    inst = blabench.generate("comb", robots=36, seed=seed, layout="side")
    cost = solvers.path_costs(inst, "two-direction").lengths
    best = _exact_sum(cost, exact_lsap(cost)[0])
    for method in ("linear", "linear[backend=lap]", "linear[backend=ortools]"):
        _runnable(method)
        assert _exact_sum(cost, solvers.assign(cost, method).task_of) == best, method
    z = solvers.assign(cost, "bottleneck").max_cost
    best = _exact_sum(cost, exact_lsap(np.where(cost <= z, cost, np.inf))[0])
    for method in ("bottleneck-linear", "bottleneck-linear[backend=scipy]", "bottleneck-linear-lp"):
        _runnable(method)
        assert _exact_sum(cost, solvers.assign(cost, method).task_of) == best, method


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
        print(
            name, "wrong, checked:", wrong_answers(name, range_matrices(5000, seed=1)), flush=True
        )
