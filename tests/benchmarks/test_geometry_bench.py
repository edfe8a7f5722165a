"""Speed of the visibility matrices.

Run with ``--benchmark-enable``; the ordinary test run runs each once, untimed.
"""

import os

import numpy as np
import pytest

import blabench
from blabench.geometry import point_vertex_visibility, vertex_visibility


@pytest.fixture(scope="module")
def big_random():
    return blabench.generate("random", robots=1000, seed=1, vertices=1000)


def test_vertex_visibility_1000_vertices(benchmark, big_random):
    benchmark.group = "visibility"
    vis = benchmark(vertex_visibility, big_random.object)
    benchmark.extra_info.update(n=big_random.n_vertices, visible_pairs=int(vis.sum()))
    assert vis.shape == (big_random.n_vertices,) * 2


def test_robot_vertex_visibility_1000_by_1000(benchmark, big_random):
    benchmark.group = "visibility"
    vis = benchmark(point_vertex_visibility, big_random.robots, big_random.object)
    benchmark.extra_info.update(m=big_random.m, n=big_random.n_vertices)
    assert vis.shape == (big_random.m, big_random.n_vertices)
    assert vis.any(axis=1).all()  # every robot outside the object sees some vertex
    assert np.isfinite(big_random.robots).all()


@pytest.fixture(scope="module")
def scale_m2000():
    return blabench.generate("random", robots=2000, seed=1, vertices=200)


@pytest.mark.parametrize("scan", ["from-nearest-edge", "from-edge-0"])
def test_robot_task_visibility_2000_by_2000(benchmark, scale_m2000, scan):
    """The robot-task matrix of the scale suite's biggest instance: the scan of the edges
    from each robot's nearest edge against the plain scan from edge 0, same run."""
    from blabench.geometry import point_point_visibility, segments_blocked

    inst = scale_m2000
    r, t = inst.robots[:, :2], inst.tasks[:, :2]
    benchmark.group = "robot-task visibility m=2000"
    if scan == "from-nearest-edge":
        vis = benchmark(point_point_visibility, r, t, inst.object)
    else:
        vis = ~benchmark(segments_blocked, r[:, None], t[None], inst.object)
    assert vis.shape == (inst.m, inst.m)
    assert 0 < vis.sum() < vis.size


HUGE = os.environ.get("BLABENCH_HUGE", "") not in ("", "0")


@pytest.mark.skipif(not HUGE, reason="huge m: set BLABENCH_HUGE=1 (minutes)")
@pytest.mark.parametrize("m", [10_000, 40_000])
def test_huge_robot_task_visibility(benchmark, m):
    """The robot-task rows of the huge suite's instances (m x m pairs, kept sparse)."""
    from blabench.geometry import visible_pairs

    inst = blabench.generate("random", robots=m, seed=1, vertices=1000)
    benchmark.group = f"huge robot-task visibility m={m} n=1000"
    indptr, _ = benchmark.pedantic(
        visible_pairs, (inst.robots, inst.tasks, inst.object), rounds=1, iterations=1
    )
    benchmark.extra_info.update(m=m, n=inst.n_vertices, visible_pairs=int(indptr[-1]))
    assert len(indptr) == m + 1
