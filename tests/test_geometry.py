"""Visibility and polygon normalisation, checked against shapely's exact predicates."""

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from blabench.errors import InvalidInstanceError
from blabench.geometry import (
    boundary_order,
    boundary_parameter,
    nearest_edge,
    normalize_polygon,
    point_point_visibility,
    point_vertex_visibility,
    polyline_length,
    segments_blocked,
    vertex_visibility,
)


def blocked_reference(a, b, polygon):
    """Scalar reference: the open segment meets the polygon's interior (DE-9IM)."""
    poly = shapely.Polygon(polygon)
    out = []
    for p, q in zip(np.asarray(a, float), np.asarray(b, float), strict=True):
        out.append(
            bool(
                not np.array_equal(p, q)
                and shapely.LineString([p, q]).relate_pattern(poly, "T********")
            )
        )
    return np.array(out, dtype=bool)


L_SHAPE = normalize_polygon([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)])
COMB = normalize_polygon(
    [(0, 0), (5, 0), (5, 2), (4, 2), (4, 1), (3, 1), (3, 2), (2, 2), (2, 1), (1, 1), (1, 2), (0, 2)]
)


# ------------------------------------------------------------------ fixtures


@pytest.mark.parametrize(
    ("a", "b", "blocked", "why"),
    [
        ((0, -1), (2, -1), False, "clear of the object"),
        ((-1, 0), (3, 0), False, "runs along the bottom edge"),
        ((0.5, 0), (1.5, 0), False, "lies inside one edge"),
        ((-1, -1), (3, 3), True, "diagonal through the interior"),
        ((3, -1), (-1, 3), True, "through vertices (2,0), (1,1), (0,2) and the interior"),
        ((3, 0), (0, 3), False, "touches the two outer corners of the notch only"),
        ((2, 1), (1, 2), False, "chord across the notch of the reflex corner"),
        ((0, 0), (2, 1), True, "vertex to vertex through the interior"),
        ((2, 0), (2, 1), False, "an edge"),
        ((0, 2), (1, 2), False, "the top edge of the upper arm"),
        ((1, 1.5), (2, 1), False, "edge point to vertex across the notch"),
        ((0.5, 2), (2, 1), True, "edge point to vertex through the upper arm"),
        ((0.5, 2), (0.5, 0), True, "edge point to edge point through the interior"),
        ((2, 2), (0, 0), True, "through the reflex vertex (1,1) into the interior"),
        ((3, 1), (-1, 1), True, "along the line y=1 through the reflex vertex"),
        ((1, 3), (1, -1), True, "along x=1 through the reflex vertex"),
        ((1.5, 3), (3, 1.5), False, "touches nothing"),
    ],
)
def test_l_shape_fixtures(a, b, blocked, why):
    got = bool(segments_blocked(a, b, L_SHAPE))
    assert got == blocked, why
    assert got == blocked_reference([a], [b], L_SHAPE)[0], why


def test_comb_tips_see_each_other_along_the_top():
    # The teeth tips are collinear: a segment along y=2 grazes every tip and crosses the gaps.
    assert not segments_blocked((0, 2), (5, 2), COMB)
    assert not segments_blocked((-1, 2), (6, 2), COMB)
    assert segments_blocked((0.5, 2), (0.5, 1.5), COMB)  # down into a tooth
    assert not segments_blocked((1.5, 2), (1.5, 1), COMB)  # down into a gap
    assert segments_blocked((1.5, 1), (3.5, 1), COMB)  # gap bottom to gap bottom via a tooth


def test_triangle_through_vertex_from_outside():
    tri = normalize_polygon([(0, 0), (2, 0), (1, 1)])
    assert not segments_blocked((-1, 1), (3, 1), tri)  # touches the apex only
    assert segments_blocked((1, 2), (1, -1), tri)  # through the apex and the interior
    assert not segments_blocked((1, 1), (1, 3), tri)  # from the apex outward
    assert segments_blocked((1, 1), (1, -1), tri)  # from the apex inward


def test_vertex_visibility_is_symmetric_with_true_diagonal_and_edges():
    vis = vertex_visibility(COMB)
    n = len(COMB)
    assert (vis == vis.T).all()
    assert vis[np.arange(n), np.arange(n)].all()
    assert vis[np.arange(n), (np.arange(n) + 1) % n].all()
    i, j = np.triu_indices(n, 1)
    np.testing.assert_array_equal(~vis[i, j], blocked_reference(COMB[i], COMB[j], COMB))


