"""Path cost matrices: every exact method equals csgraph Dijkstra; every path checks out."""

import dataclasses
import io

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

import blabench
import solvers
from blabench.errors import CacheError, InvalidInstanceError
from blabench.generator import LAYOUTS, SHAPES
from blabench.validate import path_problems
from blabench.visgraph import load_graph, save_graph, visibility_graph

EXACT = ["two-direction", "visibility-dijkstra"]
REFERENCE = "csgraph-dijkstra"

C1 = {
    "V": [(0.81, 0.10), (0.06, 0.85), (-0.93, -0.03), (-0.44, -0.06), (0.79, -0.20)],
    "R": (0.23, -0.50),
    "wrong": 2.5762,
    "right": 1.9966,
}
C2 = {
    "V": [(-0.77, 0.32), (-0.27, -0.44), (0.16, -0.65), (0.15, -0.50), (0.81, -0.52)],
    "R": (0.73, -0.36),
    "wrong": 2.5567,
    "right": 1.3203,
}


def fixture_instance(case, task):
    return blabench.Instance(
        object=np.array(case["V"]),
        robots=np.array([[*case["R"], 0.0]]),
        tasks=np.array([[*task, 0.0]]),
        params=blabench.Params(DR=0.01),
    )


def vertex_lengths_reference(inst):
    """Robot → vertex shortest lengths by scipy over the raw visibility matrices."""
    g = visibility_graph(inst)
    n = g.n
    w = np.zeros((n + 1, n + 1))
    w[:n, :n] = np.where(np.isfinite(g.vv), g.vv, 0)
    w[n, :n] = np.where(np.isfinite(g.rv[0]), g.rv[0], 0)
    return dijkstra(w, directed=True, indices=n)[:n]


@pytest.mark.parametrize("case", [C1, C2], ids=["C1", "C2"])
def test_fixture_vertex_lengths(case):
    inst = fixture_instance(case, (3.0, 3.0))
    graph = visibility_graph(inst)
    truth = vertex_lengths_reference(inst)
    assert truth[1] == pytest.approx(case["right"], abs=1e-4)
    for variant, expect in [("exact", case["right"]), ("literal", case["wrong"])]:
        solver = solvers.get("paths", f"two-direction[variant={variant}]")
        solver.prepare(inst, graph)
        dist, _ = solver.boundary_lengths()
        assert dist[0, 1] == pytest.approx(expect, abs=1e-4), variant
    np.testing.assert_allclose(dist[0, [0, 2, 3, 4]], truth[[0, 2, 3, 4]], rtol=1e-12)


@pytest.mark.parametrize("case", [C1, C2], ids=["C1", "C2"])
def test_fixture_pcm_exact_right(case):
    v = np.array(case["V"])
    k = 1  # a task-point just outside V1, on its outward bisector
    out = 2 * v[k] - (v[k - 1] + v[k + 1]) / 2
    task = v[k] + 0.02 * (out - v[k]) / np.linalg.norm(out - v[k])
    inst = fixture_instance(case, task)
    ref = solvers.path_costs(inst, REFERENCE).lengths
    assert solvers.path_costs(inst, "two-direction").lengths == pytest.approx(ref, abs=1e-12)


@pytest.mark.parametrize("variant", ["literal", "paper-order"])
def test_inexact_variants_err_on_generated_instances(variant):
    inst = blabench.generate("spiral", robots=43, seed=1, layout="side")
    ref = solvers.path_costs(inst, REFERENCE).lengths
    got = solvers.path_costs(inst, f"two-direction[variant={variant}]").lengths
    assert (got > ref + 1e-6).sum() >= 5


def assert_matches_reference(inst, methods=EXACT, atol=1e-9):
    graph = visibility_graph(inst)
    ref = solvers.path_costs(inst, REFERENCE, graph=graph)
    assert np.isfinite(ref.lengths).all()
    assert not path_problems(inst, ref)
    for method in methods:
        pc = solvers.path_costs(inst, method, graph=graph)
        np.testing.assert_allclose(pc.lengths, ref.lengths, rtol=0, atol=atol, err_msg=method)
        problems = path_problems(inst, pc)
        assert not problems, (method, problems[:5])
    return ref


