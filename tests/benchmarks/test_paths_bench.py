"""Path-solver benchmarks, grouped by (shape, m, n vertices).

Searches are timed on a prepared solver (the shared visibility graph and each
method's own set-up are built outside the timed call); end-to-end groups time
everything from the instance.  Compare methods within a group, as ratios; the
one-thread groups compare the methods and not their cores (two-direction's
target is at most csgraph's time there, issue #18).
"""

import os

import pytest

import blabench
import solvers
from blabench.memory import PeakMemory
from blabench.threads import limited_threads
from blabench.validate import check_certificate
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
    pc = benchmark.pedantic(
        lambda: solvers.path_costs(inst, "two-direction"), rounds=3, iterations=1
    )
    assert pc.lengths.shape == (1000, 1000)


# ----------------------------------------------------------------------------- huge m
# Issue #18's targets at m = 10000 robots round a 1000-vertex random object: the PCM and
# bottleneck-linear with its certificate in <= 20 s and <= 3 GB; m = 40000 completes on a
# 24 GB machine.  Minutes and up to ~14 GB each: skipped unless BLABENCH_HUGE=1 (then run
# them with --benchmark-enable -k huge; the ordinary test run skips them, untimed or not).

HUGE = os.environ.get("BLABENCH_HUGE", "") not in ("", "0")
huge = pytest.mark.skipif(
    not HUGE, reason="huge m: set BLABENCH_HUGE=1 (minutes, ~14 GB at m = 40000)"
)
HUGE_M = [10_000, 40_000]


@pytest.fixture(scope="module")
def huge_instances():
    cache = {}

    def get(m):
        if m not in cache:
            cache.clear()  # one at a time: an m = 40000 instance's PCM is 12.8 GB
            cache[m] = blabench.generate("random", robots=m, seed=1, vertices=1000)
        return cache[m]

    return get


def _marks(benchmark, memory, phases):
    benchmark.extra_info.update({k: v for k, v in phases.items()})
    benchmark.extra_info.update(peak_rss_mb=memory["peak_mb"], rss_start_mb=memory["start_mb"])


@huge
@pytest.mark.parametrize("m", HUGE_M)
def test_huge_generate(benchmark, m):
    benchmark.group = f"huge generate random m={m} n=1000"
    peak = PeakMemory().start()
    inst = benchmark.pedantic(
        lambda: blabench.generate("random", robots=m, seed=1, vertices=1000), rounds=1, iterations=1
    )
    _marks(benchmark, peak.stop(), {"m": inst.m, "n": inst.n_vertices})


@huge
@pytest.mark.parametrize("m", HUGE_M)
def test_huge_pcm(benchmark, huge_instances, m):
    """The PCM alone (solvers.path_costs, two-direction): visibility graph, set-up, search."""
    inst = huge_instances(m)
    benchmark.group = f"huge PCM random m={m} n=1000"
    peak = PeakMemory().start()
    pc = benchmark.pedantic(
        lambda: solvers.path_costs(inst, "two-direction"), rounds=1, iterations=1
    )
    _marks(
        benchmark,
        peak.stop(),
        {
            "m": m,
            "n": inst.n_vertices,
            "visibility_s": pc.visibility_s,
            "prepare_s": pc.prepare_s,
            "search_s": pc.search_s,
            **{f"{ph}_peak_mb": mark["peak_mb"] for ph, mark in pc.memory.items()},
        },
    )
    assert pc.lengths.shape == (m, m)


@huge
@pytest.mark.parametrize("m", HUGE_M)
def test_huge_pcm_and_assignment(benchmark, huge_instances, m):
    """The issue's target: the PCM, then bottleneck-linear with its certificate, on it."""
    inst = huge_instances(m)
    benchmark.group = f"huge PCM + bottleneck-linear random m={m} n=1000"
    phases = {}

    def run():
        pc = solvers.path_costs(inst, "two-direction")
        lengths = pc.lengths
        phases.update(visibility_s=pc.visibility_s, prepare_s=pc.prepare_s, search_s=pc.search_s)
        del pc  # its paths: not needed by the assignment
        a = solvers.assign(lengths, "bottleneck-linear")
        phases.update(
            assign_prepare_s=a.prepare_s, assign_solve_s=a.seconds, certificate_s=a.certificate_s
        )
        return a

    peak = PeakMemory().start()
    a = benchmark.pedantic(run, rounds=1, iterations=1)
    _marks(benchmark, peak.stop(), {"m": m, "n": inst.n_vertices, **phases})
    assert a.task_of.shape == (m,) and a.certificate is not None


@huge
@pytest.mark.parametrize("m", HUGE_M)
def test_huge_certificate_check(benchmark, huge_instances, m):
    """The certificate's check (blabench.validate, a block of rows at a time) on that PCM."""
    inst = huge_instances(m)
    lengths = solvers.path_costs(inst, "two-direction").lengths
    a = solvers.assign(lengths, "bottleneck-linear")
    benchmark.group = f"huge certificate check random m={m} n=1000"
    peak = PeakMemory().start()
    ok = benchmark.pedantic(check_certificate, args=(lengths, a), rounds=1, iterations=1)
    _marks(benchmark, peak.stop(), {"m": m, "n": inst.n_vertices})
    assert ok