def test_point_matrices_match_reference():
    pts = np.array([[-1.0, 3.0, 0.3], [1.5, 1.5, 0.0], [6.0, -1.0, 2.0], [2.5, 3.0, 0.0]])
    pv = point_vertex_visibility(pts, COMB)
    assert pv.shape == (4, len(COMB))
    a = np.repeat(pts[:, :2], len(COMB), axis=0)
    b = np.tile(COMB, (4, 1))
    np.testing.assert_array_equal(~pv.ravel(), blocked_reference(a, b, COMB))
    pp = point_point_visibility(pts, pts[::-1], COMB)
    a = np.repeat(pts[:, :2], 4, axis=0)
    b = np.tile(pts[::-1, :2], (4, 1))
    np.testing.assert_array_equal(~pp.ravel(), blocked_reference(a, b, COMB))


def test_nearest_edge_matches_brute_force():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 6, (50, 2))
    edges = [shapely.LineString([COMB[k], COMB[(k + 1) % len(COMB)]]) for k in range(len(COMB))]
    dist = np.array([[shapely.distance(shapely.Point(p), e) for e in edges] for p in pts])
    got = nearest_edge(pts, COMB)
    np.testing.assert_allclose(dist[np.arange(len(pts)), got], dist.min(axis=1))


def test_zero_length_segment_is_not_blocked():
    assert not segments_blocked((1, 1), (1, 1), L_SHAPE)


# ------------------------------------------------------------------ hypothesis


@st.composite
def polyomino(draw):
    """An orthogonal polygon on an integer grid: many collinear and grazing cases."""
    size = draw(st.integers(2, 5))
    cells = draw(
        st.sets(
            st.tuples(st.integers(0, size - 1), st.integers(0, size - 1)),
            min_size=1,
            max_size=size * size,
        )
    )
    union = shapely.union_all([shapely.box(x, y, x + 1, y + 1) for x, y in cells])
    parts = getattr(union, "geoms", [union])
    biggest = max(parts, key=lambda g: g.area)
    return normalize_polygon(np.asarray(biggest.exterior.coords))


@st.composite
def lattice_star(draw):
    """A star-shaped polygon with vertices on a half-integer lattice: slanted collinearities."""
    k = draw(st.integers(3, 10))
    angles = np.sort(
        draw(
            st.lists(st.floats(0, 2 * np.pi, exclude_max=True), min_size=k, max_size=k, unique=True)
        )
    )
    radii = np.array(draw(st.lists(st.integers(1, 6), min_size=k, max_size=k)), float)
    v = np.round(2 * np.c_[radii * np.cos(angles), radii * np.sin(angles)]) / 2
    try:
        return normalize_polygon(v)
    except InvalidInstanceError:
        return normalize_polygon([(0, 0), (3, 0), (3, 1), (1, 1), (1, 3), (0, 3)])


def _outside_lattice_points(polygon, step=0.5, pad=1.0):
    lo = polygon.min(axis=0) - pad
    hi = polygon.max(axis=0) + pad
    xs = np.arange(lo[0], hi[0] + step / 2, step)
    ys = np.arange(lo[1], hi[1] + step / 2, step)
    g = np.array([(x, y) for x in xs for y in ys])
    interior = shapely.contains_properly(shapely.Polygon(polygon), shapely.points(g))
    return g[~interior]


@given(poly=st.one_of(polyomino(), lattice_star()), data=st.data())
def test_blocked_matches_shapely_on_lattice(poly, data):
    pts = np.vstack([poly, _outside_lattice_points(poly)])
    idx = data.draw(
        st.lists(
            st.tuples(st.integers(0, len(pts) - 1), st.integers(0, len(pts) - 1)),
            min_size=1,
            max_size=60,
        )
    )
    a = pts[[i for i, _ in idx]]
    b = pts[[j for _, j in idx]]
    start = data.draw(st.lists(st.integers(0, 3 * len(poly)), min_size=len(idx), max_size=len(idx)))
    expected = blocked_reference(a, b, poly)
    np.testing.assert_array_equal(segments_blocked(a, b, poly), expected)
    # where the scan of the edges starts changes only the speed
    np.testing.assert_array_equal(segments_blocked(a, b, poly, start=start), expected)