@pytest.mark.parametrize("m", [1, 5, 23, 43])
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shape", list(SHAPES))
def test_exact_methods_on_generator_instances(shape, layout, m):
    inst = blabench.generate(shape, robots=m, seed=m, layout=layout)
    ref = assert_matches_reference(inst)
    euclid = np.linalg.norm(inst.robots[:, None, :2] - inst.tasks[None, :, :2], axis=-1)
    assert (ref.lengths >= euclid - 1e-12).all()


def scaled(inst, s):
    """The same instance with every length times ``s``."""
    p = inst.params
    return blabench.Instance(
        object=inst.object * s,
        robots=np.c_[inst.robots[:, :2] * s, inst.robots[:, 2]],
        tasks=np.c_[inst.tasks[:, :2] * s, inst.tasks[:, 2]],
        params=dataclasses.replace(p, DR=p.DR * s, SR=p.SR * s, DS=p.DS * s),
    )


def all_vertex_lengths_reference(graph):
    """Robot -> vertex shortest lengths (m, n), every vertex a bend point: scipy on vv and rv."""
    n, m = graph.n, graph.m
    w = np.zeros((n + m, n + m))
    w[:n, :n] = np.where(np.isfinite(graph.vv), graph.vv, 0)
    w[n:, :n] = np.where(np.isfinite(graph.rv), graph.rv, 0)
    return dijkstra(csr_array(w), directed=True, indices=np.arange(n, n + m))[:, :n]


def assert_gap_search_exact(inst, rtol=1e-12, check_paths=True):
    """two-direction's lengths to every vertex and every task-point are csgraph's.

    The gap-by-gap search trusts two claims (``solvers/paths/two_direction.py``): a gap's
    shortest paths bend only at its own points or on settled paths, and none bends at a
    concave vertex.  Vertex lengths check them where task lengths could hide a miss.
    """
    graph = visibility_graph(inst)
    solver = solvers.get("paths", "two-direction")
    solver.prepare(inst, graph)
    dist, _ = solver.boundary_lengths()
    np.testing.assert_allclose(dist, all_vertex_lengths_reference(graph), rtol=rtol, atol=0)
    ref = solvers.path_costs(inst, REFERENCE, graph=graph)
    pc = solvers.path_costs(inst, "two-direction", graph=graph)
    np.testing.assert_allclose(pc.lengths, ref.lengths, rtol=rtol, atol=0)
    if check_paths:
        assert not path_problems(inst, pc)


# Scaled, only the lengths are compared: shapely, which path_problems asks whether a segment
# enters the object, finds grazing segments of a lattice instance scaled by 1e-3 entering
# (the scaled coordinates are no longer exactly collinear), csgraph's as often as ours.
@pytest.mark.parametrize("s", [1.0, 1e6, 1e-3], ids=["x1", "x1e6", "x1e-3"])
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("vertices", [200, 1000])
def test_gap_search_on_large_random_objects(vertices, layout, s):
    inst = blabench.generate("random", robots=30, seed=vertices, layout=layout, vertices=vertices)
    assert_gap_search_exact(scaled(inst, s), check_paths=s == 1)


@settings(max_examples=60)
@given(
    shape=st.sampled_from(sorted(SHAPES)),
    layout=st.sampled_from(LAYOUTS),
    m=st.integers(1, 30),
    seed=st.integers(0, 2**16),
    s=st.sampled_from([1.0, 1e6, 1e-3]),
)
def test_gap_search_on_generated_instances(shape, layout, m, seed, s):
    inst = blabench.generate(shape, robots=m, seed=seed, layout=layout)
    assert_gap_search_exact(scaled(inst, s), check_paths=s == 1)


# ------------------------------------------------------------------ hypothesis instances


