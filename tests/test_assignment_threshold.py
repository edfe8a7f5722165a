"""The threshold search (``_matching.bottleneck_threshold``) against a plain scan.

The reference tries every distinct finite entry in ascending order and stops
at the first whose entries <= it hold a perfect matching.  The search is run
with its gallop batches of every size from 1 (a dense pass per gallop
threshold, as before the batches) up, and cut short by the count of entries,
so each way through it is taken.
"""

import contextlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blabench.benchcheck import _geometric
from solvers.assignment import _matching
from solvers.assignment._matching import bottleneck_threshold, csr_at_most, max_matching


def scanned(cost):
    m = len(cost)
    for t in np.unique(cost[np.isfinite(cost)]):
        if max_matching(cost, t)[0] == m:
            return float(t)
    return np.inf


def check(cost):
    m = len(cost)
    z, perfect, below, at_most = bottleneck_threshold(cost)
    assert z == scanned(cost)
    if z == np.inf:
        assert perfect is None and below is None and at_most is None
        return
    rows, colm = perfect
    assert sorted(rows) == list(range(m)) and (colm[rows] == np.arange(m)).all()
    assert cost[np.arange(m), rows].max() <= z
    size, b_rows, _, (b_ptr, b_cols) = below
    assert size < m and size == (b_rows >= 0).sum()
    assert size == max_matching(cost, z, strict=True)[0]
    for got, ref in (
        (at_most, csr_at_most(cost, z, False)),
        ((b_ptr, b_cols), csr_at_most(cost, z, True)),
    ):
        assert (got[0] == ref[0]).all() and (got[1] == ref[1]).all()


@st.composite
def matrices(draw):
    m = draw(st.integers(1, 8))
    ints = draw(st.lists(st.integers(0, draw(st.integers(0, 30))), min_size=m * m, max_size=m * m))
    c = np.array(ints, float).reshape(m, m)
    c -= draw(st.sampled_from([0, 5]))  # negative entries too
    if draw(st.booleans()):  # an outlier: lb + the first gallop step skips far ahead
        c[draw(st.integers(0, m - 1)), draw(st.integers(0, m - 1))] = 1e9
    c *= draw(st.sampled_from([1.0, 1e6, 1e-300]))
    forbid = draw(st.lists(st.booleans(), min_size=m * m, max_size=m * m))
    if draw(st.booleans()):
        c[np.array(forbid).reshape(m, m)] = np.inf
    return c


@contextlib.contextmanager
def batches_of(batch, entries=64):
    old = _matching.GALLOP_BATCH, _matching.GALLOP_ENTRIES
    _matching.GALLOP_BATCH, _matching.GALLOP_ENTRIES = batch, entries
    try:
        yield
    finally:
        _matching.GALLOP_BATCH, _matching.GALLOP_ENTRIES = old


BATCHES = [(1, 64), (2, 64), (7, 64), (7, 1)]  # (gallop thresholds a pass, entries a row)


@pytest.mark.parametrize(("batch", "entries"), BATCHES)
@settings(max_examples=150, deadline=None)
@given(cost=matrices())
def test_threshold_matches_a_scan(batch, entries, cost):
    with batches_of(batch, entries):
        check(cost)


@pytest.mark.parametrize(("batch", "entries"), BATCHES)
@pytest.mark.parametrize("kind", ["geometric", "uniform", "rounded"])
def test_threshold_on_larger_matrices(batch, entries, kind):
    m = 120
    cost = _geometric(m, 4) if kind != "uniform" else np.random.default_rng(4).uniform(0, 1, (m, m))
    with batches_of(batch, entries):
        check(np.round(cost, 1) if kind == "rounded" else cost)


def test_a_batch_stops_short_of_a_threshold_holding_too_many_entries():
    cost = np.random.default_rng(0).uniform(0, 1, (200, 200))
    cost[0, 0] = 1e9  # the second gallop threshold holds every other entry
    calls = []
    real = _matching.csr_values_at_most

    def spy(c, ts, most):
        out = real(c, ts, most)
        calls.append(out[1].size)
        return out

    _matching.csr_values_at_most = spy
    try:
        check(cost)
    finally:
        _matching.csr_values_at_most = real
    assert calls and max(calls) <= 64 * 200


def test_threshold_degenerate():
    assert bottleneck_threshold(np.zeros((0, 0)))[0] == np.inf
    assert bottleneck_threshold(np.full((2, 2), np.inf))[0] == np.inf
    assert bottleneck_threshold(np.array([[1.0, np.inf], [np.inf, np.inf]]))[0] == np.inf
    assert bottleneck_threshold(np.array([[3.0]]))[0] == 3.0
