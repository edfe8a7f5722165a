"""Assignment solvers against brute force, the fixtures, and each other."""

import itertools

import numpy as np
import pytest

import blabench
import blabench.generator
import solvers
from blabench.errors import InfeasibleError, InvalidMatrixError
from blabench.validate import (
    assignment_cost,
    certificate_problems,
    check_certificate,
    is_valid_assignment,
)

METHODS = [
    "linear",
    "linear[backend=lap]",
    "linear[backend=ortools]",
    "bottleneck",
    "bottleneck-linear",
    "bottleneck-linear[backend=scipy]",
    "bottleneck-linear-mip",
    "bottleneck-linear-mip[backend=scip]",
    "bottleneck-linear-lp",
    "elimination",
]
OBJECTIVE = {
    "linear": "sum",
    "bottleneck": "max",
    "bottleneck-linear": "max-sum",
    "bottleneck-linear-mip": "max-sum",
    "bottleneck-linear-lp": "max-sum",
    "elimination": "lex",
}
CERTIFIED = {"linear", "bottleneck", "bottleneck-linear"}
MODEL_BASED = {"bottleneck-linear-mip", "bottleneck-linear-lp"}  # a solver's model per call


def objective(method):
    return OBJECTIVE[solvers.parse_method(method)[0]]


def runnable(method):
    try:
        solvers.get("assignment", method)
    except blabench.errors.SolverUnavailableError as exc:
        pytest.skip(str(exc))


def brute_force(cost):
    """Every objective's optimum over all permutations, or None if none is finite."""
    m = len(cost)
    perms = np.array(list(itertools.permutations(range(m))), dtype=np.intp).reshape(-1, m)
    c = cost[np.arange(m), perms]
    c = c[np.isfinite(c).all(axis=1)]
    if len(c) == 0:
        return None
    sums, maxes = c.sum(axis=1), c.max(axis=1)
    lex = np.sort(c, axis=1)[:, ::-1]
    best_lex = lex[np.lexsort(lex.T[::-1])[0]]
    z = maxes.min()
    return {"sum": sums.min(), "max": z, "max-sum": (z, sums[maxes == z].min()), "lex": best_lex}


def random_matrices(count=2000, seed=20261214):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        m = int(rng.integers(1, 8))
        kind = rng.integers(0, 4)
        if kind == 0:
            c = rng.integers(0, 3, (m, m)).astype(float)  # heavy ties
        elif kind == 1:
            c = rng.integers(0, 10, (m, m)).astype(float)
        elif kind == 2:
            c = np.round(rng.uniform(0, 5, (m, m)), 1)
        else:
            c = rng.uniform(-3, 3, (m, m))  # negative costs are allowed
        c[rng.random((m, m)) < rng.choice([0.0, 0.2, 0.5])] = np.inf
        yield c


def assert_optimal(method, cost, a, truth):
    assert is_valid_assignment(cost, a.task_of)
    mx, total, vec = assignment_cost(cost, a.task_of)
    assert (mx, total) == (a.max_cost, a.sum_cost)
    np.testing.assert_array_equal(vec, a.sorted_costs)
    kind = objective(method)
    tol = 1e-6 * max(1.0, np.abs(cost[np.isfinite(cost)]).max())
    if kind == "sum":
        assert total == pytest.approx(truth["sum"], abs=tol)
    elif kind == "max":
        assert mx == truth["max"]
    elif kind == "max-sum":
        assert mx == truth["max-sum"][0]
        assert total == pytest.approx(truth["max-sum"][1], abs=tol)
    else:
        np.testing.assert_array_equal(vec, truth["lex"])


@pytest.fixture(scope="module")
def brute_force_truths():
    """The random matrices' brute-force optima, found once for every method."""
    return [brute_force(cost) for cost in random_matrices()]


@pytest.mark.parametrize("method", METHODS)
def test_brute_force(method, brute_force_truths):
    runnable(method)
    feasible = infeasible = 0
    # The LP and the MIPs take ~10 ms a matrix, the others ~1 ms: they get every other
    # matrix (1000, of every kind); test_fixtures and test_methods_agree_on_geometric_pcms
    # check them too.  (The matrices are made afresh for each method: one that wrote on
    # its input would not pass it on to the next.)
    step = 2 if solvers.parse_method(method)[0] in MODEL_BASED else 1
    cases = list(zip(random_matrices(), brute_force_truths, strict=True))[::step]
    for cost, truth in cases:
        if truth is None:
            infeasible += 1
            with pytest.raises(InfeasibleError, match="forbidden"):
                solvers.assign(cost, method)
            continue
        feasible += 1
        a = solvers.assign(cost, method)
        assert_optimal(method, cost, a, truth)
        if solvers.parse_method(method)[0] in CERTIFIED and method != "linear[backend=ortools]":
            assert not certificate_problems(cost, a), (cost, certificate_problems(cost, a))
    assert feasible > 0.75 * len(cases) and infeasible > 0.01 * len(cases)


