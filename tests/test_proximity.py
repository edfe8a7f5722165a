"""Points near polylines: the grid walk against shapely's spatial index and dwithin."""

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from blabench.proximity import points_near_segments, points_nearer_than, polyline_distances


def _shapely_pairs(points, a, b, owner, active, radius):
    """The pairs as an STRtree of the segments and a dwithin query find them."""
    segs = shapely.linestrings(np.stack([a, b], axis=1))
    pi, si = shapely.STRtree(segs).query(
        shapely.points(points), predicate="dwithin", distance=radius
    )
    k = owner[si]
    keep = active[k]
    m = len(active)
    code = np.unique(pi[keep].astype(np.int64) * m + k[keep])
    return code // m, code % m


@settings(max_examples=200)
@given(
    seed=st.integers(0, 2**32 - 1),
    p=st.integers(1, 300),
    m=st.integers(1, 40),
    scale=st.sampled_from([1e-3, 1.0, 1e4]),
    radius=st.sampled_from([0.0, 0.05, 0.3, 2.0, 50.0]),
    spread=st.sampled_from([1.0, 0.02]),  # or the points in a cluster the lines pass by
)
def test_pairs_are_shapelys(seed, p, m, scale, radius, spread):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-10, 10, size=2) * (1 - spread)
    points = (centre + rng.uniform(-10, 10, size=(p, 2)) * spread) * scale
    if p > 3:  # some points exactly on segment ends, and duplicates
        points[: p // 4] = points[p // 4 : 2 * (p // 4)]
    n = rng.integers(1, 6, size=m)  # points of each polyline
    owner = np.repeat(np.arange(m), n - 1)
    starts = []
    ends = []
    for k in range(m):
        line = rng.uniform(-12, 12, size=(n[k], 2)) * scale
        if rng.random() < 0.3:  # a route through some of the points
            line[rng.integers(n[k])] = points[rng.integers(p)]
        starts.append(line[:-1])
        ends.append(line[1:])
    a = np.concatenate(starts) if starts else np.zeros((0, 2))
    b = np.concatenate(ends) if ends else np.zeros((0, 2))
    active = rng.random(m) < 0.8
    r = radius * scale
    got = points_near_segments(points, a, b, owner, active, r)
    want = _shapely_pairs(points, a, b, owner, active, r) if len(a) else (np.zeros(0),) * 2
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_points_on_a_segment_at_the_distance_exactly():
    a, b = np.array([[0.0, 0.0]]), np.array([[4.0, 0.0]])
    points = np.array([[2.0, 1.0], [2.0, -1.0], [5.0, 0.0], [-1.0, 0.0], [2.0, 1.5], [6.0, 0.0]])
    got = points_near_segments(points, a, b, np.array([0]), np.array([True]), 1.0)
    np.testing.assert_array_equal(got[0], [0, 1, 2, 3])
    np.testing.assert_array_equal(got[1], [0, 0, 0, 0])


def _polylines(seed, lines, p, scale):
    """Random polylines (some with a segment of length 0) as shapely lines and as
    ``coords, start``, and points each measured to one of them."""
    rng = np.random.default_rng(seed)
    parts = []
    for _ in range(lines):
        c = rng.normal(size=(int(rng.integers(2, 8)), 2)) * scale
        if rng.random() < 0.3:
            c[1] = c[0]  # a repeated point: a segment of length 0
        parts.append(c)
    start = np.cumsum([0] + [len(c) for c in parts])
    shapes = np.array([shapely.linestrings(c) for c in parts])
    points = rng.normal(size=(p, 2)) * scale
    which = rng.integers(0, lines, size=p)
    return shapes, np.concatenate(parts), start, points, which, rng


POLYLINES = dict(
    seed=st.integers(0, 2**32 - 1),
    lines=st.integers(1, 20),
    p=st.integers(0, 60),
    scale=st.sampled_from([1e-3, 1.0, 1e4]),
)


@settings(max_examples=100)
@given(**POLYLINES)
def test_polyline_distances_are_shapelys_bit_for_bit(seed, lines, p, scale):
    shapes, coords, start, points, which, _ = _polylines(seed, lines, p, scale)
    got = polyline_distances(points, coords, start, which)
    want = shapely.distance(shapely.points(points), shapes[which]) if p else np.zeros(0)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=100)
@given(**POLYLINES)
def test_points_nearer_than_is_shapelys_distance_below_the_bound(seed, lines, p, scale):
    shapes, coords, start, points, which, rng = _polylines(seed, lines, p, scale)
    want_d = shapely.distance(shapely.points(points), shapes[which]) if p else np.zeros(0)
    # bounds at the distances exactly, a hair either side, and anywhere
    below = want_d * rng.choice([1.0, 1 - 1e-15, 1 + 1e-15, 0.5, 2.0], size=p)
    below[rng.random(p) < 0.2] = rng.uniform(0, 3 * scale)
    got = points_nearer_than(points, coords, start, which, below)
    np.testing.assert_array_equal(got, want_d < below)
