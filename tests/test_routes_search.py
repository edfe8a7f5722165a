"""The lazy route search round standing discs, held to the dense graph it replaced.

The oracle below is the dense implementation of ``DiscRoutes._chain`` and
``DiscRoutes._chain_avoiding`` as they were before the lazy search: every edge of
the graph (grown-object nodes in the ellipse, octagon corners round the avoided
discs) tested for clearance up front, then one Dijkstra from the goal.  The lazy
search must find routes of the same length on the same graph.  It shares with
the oracle only the leaf predicates (``_near``, ``DiscRoutes.clear``) and the
precomputed visibility of the grown object; the clearance of its routes is also
checked with shapely.
"""

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

import blabench
from blabench.generator import SHAPES
from blabench.geometry import point_point_visibility, segments_blocked
from blabench.motion import nearest_boundary
from blabench.routes import MARGIN, DiscRoutes, _from, _near, _polyline

REL = 1e-9


# ----------------------------------------------------------------------------- the oracle


def _dense_entry_edges(r, entry, which=None):
    nodes = r.nodes if which is None else r.nodes[which]
    pts = r.grown[nodes]
    sees = point_point_visibility(entry, pts, r.grown)[0]
    sees[sees] = r.clear(np.repeat(entry, int(sees.sum()), axis=0), pts[sees])
    return sees


def _dense_chain(r, entry, goal):
    pts = r.grown[r.nodes]
    sees = _dense_entry_edges(r, entry)
    total = np.where(sees, np.linalg.norm(pts - entry, axis=1) + r.dist[goal], np.inf)
    v = int(np.argmin(total)) if len(total) else 0
    if not len(total) or not np.isfinite(total[v]):
        return None
    chain = []
    while 0 <= v < r._k:
        chain.append(pts[v])
        v = int(r._pred[goal, v])
    return chain