FIXTURES = [  # matrix, LSAP sum, z*, bottleneck-linear sum, LexBAP sorted costs
    ([[8, 2, 3, 3], [2, 7, 5, 8], [0, 9, 8, 4], [2, 5, 6, 3]], 10, 5, 10, [5, 3, 2, 0]),
    ([[10, 100, 100], [100, 9, 5], [100, 6, 1]], 20, 10, 20, [10, 6, 5]),
    ([[1, 5], [6, 9]], 10, 6, 11, [6, 5]),
]


@pytest.mark.parametrize(("cost", "lsap", "z", "bl", "lex"), FIXTURES)
def test_fixtures(cost, lsap, z, bl, lex):
    assert solvers.assign(cost, "linear").sum_cost == lsap
    assert solvers.assign(cost, "bottleneck").max_cost == z
    for method in ("bottleneck-linear", "bottleneck-linear-mip", "bottleneck-linear-lp"):
        a = solvers.assign(cost, method)
        assert (a.max_cost, a.sum_cost) == (z, bl), method
    np.testing.assert_array_equal(solvers.assign(cost, "elimination").sorted_costs, lex)


def read_orlib(path):
    numbers = path.read_text().split()
    n = int(numbers[0])
    return np.array(numbers[1 : 1 + n * n], dtype=float).reshape(n, n)


@pytest.fixture(scope="module")
def assign100(shared_data):
    return read_orlib(shared_data / "orlib-assign100.txt")


def test_orlib_assign100(assign100):
    lin = solvers.assign(assign100, "linear")
    assert lin.sum_cost == 305 and check_certificate(assign100, lin)
    bl = solvers.assign(assign100, "bottleneck-linear")
    assert (bl.max_cost, bl.sum_cost) == (5, 307) and check_certificate(assign100, bl)
    assert solvers.assign(assign100, "bottleneck").max_cost == 5
    lp = solvers.assign(assign100, "bottleneck-linear-lp")
    assert (lp.max_cost, lp.sum_cost) == (5, 307)
    assert solvers.assign(assign100, "elimination").max_cost == 5


# ------------------------------------------------------------------ geometric agreement


GEOMETRIC_PCMS, GEOMETRIC_CHUNKS = 300, 6


def _geometric_m(k):
    return 2 + (k * 37) % 199  # 2 .. 200


def geometric_pcms(chunk, chunks=GEOMETRIC_CHUNKS, count=GEOMETRIC_PCMS):
    """Every ``chunks``-th of the geometric PCMs, from ``chunk``: (k, cost matrix)."""
    shapes = list(blabench.generator.SHAPES)
    for k in range(chunk, count, chunks):
        inst = blabench.generate(
            shapes[k % len(shapes)],
            robots=_geometric_m(k),
            seed=k,
            layout=("around", "side")[k % 2],
        )
        yield k, solvers.path_costs(inst, "two-direction").lengths