@given(poly=st.one_of(polyomino(), lattice_star()), data=st.data())
def test_point_matrices_match_shapely_on_lattice(poly, data):
    pts = _outside_lattice_points(poly)
    rows = pts[data.draw(st.lists(st.integers(0, len(pts) - 1), min_size=1, max_size=8))]
    cols = pts[data.draw(st.lists(st.integers(0, len(pts) - 1), min_size=1, max_size=8))]
    pp = point_point_visibility(rows, cols, poly)
    a, b = np.repeat(rows, len(cols), axis=0), np.tile(cols, (len(rows), 1))
    np.testing.assert_array_equal(~pp.ravel(), blocked_reference(a, b, poly))
    pv = point_vertex_visibility(rows, poly)
    a, b = np.repeat(rows, len(poly), axis=0), np.tile(poly, (len(rows), 1))
    np.testing.assert_array_equal(~pv.ravel(), blocked_reference(a, b, poly))


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 40))
def test_blocked_matches_shapely_on_random_polygons(seed, n):
    from blabench.generator import SHAPES

    rng = np.random.default_rng(seed)
    poly = normalize_polygon(SHAPES["random"](rng, vertices=max(n, 8)))
    shape = shapely.Polygon(poly)
    cand = rng.uniform(poly.min(axis=0) - 1, poly.max(axis=0) + 1, (80, 2))
    cand = cand[~shapely.intersects(shape, shapely.points(cand))]
    pts = np.vstack([poly, cand])
    i = rng.integers(0, len(pts), 100)
    j = rng.integers(0, len(pts), 100)
    np.testing.assert_array_equal(
        segments_blocked(pts[i], pts[j], poly), blocked_reference(pts[i], pts[j], poly)
    )


@given(poly=polyomino())
def test_vertex_visibility_matches_reference(poly):
    vis = vertex_visibility(poly)
    i, j = np.triu_indices(len(poly), 1)
    np.testing.assert_array_equal(~vis[i, j], blocked_reference(poly[i], poly[j], poly))


# ------------------------------------------------------------------ normalisation


def test_normalize_orients_counter_clockwise_and_drops_closing_vertex():
    cw = [(0, 0), (0, 1), (1, 1), (1, 0), (0, 0)]
    v = normalize_polygon(cw)
    assert len(v) == 4
    assert shapely.Polygon(v).exterior.is_ccw


def test_normalize_drops_repeated_and_collinear_vertices():
    v = normalize_polygon([(0, 0), (1, 0), (1, 0), (2, 0), (2, 2), (0, 2), (0, 1)])
    np.testing.assert_array_equal(v, [[0, 0], [2, 0], [2, 2], [0, 2]])


def test_normalize_keeps_area_and_boundary():
    raw = [(0, 0), (1, 0), (2, 0), (2, 2), (1, 2), (0, 2)]
    v = normalize_polygon(raw)
    assert shapely.Polygon(v).equals(shapely.Polygon(raw))


@pytest.mark.parametrize(
    ("vertices", "match"),
    [
        ([(0, 0), (1, 1), (1, 0), (0, 1)], "not a simple polygon"),
        ([(0, 0), (1, 0)], "at least 3 distinct"),
        ([(0, 0), (1, 0), (2, 0)], "at least 3 distinct|collinear|simple|degenerate"),
        ([(0, 0), (2, 0), (2, 2), (1, 2), (1, 3), (1, 2), (0, 2)], "occurs twice|simple"),
        ([(0, 0), (1, 0), (float("nan"), 1)], "non-finite"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "shape"),
    ],
)
def test_normalize_rejects(vertices, match):
    with pytest.raises(InvalidInstanceError, match=match):
        normalize_polygon(vertices)


# ------------------------------------------------------------------ boundary order


def test_boundary_order_square():
    square = normalize_polygon([(0, 0), (4, 0), (4, 4), (0, 4)])
    pts = np.array([[2.0, -0.3], [4.3, 1.0], [-0.3, 3.0], [1.0, 4.3], [-0.2, -0.2]])
    t = boundary_parameter(pts, square)
    np.testing.assert_allclose(t, [2.0, 5.0, 13.0, 11.0, 0.0], atol=1e-12)
    coords, kind, index = boundary_order(square, pts)
    # vertex 0, the corner point (parameter 0, after the vertex), then by parameter
    assert list(zip(kind.tolist(), index.tolist(), strict=True)) == [
        (0, 0),
        (1, 4),
        (1, 0),
        (0, 1),
        (1, 1),
        (0, 2),
        (1, 3),
        (0, 3),
        (1, 2),
    ]
    np.testing.assert_array_equal(coords[1], pts[4, :2])


