"""Speed of the visibility matrices.

Run with ``--benchmark-enable``; the ordinary test run runs each once, untimed.
"""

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
