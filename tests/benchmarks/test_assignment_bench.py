"""Assignment benchmarks, grouped by matrix kind and m.

Each method is timed through ``solvers.assign`` (input checks, solve and
certificate included); ``scipy-lsap`` is one raw dense
``scipy.optimize.linear_sum_assignment`` call, the yardstick of the targets.
The one-thread group at m = 2000 sets bottleneck-linear's two sum-stage
backends (``lap.lapmod`` and the scipy-only install's sparse kernel) beside
that yardstick, on a geometric matrix (the bench-check pairs'; issue #18).
"""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import solvers
from blabench.errors import SolverUnavailableError
from blabench.threads import limited_threads
from blabench.validate import check_certificate

SIZES = [100, 500, 2000]
METHODS = [
    "scipy-lsap",
    "linear",
    "linear[backend=lap]",
    "bottleneck",
    "bottleneck-linear",
    "bottleneck-linear[backend=scipy]",
    "bottleneck-linear-lp",
    "elimination",
]
LIMITS = {"bottleneck-linear-lp": 500, "elimination": 500}  # largest m run per method


def matrix(kind, m, seed=0):
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.uniform(0, 1, (m, m))
    robots, tasks = rng.uniform(0, 10, (m, 2)), rng.uniform(0, 10, (m, 2))
    return np.linalg.norm(robots[:, None] - tasks[None], axis=-1)


@pytest.fixture(scope="module")
def matrices():
    cache = {}

    def get(kind, m):
        if (kind, m) not in cache:
            cache[kind, m] = matrix(kind, m)
        return cache[kind, m]

    return get


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("m", SIZES)
@pytest.mark.parametrize("kind", ["geometric", "uniform"])
def test_assign(benchmark, matrices, kind, m, method):
    if m > LIMITS.get(method, m):
        pytest.skip(f"{method} is benchmarked up to m = {LIMITS[method]}")
    if method != "scipy-lsap":
        try:
            solvers.get("assignment", method)
        except SolverUnavailableError as exc:
            pytest.skip(str(exc))
    cost = matrices(kind, m)
    benchmark.group = f"assign {kind} m={m}"
    benchmark.extra_info.update(method=method, m=m, kind=kind)
    if method == "scipy-lsap":
        rows, cols = benchmark(linear_sum_assignment, cost)
        benchmark.extra_info.update(sum=float(cost[rows, cols].sum()))
        return
    a = benchmark.pedantic(
        solvers.assign, args=(cost, method), rounds=3 if m >= 2000 else 5, iterations=1
    )
    benchmark.extra_info.update(max=a.max_cost, sum=a.sum_cost, solve_s=a.seconds)
    if a.certificate is not None:
        assert check_certificate(cost, a)


BACKENDS = ["scipy-lsap", "bottleneck-linear[backend=scipy]", "bottleneck-linear[backend=lap]"]


@pytest.mark.parametrize("method", BACKENDS)
def test_bottleneck_linear_backends_one_thread(benchmark, matrices, method):
    if method != "scipy-lsap":
        try:
            solvers.get("assignment", method)
        except SolverUnavailableError as exc:
            pytest.skip(str(exc))
    cost = matrices("geometric", 2000)
    benchmark.group = "bottleneck-linear backends, one thread, geometric m=2000"
    benchmark.extra_info.update(method=method, m=2000, kind="geometric")
    with limited_threads(1):
        if method == "scipy-lsap":
            benchmark.pedantic(linear_sum_assignment, args=(cost,), rounds=3, iterations=1)
            return
        a = benchmark.pedantic(solvers.assign, args=(cost, method), rounds=3, iterations=1)
    benchmark.extra_info.update(
        max=a.max_cost,
        sum=a.sum_cost,
        solve_s=a.seconds,
        restricted_lsap=a.info.get("restricted_lsap"),
    )
    assert check_certificate(cost, a)


def test_mip_m50_within_time_limit(benchmark, matrices):
    cost = matrices("geometric", 50)
    benchmark.group = "assign geometric m=50 (MIP)"
    # Timed, it must prove optimality within its 60 s limit (the claim measured); untimed
    # (the ordinary test run, maybe on a busy machine) the answer is checked under a limit
    # far beyond its need (6 s on a quiet core, 21 s with both cores busy).
    method = f"bottleneck-linear-mip[time_limit={3600 if benchmark.disabled else 60}]"
    benchmark.extra_info.update(method=method, m=50)
    a = benchmark.pedantic(solvers.assign, args=(cost, method), rounds=1, iterations=1)
    ref = solvers.assign(cost, "bottleneck-linear")
    assert a.status == "optimal"
    assert a.max_cost == ref.max_cost
    assert a.sum_cost == pytest.approx(ref.sum_cost, rel=1e-9)