def test_polyline_length():
    assert polyline_length([[0, 0], [3, 4], [3, 5]]) == 6.0


# ------------------------------------------------------------------ the edge tree
# A segment tries the edges next to its start edge, then only those of the edge tree's
# boxes that come near it (and a pair of points at sight, when it clearly crosses an edge
# next to either end): the answers must be those of trying every edge, bit for bit.


@st.composite
def big_polyomino(draw):
    """An orthogonal polygon of up to 10 x 10 cells: dozens of edges, all the grazing cases."""
    size = draw(st.integers(4, 10))
    cells = draw(
        st.sets(
            st.tuples(st.integers(0, size - 1), st.integers(0, size - 1)),
            min_size=size,
            max_size=size * size,
        )
    )
    union = shapely.union_all([shapely.box(x, y, x + 1, y + 1) for x, y in cells])
    parts = getattr(union, "geoms", [union])
    return normalize_polygon(np.asarray(max(parts, key=lambda g: g.area).exterior.coords))


def assert_tree_is_scan(a, b, poly):
    from blabench.geometry import _grid_blocked

    np.testing.assert_array_equal(_grid_blocked(a, b, poly), _grid_blocked(a, b, poly, scan=True))
    i = np.arange(len(a)).repeat(len(b))
    j = np.tile(np.arange(len(b)), len(a))
    np.testing.assert_array_equal(
        segments_blocked(a[i], b[j], poly), segments_blocked(a[i], b[j], poly, _scan=True)
    )


@given(
    poly=st.one_of(big_polyomino(), lattice_star()),
    s=st.sampled_from([1.0, 1e6, 1e-3]),
    shift=st.sampled_from([0.0, 1e5]),
)
def test_edge_tree_answers_as_every_edge_on_lattices(poly, s, shift):
    pts = np.vstack([poly, _outside_lattice_points(poly)])
    if len(pts) > 250:
        pts = pts[np.random.default_rng(len(pts)).choice(len(pts), 250, replace=False)]
    poly, pts = poly * s + shift, pts * s + shift
    assert_tree_is_scan(pts, pts, poly)
    assert_tree_is_scan(pts, poly, poly)


@pytest.mark.parametrize("s", [1.0, 1e6, 1e-3])
@pytest.mark.parametrize("shape", ["random", "spiral", "comb", "castle", "ring", "slot"])
def test_edge_tree_answers_as_every_edge_on_generated_instances(shape, s):
    import blabench

    opts = {"vertices": 400} if shape == "random" else {}
    inst = blabench.generate(shape, robots=150, seed=2, **opts)
    v, r, t = inst.object * s, inst.robots[:, :2] * s, inst.tasks[:, :2] * s
    from blabench.geometry import _grid_blocked

    for a, b in ((r, t), (r, v), (t, v), (v, v), (t, t)):
        np.testing.assert_array_equal(_grid_blocked(a, b, v), _grid_blocked(a, b, v, scan=True))
    i, j = np.triu_indices(len(v), 1)
    np.testing.assert_array_equal(
        segments_blocked(v[i], v[j], v, start=i),
        segments_blocked(v[i], v[j], v, start=i, _scan=True),
    )


def test_visible_pairs_are_the_dense_matrix_in_rows(monkeypatch):
    import blabench
    from blabench import geometry
    from blabench.geometry import visible_pairs

    inst = blabench.generate("random", robots=300, seed=3, vertices=200)
    r, t, v = inst.robots[:, :2], inst.tasks[:, :2], inst.object
    dense = point_point_visibility(r, t, v)
    monkeypatch.setattr(geometry, "_ROWS_BYTES", 7 * len(t))  # blocks of 7 rows
    indptr, indices = visible_pairs(r, t, v)
    assert indptr.dtype == np.int64 and indices.dtype == np.int32
    rows = np.repeat(np.arange(len(r)), np.diff(indptr))
    got = np.zeros_like(dense)
    got[rows, indices] = True
    np.testing.assert_array_equal(got, dense)
    assert (np.diff(indices)[np.diff(rows) == 0] > 0).all()  # increasing within a row
