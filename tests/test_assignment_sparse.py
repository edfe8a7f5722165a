"""The sparse LSAP kernel (``_sparse_lsap``) against scipy's dense LSAP, and its use.

The kernel works in floats, like scipy: both are compared on their exact sums
(``math.fsum``), raw to a relative 1e-12 and, once ``lsap_duals`` has made
each exactly optimal, equal (or against ``exact_lsap`` where the solvers
leave the entries to it: ``may_cancel``).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

import solvers
from blabench.benchcheck import _geometric
from blabench.errors import SolverError
from blabench.validate import check_certificate
from solvers.assignment import _sparse_lsap, bottleneck_linear
from solvers.assignment._duals import lsap_duals
from solvers.assignment._exact import exact_lsap, may_cancel
from solvers.assignment._matching import bottleneck_threshold
from solvers.assignment._sparse_lsap import sparse_lsap


def csr(cost):
    """The finite entries of a dense matrix as CSR (indptr, cols, vals)."""
    i, j = np.nonzero(np.isfinite(cost))
    return np.searchsorted(i, np.arange(len(cost) + 1)), j, cost[i, j]


def exact_sum(cost, task_of):
    return math.fsum(cost[np.arange(len(cost)), task_of])


def scipy_or_none(cost):
    try:
        rows, cols = linear_sum_assignment(cost)
    except ValueError:  # "cost matrix is infeasible"
        return None
    return cols[np.argsort(rows)]


def agree(cost):
    """The kernel and scipy find the same feasibility and the same minimum sum."""
    indptr, cols, vals = csr(cost)
    ref = scipy_or_none(cost)
    if ref is None:
        with pytest.raises(SolverError, match="no perfect matching"):
            sparse_lsap(indptr, cols, vals)
        return
    got = sparse_lsap(indptr, cols, vals)
    assert np.isfinite(cost[np.arange(len(cost)), got]).all()
    assert sorted(got) == list(range(len(cost)))
    a, b = exact_sum(cost, got), exact_sum(cost, ref)
    scale = math.fsum(np.abs(cost[np.arange(len(cost)), got])) + abs(b)
    assert abs(a - b) <= 1e-12 * scale
    if may_cancel(vals, len(cost)):  # the duals leave these to exact arithmetic, as the solvers do
        assert abs(a - exact_sum(cost, exact_lsap(cost)[0])) <= 1e-12 * scale
        return
    best = [exact_sum(cost, lsap_duals(cost, indptr, cols, t)[0]) for t in (got, ref)]
    assert best[0] == best[1]


SCALES = [1.0, 1e6, 1e-300, -1.0]


@st.composite
def sparse_matrices(draw):
    m = draw(st.integers(1, 9))
    levels = draw(st.integers(1, 6))  # few levels: many ties
    ints = draw(st.lists(st.integers(0, levels), min_size=m * m, max_size=m * m))
    density = draw(st.sampled_from([0.2, 0.5, 0.8, 1.0]))
    keep = draw(st.lists(st.floats(0, 1), min_size=m * m, max_size=m * m))
    scale = draw(st.sampled_from(SCALES))
    jitter = draw(st.booleans())  # distinct values too, off the integer lattice
    c = np.array(ints, float).reshape(m, m)
    if jitter:
        c += np.random.default_rng(draw(st.integers(0, 2**32 - 1))).uniform(0, 1, (m, m))
    c *= scale
    c[np.array(keep).reshape(m, m) >= density] = np.inf
    return c


@settings(max_examples=300, deadline=None)
@given(sparse_matrices())
def test_kernel_agrees_with_scipy(cost):
    agree(cost)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("m", [50, 300])
def test_kernel_on_restricted_geometric_graphs(m, seed):
    cost = _geometric(m, seed)
    if seed % 2:
        cost = np.round(cost, 1)  # ties
    if seed >= 4:
        cost = cost * (1e6 if seed == 4 else 1e-300)
    z = bottleneck_threshold(cost)[0]
    agree(np.where(cost <= z, cost, np.inf))


def test_kernel_empty_and_structural_gaps():
    assert sparse_lsap(np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0)).size == 0
    with pytest.raises(SolverError, match="no perfect matching"):  # a column without an entry
        sparse_lsap(*csr(np.array([[1.0, np.inf], [2.0, np.inf]])))
    with pytest.raises(SolverError, match="no perfect matching"):  # a row without an entry
        sparse_lsap(*csr(np.array([[1.0, 2.0], [np.inf, np.inf]])))
    with pytest.raises(SolverError, match="no perfect matching"):  # Hall's condition fails
        sparse_lsap(*csr(np.array([[1.0, np.inf, np.inf], [2.0, np.inf, np.inf], [3.0, 4.0, 5.0]])))
    with pytest.raises(SolverError, match="finite"):
        sparse_lsap(np.array([0, 1]), np.array([0]), np.array([np.inf]))


def test_scipy_backend_uses_the_kernel_and_is_certified():
    cost = _geometric(200, 3)
    a = solvers.assign(cost, "bottleneck-linear[backend=scipy]")
    ref = solvers.assign(cost, "bottleneck-linear[backend=lap]")
    assert a.info["restricted_lsap"] == "sparse shortest augmenting paths (numba)"
    assert "fallback" not in a.info
    assert check_certificate(cost, a)
    assert a.max_cost == ref.max_cost and a.sum_cost == ref.sum_cost


def test_a_failing_kernel_gives_way_to_scipy(monkeypatch):
    def broken(indptr, cols, vals):
        raise SolverError("broken on purpose")

    monkeypatch.setattr(bottleneck_linear, "sparse_lsap", broken)
    cost = _geometric(60, 1)
    a = solvers.assign(cost, "bottleneck-linear[backend=scipy]")
    assert "broken on purpose" in a.info["fallback"] and "restricted_lsap" not in a.info
    assert check_certificate(cost, a)
    assert a.sum_cost == solvers.assign(cost, "bottleneck-linear[backend=lap]").sum_cost


# The auction start (m >= AUCTION_FROM: the huge suite's m = 10000) on the same oracles,
# every size sent through it.


@settings(max_examples=300, deadline=None)
@given(sparse_matrices())
def test_the_auction_start_agrees_with_scipy(cost):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_sparse_lsap, "AUCTION_FROM", 0)
        agree(cost)


@pytest.mark.parametrize("seed", range(6))
def test_the_auction_start_on_restricted_geometric_graphs(monkeypatch, seed):
    monkeypatch.setattr(_sparse_lsap, "AUCTION_FROM", 0)
    test_kernel_on_restricted_geometric_graphs(300, seed)


def test_the_auction_start_gives_way_where_there_is_no_perfect_matching(monkeypatch):
    monkeypatch.setattr(_sparse_lsap, "AUCTION_FROM", 0)  # its prices would rise forever
    test_kernel_empty_and_structural_gaps()
    with pytest.raises(SolverError, match="no perfect matching"):  # Hall's condition, m = 60
        gap = np.where(np.eye(60) > 0, 1.0, np.inf)
        gap[:3, :2], gap[2, 2] = 2.0, np.inf  # rows 0, 1, 2 share columns 0 and 1
        sparse_lsap(*csr(gap))
    equal = np.ones((5, 5))  # no span for eps: the reductions start it
    assert sorted(sparse_lsap(*csr(equal))) == list(range(5))