def _outside_points(poly, rng, k, dr, near):
    """k points outside the polygon with disc clearance, some deep in pockets (near=True)."""
    shape = shapely.Polygon(poly)
    if near:
        ring = shapely.buffer(shape, dr * rng.uniform(1.05, 2.0), quad_segs=4).exterior
        cand = shapely.get_coordinates(
            shapely.line_interpolate_point(ring, rng.uniform(0, ring.length, 4 * k))
        )
    else:
        lo, hi = poly.min(axis=0) - 1.5, poly.max(axis=0) + 1.5
        cand = rng.uniform(lo, hi, (20 * k, 2))
    ok = shapely.distance(shape, shapely.points(cand)) >= dr * 1.001
    chosen = []
    for p in cand[ok]:
        if all(np.hypot(*(p - q)) >= 2 * dr * 1.001 for q in chosen):
            chosen.append(p)
        if len(chosen) == k:
            break
    return np.array(chosen).reshape(-1, 2)


def _lattice_points(poly, rng, k, dr):
    """Points on the 0.5-lattice outside the polygon: collinear with edges, grazing vertices."""
    lo, hi = np.floor(poly.min(axis=0)) - 1, np.ceil(poly.max(axis=0)) + 1
    g = np.array(
        [
            (x, y)
            for x in np.arange(lo[0], hi[0] + 0.25, 0.5)
            for y in np.arange(lo[1], hi[1] + 0.25, 0.5)
        ]
    )
    g = g[shapely.distance(shapely.Polygon(poly), shapely.points(g)) >= dr]
    return g[rng.permutation(len(g))[:k]]


@st.composite
def random_instances(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["swirl", "polyomino", "comb-like"]))
    dr = 0.05
    if kind == "swirl":
        poly = SHAPES["random"](rng, vertices=draw(st.integers(6, 40)))
    elif kind == "polyomino":
        size = draw(st.integers(2, 5))
        cells = [(x, y) for x in range(size) for y in range(size) if rng.random() < 0.6]
        union = shapely.union_all([shapely.box(x, y, x + 1, y + 1) for x, y in cells or [(0, 0)]])
        part = max(getattr(union, "geoms", [union]), key=lambda p: p.area)
        poly = np.asarray(part.exterior.coords)[:-1]
    else:
        poly = SHAPES["comb"](rng, teeth=draw(st.integers(2, 5)))
    try:
        poly = blabench.geometry.normalize_polygon(poly)
    except InvalidInstanceError:
        poly = blabench.geometry.normalize_polygon([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)])
    m = draw(st.integers(1, 6))
    if kind == "polyomino":
        robots = _lattice_points(poly, rng, m, dr)
        tasks = _lattice_points(poly, rng, m, dr)
    else:
        robots = _outside_points(poly, rng, m, dr, near=draw(st.booleans()))
        tasks = _outside_points(poly, rng, m, dr, near=True)
    m = min(len(robots), len(tasks))
    if m == 0:
        robots, tasks, m = np.array([[-5.0, -5.0]]), np.array([[5.0, 5.0]]), 1
    return blabench.Instance(
        object=poly,
        robots=np.c_[robots[:m], np.zeros(m)],
        tasks=np.c_[tasks[:m], np.zeros(m)],
        params=blabench.Params(DR=dr),
    )


@settings(max_examples=300)
@given(inst=random_instances())
def test_exact_methods_on_random_instances(inst):
    assert_matches_reference(inst)
    assert_gap_search_exact(inst)


@settings(max_examples=100)
@given(inst=random_instances(), s=st.sampled_from([1e6, 1e-3]))
def test_gap_search_on_scaled_random_instances(inst, s):
    assert_gap_search_exact(scaled(inst, s), check_paths=False)


@settings(max_examples=100)
@given(inst=random_instances())
def test_saved_visibility_graph_loads_bit_for_bit(inst):
    built = visibility_graph(inst)
    f = io.BytesIO()
    save_graph(built, f)
    f.seek(0)
    loaded = load_graph(f, inst)
    for k in ("vertices", "robots", "tasks", "vv", "rv", "tv", "rt"):
        np.testing.assert_array_equal(getattr(loaded, k), getattr(built, k), err_msg=k)
    assert loaded.build_s == built.build_s