@pytest.mark.parametrize("chunk", range(GEOMETRIC_CHUNKS))
def test_methods_agree_on_geometric_pcms(chunk):
    # In chunks (interleaved, so each has every size), which parallel test runs spread.
    for k, cost in geometric_pcms(chunk):
        m = len(cost)
        lin = solvers.assign(cost, "linear")
        for backend in ("lap", "ortools"):
            other = solvers.assign(cost, f"linear[backend={backend}]")
            assert other.sum_cost == pytest.approx(lin.sum_cost, rel=1e-9)
        bl = solvers.assign(cost, "bottleneck-linear")
        assert check_certificate(cost, bl)
        assert solvers.assign(cost, "bottleneck").max_cost == bl.max_cost
        family = ["bottleneck-linear[backend=scipy]"]
        # The LP takes half this test's time: here on every 5th PCM (60, every shape, m from
        # 2 to 200); test_brute_force, test_fixtures and test_orlib_assign100 check it too.
        if k % 5 == 0:
            family.append("bottleneck-linear-lp")
        # The MIPs on every other PCM with m <= 30 (22 of 44: both layouts, 11 of the 12
        # shapes, m 2..29), as they took 20 of this test's 47 s.
        small = sum(_geometric_m(i) <= 30 for i in range(k + 1))  # such PCMs up to k
        if m <= 30 and small % 2:
            family += ["bottleneck-linear-mip", "bottleneck-linear-mip[backend=scip]"]
        for method in family:
            a = solvers.assign(cost, method)
            assert a.max_cost == bl.max_cost, method
            assert a.sum_cost == pytest.approx(bl.sum_cost, rel=1e-9), method
        lex = solvers.assign(cost, "elimination")
        assert lex.max_cost == bl.max_cost
        assert lin.sum_cost <= bl.sum_cost + 1e-9 * bl.sum_cost
        assert bl.sum_cost <= lex.sum_cost + 1e-9 * bl.sum_cost


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    ("cost", "error", "match"),
    [
        ([[1, 2, 3], [4, 5, 6]], InvalidMatrixError, r"square, got shape \(2, 3\)"),
        ([1, 2, 3], InvalidMatrixError, "square"),
        ([[1, np.nan], [0, 1]], InvalidMatrixError, r"cost\[0\]\[1\].*NaN"),
        ([[1, -np.inf], [0, 1]], InvalidMatrixError, r"-inf"),
        ([["a", "b"], ["c", "d"]], InvalidMatrixError, "numeric"),
        ([[np.inf, np.inf], [0, 1]], InfeasibleError, "forbidden"),
        ([[1, np.inf], [2, np.inf]], InfeasibleError, "at most 1 of 2"),
    ],
)
@pytest.mark.parametrize("method", METHODS)
def test_bad_input(method, cost, error, match):
    runnable(method)
    with pytest.raises(error, match=match):
        solvers.assign(cost, method)


@pytest.mark.parametrize("method", METHODS)
def test_degenerate_sizes(method):
    runnable(method)
    empty = solvers.assign(np.zeros((0, 0)), method)
    assert empty.m == 0 and empty.sum_cost == 0.0 and empty.max_cost == 0.0
    one = solvers.assign([[2.5]], method)
    assert one.task_of.tolist() == [0] and one.max_cost == one.sum_cost == 2.5


@pytest.mark.parametrize("method", METHODS)
def test_deterministic_and_inf_avoided(method):
    runnable(method)
    rng = np.random.default_rng(3)
    cost = rng.uniform(0, 1, (12, 12))
    cost[rng.random((12, 12)) < 0.3] = np.inf
    cost[np.arange(12), np.arange(12)] = rng.uniform(0, 1, 12)  # keep it feasible
    a, b = solvers.assign(cost, method), solvers.assign(cost, method)
    np.testing.assert_array_equal(a.task_of, b.task_of)
    assert np.isfinite(a.costs).all()
    assert a.method == method and a.status == "optimal"
    assert a.seconds >= 0 and a.prepare_s >= 0 and a.certificate_s >= 0


def test_certificate_catches_a_wrong_claim():
    cost = np.array(FIXTURES[0][0], dtype=float)
    good = solvers.assign(cost, "bottleneck-linear")
    assert check_certificate(cost, good)
    worse = blabench.assignment.Assignment.from_task_of(
        cost, [2, 0, 3, 1], method="x", certificate=good.certificate
    )
    assert certificate_problems(cost, worse)
    lin = solvers.assign(cost, "linear")
    assert not check_certificate(cost + np.eye(4), lin)  # duals of another matrix
    assert certificate_problems(
        cost, blabench.assignment.Assignment.from_task_of(cost, [0, 1, 2, 3], method="x")
    ) == ["the assignment carries no certificate"]


def test_layered_adversarial_graph_is_fast_enough_to_finish():
    # Layered threshold graphs make scipy's maximum_bipartite_matching exponential
    # (docs/algorithms/assignment.rst); Hopcroft-Karp must still finish at once.
    m = 400
    cost = np.full((m, m), 10.0)
    for i in range(m):
        cost[i, i] = 1.0
        if i + 1 < m:
            cost[i, i + 1] = 1.0
        cost[i, max(0, i - 3) : i] = 2.0
    a = solvers.assign(cost, "bottleneck-linear")
    assert a.max_cost == 1.0 and a.sum_cost == m and check_certificate(cost, a)