def _dense_chain_avoiding(r, entry, goal, avoid, radius, longest):
    """The dense graph round the avoided discs and one Dijkstra (the code before the lazy one)."""
    exit_ = r._goal_portal[goal]
    if longest is None:
        free = _dense_chain(r, entry, goal)
        span = (
            np.linalg.norm(exit_ - entry[0])
            if free is None or not free
            else _polyline([entry[0], *free, exit_])
        )
    limit = 1.5 * span + 8 * r.radius if longest is None else longest

    def in_ellipse(q):
        return np.linalg.norm(q - entry[0], axis=1) + np.linalg.norm(q - exit_, axis=1) <= limit

    # the discs that reach into the ellipse (their centres in the one grown by 2 radius)
    reach = np.linalg.norm(avoid - entry[0], axis=1) + np.linalg.norm(avoid - exit_, axis=1)
    avoid_near = avoid[reach <= limit + 2 * radius]
    if not len(avoid_near):
        if longest is None:
            return free
        free = _dense_chain(r, entry, goal)  # none if it leaves the ellipse
        return None if free is None or _polyline([entry[0], *free, exit_]) > limit else free
    keep_nodes = np.flatnonzero(in_ellipse(r.grown[r.nodes]))
    entry_sees = _dense_entry_edges(r, entry, keep_nodes)
    k = len(keep_nodes)
    pts = r.grown[r.nodes[keep_nodes]]
    renumber = np.full(r._k, -1)
    renumber[keep_nodes] = np.arange(k)
    t = np.arange(8) * np.pi / 4 + np.pi / 8
    ring = radius * (1 + 1e-6) / np.cos(np.pi / 8) * np.c_[np.cos(t), np.sin(t)]
    corners = (avoid_near[:, None, :] + ring[None]).reshape(-1, 2)
    dist_obj, _ = nearest_boundary(np.ascontiguousarray(corners), r.polygon)
    inside = shapely.contains_xy(shapely.Polygon(r.polygon), corners[:, 0], corners[:, 1])
    fine = (dist_obj >= r.radius * (1 + 1e-9)) & ~inside
    fine &= ~_near(corners, corners, avoid_near, radius * (1 - 1e-9))
    corners = corners[fine & in_ellipse(corners)]
    nodes = np.vstack([pts, corners])
    n = len(nodes)
    if n == 0:
        return None
    i, j = np.nonzero(r._vis)
    w = np.linalg.norm(r.grown[r.nodes][i] - r.grown[r.nodes][j], axis=1)
    i, j = renumber[i], renumber[j]
    ok = (i >= 0) & (j >= 0)
    ok[ok] = ~_near(pts[i[ok]], pts[j[ok]], avoid_near, radius)
    a, b = np.nonzero(np.tri(n, n, -1, dtype=bool)[k:])
    a = a + k
    to_entry = np.linalg.norm(nodes - entry[0], axis=1)
    to_exit = np.linalg.norm(nodes - exit_, axis=1)
    hop = np.linalg.norm(nodes[a] - nodes[b], axis=1)
    fits = hop + np.minimum(to_entry[a] + to_exit[b], to_entry[b] + to_exit[a]) <= limit
    a, b = a[fits], b[fits]
    good = ~_near(nodes[a], nodes[b], avoid_near, radius)
    good[good] = r.clear(nodes[a[good]], nodes[b[good]])
    a, b = a[good], b[good]
    ends_ok = np.zeros(n, bool)
    mine = renumber[np.flatnonzero(r._goal_sees[goal])]
    ends_ok[mine[mine >= 0]] = True
    ends_ok[k:] = r.clear(np.repeat(exit_[None], n - k, axis=0), corners)
    ends_ok &= ~_near(np.repeat(exit_[None], n, axis=0), nodes, avoid_near, radius)
    goal_nodes = np.flatnonzero(ends_ok)
    rows = np.concatenate([i[ok], a, b, np.full(len(goal_nodes), n)])
    cols = np.concatenate([j[ok], b, a, goal_nodes])
    wts = np.concatenate(
        [
            w[ok],
            np.linalg.norm(nodes[a] - nodes[b], axis=1),
            np.linalg.norm(nodes[a] - nodes[b], axis=1),
            np.linalg.norm(nodes[goal_nodes] - exit_, axis=1),
        ]
    )
    graph = coo_array((wts, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    d, pr = dijkstra(graph, directed=True, indices=n, return_predecessors=True)
    sees = np.zeros(n, bool)
    sees[:k] = entry_sees
    sees[k:] = r.clear(np.repeat(entry, n - k, axis=0), corners)
    sees &= ~_near(
        np.repeat(entry, n, axis=0), nodes, avoid_near, _from(entry[0], avoid_near, radius)
    )
    total = np.where(sees, np.linalg.norm(nodes - entry, axis=1) + d[:n], np.inf)
    v = int(np.argmin(total))
    if not total[v] <= limit:
        return None  # none up to the bound long
    chain = []
    while 0 <= v < n:
        chain.append(nodes[v])
        v = int(pr[v])
    return chain


# ----------------------------------------------------------------------------- cases


_ROUTES: dict = {}


def _routes(shape, m, seed, layout):
    """A DiscRoutes (and its instance) per case, built once: hypothesis repeats cases."""
    key = (shape, m, seed, layout)
    if key not in _ROUTES:
        inst = blabench.generate(shape, robots=m, seed=seed, layout=layout)
        _ROUTES[key] = inst, DiscRoutes(inst.object, inst.tasks, inst.params.DR)
    return _ROUTES[key]


def _length(entry, chain, exit_):
    return _polyline([entry[0], *chain, exit_])


def _same(r, entry, goal, avoid, radius, longest):
    """The lazy and dense chains: both none, or routes of the same length; the lazy one."""
    lazy = r._chain_avoiding(entry, goal, avoid, radius, longest)
    dense = _dense_chain_avoiding(r, entry, goal, avoid, radius, longest)
    exit_ = r._goal_portal[goal]
    assert (lazy is None) == (dense is None)
    if lazy is not None:
        assert _length(entry, lazy, exit_) == pytest.approx(
            _length(entry, dense, exit_), rel=REL, abs=0
        )
    return lazy


def _check_clear(r, entry, goal, chain, avoid, radius, longest):
    """Each leg keeps a disc clear of the object and ``radius`` from every avoided disc.

    A leg from the entry keeps the entry's own clearance (:func:`_from`, from the
    discs that reach into the ellipse of routes up to the bound).  Checked with
    shapely, not the project's kernels.
    """
    exit_ = r._goal_portal[goal]
    points = np.array([entry[0], *chain, exit_])
    legs = [shapely.LineString(points[q : q + 2]) for q in range(len(points) - 1)]
    obj = shapely.Polygon(r.polygon)
    for leg in legs:
        if leg.length > 0:
            assert shapely.distance(leg, obj) >= r.radius * (1 - 1e-9)
    if not len(avoid):
        return
    centres = shapely.points(avoid)
    for q, leg in enumerate(legs):
        if q == 0 and longest is None:
            continue  # the entry's clearance is from the discs in the search's own bound
        if q == 0:
            reach = np.linalg.norm(avoid - entry[0], axis=1) + np.linalg.norm(avoid - exit_, axis=1)
            need = _from(entry[0], avoid[reach <= longest + 2 * radius], radius)
        else:
            need = radius
        assert shapely.distance(leg, centres).min() >= need * (1 - 1e-6)


@st.composite
def _cases(draw):
    shape = draw(st.sampled_from(sorted(SHAPES)))
    m = draw(st.sampled_from([10, 24, 43]))
    seed = draw(st.integers(0, 4))
    layout = draw(st.sampled_from(["around", "side"]))
    inst, r = _routes(shape, m, seed, layout)
    dr = inst.params.DR
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    # the entry: a robot, a task-point, or a point near the object (its portal if too near)
    kind = draw(st.sampled_from(["robot", "task", "point"]))
    if kind == "point":
        lo, hi = inst.object.min(axis=0) - 4 * dr, inst.object.max(axis=0) + 4 * dr
        p = rng.uniform(lo, hi)
        assume(shapely.distance(shapely.Polygon(inst.object), shapely.Point(p)) > dr)
    else:
        p = (inst.robots if kind == "robot" else inst.tasks)[rng.integers(m), :2]
    entry = r._portals(np.asarray(p, dtype=float).reshape(1, 2))
    goal = int(rng.integers(m))
    # the avoided discs: task-points (standing robots), and some points near the object
    taken = rng.random(m) < draw(st.sampled_from([0.1, 0.3, 0.6, 0.9]))
    taken[goal] = False
    avoid = inst.tasks[taken, :2]
    extra = draw(st.integers(0, 12))
    if extra:
        lo, hi = inst.object.min(axis=0) - 3 * dr, inst.object.max(axis=0) + 3 * dr
        pts = rng.uniform(lo, hi, size=(extra, 2))
        far = shapely.distance(shapely.Polygon(inst.object), shapely.points(pts)) > dr
        avoid = np.vstack([avoid, pts[far]])
    radius = draw(st.sampled_from([2 * dr * (1 + MARGIN), 2.1 * dr * (1 + 1e-6), 3 * dr]))
    if draw(st.booleans()):
        longest = None
    else:
        free = r.route(p, goal)
        base = _polyline(free) if free is not None else np.linalg.norm(p - inst.tasks[goal, :2])
        longest = float(base * draw(st.sampled_from([1.0, 1.2, 2.0, 4.0])) + 2 * dr)
    return r, entry, goal, np.ascontiguousarray(avoid, dtype=float), radius, longest


# ----------------------------------------------------------------------------- tests


@settings(max_examples=150)
@given(case=_cases())
def test_lazy_routes_round_discs_are_as_short_as_the_dense_graphs_and_clear(case):
    r, entry, goal, avoid, radius, longest = case
    chain = _same(r, entry, goal, avoid, radius, longest)
    if chain is not None:
        _check_clear(r, entry, goal, chain, avoid, radius, longest)


@settings(max_examples=60)
@given(
    shape=st.sampled_from(sorted(SHAPES)),
    seed=st.integers(0, 4),
    layout=st.sampled_from(["around", "side"]),
    which=st.integers(0, 10_000),
)
def test_free_chain_is_the_dense_ones(shape, seed, layout, which):
    inst, r = _routes(shape, 24, seed, layout)
    i, goal = which % 24, (which // 24) % 24
    entry = r._portals(inst.robots[i : i + 1, :2].astype(float))
    lazy, dense = r._chain(entry, goal), _dense_chain(r, entry, goal)
    assert (lazy is None) == (dense is None)
    if lazy is not None:
        np.testing.assert_array_equal(np.array(lazy).reshape(-1, 2), np.array(dense).reshape(-1, 2))


def test_no_route_up_to_the_bound_when_no_disc_reaches_its_ellipse():
    # Hypothesis found it: no avoided disc reaches the ellipse of routes up to the
    # bound, and the free route (2.28 long, bound 0.72) was returned though it leaves
    # the ellipse and passes 0.26 from a disc to be kept 0.30 from.
    inst, r = _routes("slot", 43, 4, "around")
    entry = np.array([[-1.44365361, -1.85418572]])
    avoid = np.array(
        [[-2.800001, 0.10536447], [-1.89008649, 1.45], [-1.150001, 0.47768124],
         [0.7382735, 1.41469236], [-2.67859488, -1.6595999]]
    )  # fmt: skip
    radius, longest = 2 * inst.params.DR * (1 + MARGIN), 0.7202318230898024
    free = r._chain(entry, 40)
    assert _length(entry, free, r._goal_portal[40]) > longest
    assert _same(r, entry, 40, avoid, radius, longest) is None
    # Without the bound the same discs leave the free route as it is, and it is clear.
    chain = _same(r, entry, 40, avoid, radius, None)
    _check_clear(r, entry, 40, chain, avoid, radius, None)


def test_many_standing_discs_on_one_side():
    """The benchmark's hard case: a side layout, most task-points taken, long detours."""
    inst, r = _routes("random", 43, 1, "side")
    dr = inst.params.DR
    avoid = np.ascontiguousarray(inst.tasks[5:, :2])
    for i in range(0, 43, 3):
        entry = r._portals(inst.robots[i : i + 1, :2].astype(float))
        for goal in (0, 2, 4):
            for longest in (None, 60 * dr):
                chain = _same(r, entry, goal, avoid, 2.1 * dr * (1 + 1e-6), longest)
                if chain is not None:
                    _check_clear(r, entry, goal, chain, avoid, 2.1 * dr * (1 + 1e-6), longest)


def test_a_mouth_sealed_by_a_disc_has_no_route_round_it():
    obj = [[-3, -1], [3, -1], [3, 1], [0.4, 1], [0.4, -0.5], [-0.4, -0.5], [-0.4, 1], [-3, 1]]
    inst = blabench.Instance(object=obj, robots=[[0, 3, 0]], tasks=[[0, -0.3, 0]], name="n")
    r = DiscRoutes(inst.object, inst.tasks, inst.params.DR)
    entry = r._portals(np.array([[0.0, 3.0]]))
    radius = 2 * r.radius * (1 + MARGIN)
    for longest in (None, 50.0):
        assert _same(r, entry, 0, np.array([[0.0, 0.9]]), radius, longest) is None
        assert _same(r, entry, 0, np.array([[2.0, 1.4]]), radius, longest) is not None


@settings(max_examples=40)
@given(
    shape=st.sampled_from(sorted(SHAPES)),
    layout=st.sampled_from(["around", "side"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_direct_view_is_segments_blocked(shape, layout, seed):
    """The route's direct leg is tested on the grown object's cached scene: the same answers."""
    inst, r = _routes(shape, 24, 1, layout)
    pts = np.vstack([inst.robots[:, :2], inst.tasks[:, :2], r._goal_portal, r.grown])
    rng = np.random.default_rng(seed)
    for _ in range(50):
        a, b = pts[rng.integers(len(pts))], pts[rng.integers(len(pts))]
        assert r._sees(a, b) == (not segments_blocked(a[None], b[None], r.grown)[0])