def test_a_saved_graph_of_another_instance_is_refused(tmp_path):
    path = tmp_path / "hook.npz"
    save_graph(visibility_graph(blabench.generate("hook", robots=5, seed=1)), path)
    comb = blabench.generate("comb", robots=6, seed=1)
    with pytest.raises(CacheError, match=r"hook.npz: digest: saved for another instance"):
        load_graph(path, comb)
    # the same m and shape: only the digest tells them apart
    other = blabench.generate("hook", robots=5, seed=2)
    with pytest.raises(CacheError, match=r"digest: saved for another instance"):
        load_graph(path, other)


def test_a_saved_graph_of_the_wrong_shape_is_refused(tmp_path):
    inst = blabench.generate("hook", robots=5, seed=1)
    g = visibility_graph(inst)
    path = tmp_path / "g.npz"
    np.savez(
        path,
        build_s=0.0,
        digest=np.str_(inst.digest),
        vv=np.zeros((2, 1), np.uint8),
        **{k: np.packbits(np.isfinite(getattr(g, k)), axis=1) for k in ("rv", "tv", "rt")},
    )
    with pytest.raises(CacheError, match=r"vv: shape \(2, 1\) is not that of"):
        load_graph(path, inst)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "no digest", "pickle"])
def test_a_damaged_graph_file_is_a_cache_error(tmp_path, damage):
    inst = blabench.generate("hook", robots=5, seed=1)
    path = tmp_path / "g.npz"
    save_graph(visibility_graph(inst), path)
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "no digest":  # saved by an older blabench
        np.savez(path, build_s=0.0, vv=np.zeros((1, 1), np.uint8))
    else:
        np.savez(path, build_s=0.0, digest=np.array([{"x": 1}], dtype=object))
    with pytest.raises(CacheError, match=r"g.npz: graph: not a saved visibility graph"):
        load_graph(path, inst)


@pytest.mark.parametrize("method", [REFERENCE, "two-direction", "visibility-dijkstra"])
def test_a_graph_of_another_instance_is_refused_by_the_path_solvers(method):
    a = blabench.generate("comb", robots=6, seed=1)
    b = blabench.generate("comb", robots=6, seed=2)  # the same m: shapes agree
    with pytest.raises(InvalidInstanceError, match=r"graph: was built for another instance"):
        solvers.path_costs(a, method, graph=visibility_graph(b))
    pc = solvers.path_costs(a, method, graph=visibility_graph(a))
    assert pc.digest == a.digest


# ------------------------------------------------------------------ variants and peers


def test_paper_order_variant_is_reported_and_never_shorter():
    inst = blabench.generate("hook", robots=23, seed=1)
    ref = solvers.path_costs(inst, REFERENCE).lengths
    for variant in ("literal", "paper-order"):
        pc = solvers.path_costs(inst, f"two-direction[variant={variant}]")
        assert pc.method == f"two-direction[variant={variant}]"
        # A feasible path is never shorter than the shortest one.
        assert (pc.lengths >= ref - 1e-9).all()
        assert not path_problems(inst, pc, bends_at_vertices=variant == "literal")


@pytest.mark.parametrize("peer", ["extremitypathfinder", "pyvisgraph"])
@pytest.mark.parametrize("shape", list(SHAPES))
def test_peers_agree(peer, shape):
    info = {r.name: r for r in solvers.available("paths")}[peer]
    if not info.available:
        pytest.skip(f"{peer} is not installed here: {info.reason}")
    inst = blabench.generate(shape, robots=5, seed=2, layout="side")
    ref = solvers.path_costs(inst, REFERENCE)
    pc = solvers.path_costs(inst, peer)
    np.testing.assert_allclose(pc.lengths, ref.lengths, rtol=0, atol=1e-6)
    assert not path_problems(inst, pc, rtol=1e-6)
