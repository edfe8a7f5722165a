"""Path-solver benchmarks, grouped by (shape, m, n vertices).

Searches are timed on a prepared solver (the shared visibility graph and each
method's own set-up are built outside the timed call); end-to-end groups time
everything from the instance.  Compare methods within a group, as ratios; the
one-thread groups compare the methods and not their cores (two-direction's
target is at most csgraph's time there, issue #18).
"""

import pytest

import blabench
import solvers
from blabench.threads import limited_threads
from blabench.visgraph import visibility_graph

SEARCH_CASES = [  # (shape, m, vertices option)
    ("random", 23, 200),
    ("random", 100, 200),
    ("random", 500, 200),
    ("random", 100, 1000),
    ("spiral", 100, None),
    ("comb", 500, None),
]
SEARCH_METHODS = ["two-direction", "csgraph-dijkstra", "visibility-dijkstra"]


def _instance(shape, m, vertices):
    opts = {"vertices": vertices} if vertices else {}
    return blabench.generate(shape, robots=m, seed=1, **opts)


@pytest.fixture(scope="module")
def prepared_graphs():
    cache = {}

    def get(case):
        if case not in cache:
            inst = _instance(*case)
            cache[case] = (inst, visibility_graph(inst))
        return cache[case]

    return get


@pytest.mark.parametrize("method", SEARCH_METHODS)
@pytest.mark.parametrize("case", SEARCH_CASES, ids=lambda c: f"{c[0]}-m{c[1]}-n{c[2] or ''}")
def test_search(benchmark, prepared_graphs, case, method):
    inst, graph = prepared_graphs(case)
    solver = solvers.get("paths", method)
    solver.prepare(inst, graph)
    benchmark.group = f"search {inst.meta['shape']} m={inst.m} n={inst.n_vertices}"
    benchmark.extra_info.update(m=inst.m, n=inst.n_vertices, method=method)
    lengths, _ = benchmark(solver.solve)
    assert lengths.shape == (inst.m, inst.m)


ONE_THREAD_CASES = [("random", 100, 200), ("random", 500, 200), ("random", 100, 1000)]


@pytest.mark.parametrize("method", ["two-direction", "csgraph-dijkstra"])
@pytest.mark.parametrize("case", ONE_THREAD_CASES, ids=lambda c: f"{c[0]}-m{c[1]}-n{c[2]}")
def test_search_one_thread(benchmark, prepared_graphs, case, method):
    inst, graph = prepared_graphs(case)
    solver = solvers.get("paths", method)
    solver.prepare(inst, graph)
    benchmark.group = f"search one thread {inst.meta['shape']} m={inst.m} n={inst.n_vertices}"
    benchmark.extra_info.update(m=inst.m, n=inst.n_vertices, method=method, threads=1)
    with limited_threads(1):
        lengths, _ = benchmark(solver.solve)
    assert lengths.shape == (inst.m, inst.m)


E2E_METHODS = ["two-direction", "csgraph-dijkstra", "extremitypathfinder", "pyvisgraph"]


@pytest.mark.parametrize("method", E2E_METHODS)
def test_end_to_end_m50(benchmark, method):
    info = {r.name: r for r in solvers.available("paths")}[method]
    if not info.available:
        pytest.skip(f"{method} is not installed: {info.reason}")
    slow = method in ("extremitypathfinder", "pyvisgraph")
    # Untimed (--benchmark-disable, the ordinary test run) a slow peer's one run only shows
    # that it works end to end: at m = 10 (6 s, against 2 min at m = 50 for the two).
    # test_paths.py::test_peers_agree checks their answers; timed, m = 50 as ever.
    m = 10 if slow and benchmark.disabled else 50
    inst = _instance("random", m, 200)
    benchmark.group = f"end-to-end random m=50 n={inst.n_vertices}"
    benchmark.extra_info.update(m=inst.m, n=inst.n_vertices, method=method)
    run = lambda: solvers.path_costs(inst, method)  # noqa: E731
    pc = benchmark.pedantic(run, rounds=1 if slow else 5, iterations=1, warmup_rounds=0)
    assert pc.lengths.shape == (m, m)


def test_end_to_end_m1000(benchmark):
    inst = _instance("random", 1000, 200)
    benchmark.group = f"end-to-end random m=1000 n={inst.n_vertices}"
    benchmark.extra_info.update(m=inst.m, n=inst.n_vertices)
    pc = benchmark.pedantic(lambda: solvers.path_costs(inst, "two-direction"), rounds=3,
                            iterations=1)
    assert pc.lengths.shape == (1000, 1000)
