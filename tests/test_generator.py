"""The generator: every shape and layout valid, deterministic, scaling, clear failures."""

import numpy as np
import pytest
import shapely
from scipy.spatial.distance import pdist

import blabench
from blabench import generator
from blabench.errors import InfeasibleError, InvalidInstanceError
from blabench.generator import LAYOUTS, SHAPES, generate


def check_independently(inst, band=(0.5, 3.0)):
    """Recompute the placement rules from the raw coordinates, without the Instance checks."""
    poly = shapely.Polygon(inst.object)
    dr = inst.params.DR
    assert poly.is_valid and poly.area > 0
    robots = shapely.points(inst.robots[:, :2])
    tasks = shapely.points(inst.tasks[:, :2])
    d_robot = shapely.distance(poly, robots)
    assert (d_robot >= band[0] - 1e-6).all() and (d_robot <= band[1] + 1e-6).all()
    assert (shapely.distance(poly, tasks) >= dr).all()
    if inst.m > 1:
        assert pdist(inst.robots[:, :2]).min() >= 2 * dr
        assert pdist(inst.tasks[:, :2]).min() >= 2 * dr
    assert np.isfinite(inst.robots).all() and np.isfinite(inst.tasks).all()


@pytest.mark.parametrize("m", [1, 23, 43, 200])
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shape", list(SHAPES))
def test_every_shape_layout_and_size_is_valid(shape, layout, m):
    inst = blabench.generate(shape, robots=m, seed=11, layout=layout)
    assert inst.m == m
    assert inst.name == f"{shape}-m{m}-s11" + ("-side" if layout == "side" else "")
    check_independently(inst)
    reloaded = blabench.Instance.from_dict(inst.to_dict())  # validates again
    assert reloaded.to_json() == inst.to_json()


@pytest.mark.parametrize("shape", list(SHAPES))
def test_same_seed_same_bytes_other_seed_differs(shape):
    a = blabench.generate(shape, robots=23, seed=5).to_json()
    b = blabench.generate(shape, robots=23, seed=5).to_json()
    c = blabench.generate(shape, robots=23, seed=6).to_json()
    assert a == b
    assert a != c


def test_side_layout_clusters_robots_on_one_side():
    around = blabench.generate("hook", robots=43, seed=2)
    side = blabench.generate("hook", robots=43, seed=2, layout="side", side=np.pi)
    centre = np.asarray(shapely.Polygon(side.object).centroid.coords[0])
    assert (side.robots[:, 0] < centre[0]).all()  # all on the left
    assert (around.robots[:, 0] < centre[0]).mean() < 0.8


def test_headings_transport_and_normal():
    inst = blabench.generate("convex", robots=10, seed=0, transport=0.5)
    np.testing.assert_array_equal(inst.tasks[:, 2], 0.5)
    inst = blabench.generate("convex", robots=10, seed=0, heading="normal")
    outward = np.arctan2(inst.tasks[:, 1], inst.tasks[:, 0])  # a centred regular polygon
    err = np.angle(np.exp(1j * (inst.tasks[:, 2] - outward)))
    assert np.abs(err).max() < np.pi / 8 + 1e-9  # within half a side of an octagon


def test_task_points_are_spaced_by_arc_length_on_the_offset_curve():
    inst = blabench.generate("convex", robots=20, seed=0, sides=40)
    r = np.hypot(inst.tasks[:, 0], inst.tasks[:, 1])
    np.testing.assert_allclose(r, r.mean(), rtol=5e-3)  # all on one offset circle
    gaps = np.diff(np.unwrap(np.arctan2(inst.tasks[:, 1], inst.tasks[:, 0])))
    np.testing.assert_allclose(np.abs(gaps), 2 * np.pi / 20, rtol=1e-2)


def test_tasks_enter_the_pockets():
    inst = blabench.generate("hook", robots=43, seed=0)
    poly = shapely.Polygon(inst.object)
    hull_only = shapely.difference(poly.convex_hull, poly)
    inside_hull = shapely.contains_xy(hull_only, inst.tasks[:, 0], inst.tasks[:, 1])
    assert inside_hull.sum() >= 5


def test_random_polygon_with_1000_vertices_and_2000_robots():
    inst = blabench.generate("random", robots=2000, seed=3, vertices=1000)
    assert inst.n_vertices >= 990  # collinear vertices, if any, are dropped
    check_independently(inst)
    poly = shapely.Polygon(inst.object)
    assert poly.convex_hull.area > 1.05 * poly.area  # not convex


def test_fixed_scale_too_small_fails_clearly():
    with pytest.raises(InfeasibleError, match=r"object too small for m=500.*room for at most"):
        blabench.generate("cross", robots=500, seed=0, scale=1.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"shape": "blob", "robots": 3}, "shape"),
        ({"shape": "comb", "robots": 0}, "robots"),
        ({"shape": "comb", "robots": 2.5}, "robots"),
        ({"shape": "comb", "robots": 3, "seed": -1}, "seed"),
        ({"shape": "comb", "robots": 3, "layout": "ring"}, "layout"),
        ({"shape": "comb", "robots": 3, "heading": "up"}, "heading"),
        ({"shape": "comb", "robots": 3, "vertices": 9}, "vertices"),
        ({"shape": "comb", "robots": 3, "band": (2.0, 1.0)}, "band"),
        ({"shape": "random", "robots": 3, "vertices": 2}, "vertices"),
        ({"shape": "fork", "robots": 3, "prongs": 1}, "prongs"),
        ({"shape": "ring", "robots": 3, "mouth": 3.0}, "mouth"),
        ({"shape": "slot", "robots": 3, "width": "narrow"}, "width"),
        ({"shape": "castle", "robots": 3, "posts": 0}, "posts"),
    ],
)
def test_bad_generator_arguments(kwargs, field):
    with pytest.raises(InvalidInstanceError) as info:
        blabench.generate(**kwargs)
    assert info.value.field == field
    assert str(info.value).startswith(field + ":")


@pytest.mark.parametrize("layout", ["around", "side"])
def test_robot_grid_in_blocks_is_the_grid_at_once(monkeypatch, layout):
    # the grid is made a block of rows at a time (memory ~m, not ~m^2): same robots
    whole = generate("spiral", robots=300, seed=4, layout=layout)
    monkeypatch.setattr(generator, "_GRID_BLOCK", 97)  # many blocks, not whole rows
    blocks = generate("spiral", robots=300, seed=4, layout=layout)
    np.testing.assert_array_equal(whole.robots, blocks.robots)
    np.testing.assert_array_equal(whole.tasks, blocks.tasks)


# ------------------------------------------------------------------ the hard shapes

HARD = ["slot", "fork", "teeth", "ring", "castle"]


def pockets(inst):
    """The parts of the convex hull the object leaves open: its slots, notches, pockets."""
    poly = shapely.Polygon(inst.object)
    return list(shapely.get_parts(shapely.difference(poly.convex_hull, poly)))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("m", [10, 23, 43, 80])
@pytest.mark.parametrize("shape", HARD)
def test_hard_shapes_are_valid_reachable_and_deterministic(shape, m, layout):
    for seed in (0, 1, 2):
        inst = generate(shape, robots=m, seed=seed, layout=layout)
        assert inst.m == m and shape in SHAPES and shape in generator.SHAPE_OPTIONS
        check_independently(inst)
        back = blabench.Instance.from_dict(inst.to_dict())  # validates, reachability too
        assert back.to_json() == inst.to_json()
        assert generate(shape, robots=m, seed=seed, layout=layout).to_json() == inst.to_json()
        poly = shapely.Polygon(inst.object)
        # every robot and task-point outside the holes of the object grown by DR
        grown = shapely.buffer(poly, 0.99 * inst.params.DR)
        for ring in grown.interiors:
            hole = shapely.Polygon(ring)
            assert not shapely.contains_xy(hole, *inst.robots[:, :2].T).any()
            assert not shapely.contains_xy(hole, *inst.tasks[:, :2].T).any()


def test_default_slot_is_the_narrowest_the_real_check_lets_task_points_line():
    from blabench.generator import _Fit, _place_tasks

    params, margin = blabench.Params(), 0.05
    w0 = generator.narrowest_slot(params.DR, margin)
    assert w0 == 0.725001  # 4 DR + 2.5 task_margin and a hair, for the paper's DR
    refused = {}
    for width in (w0, w0 * (1 - 1e-3)):
        poly = shapely.Polygon(
            SHAPES["slot"](None, _Fit(1.0, params.DR, margin), slots=3, width=width)
        )
        refused[width] = []
        for m in range(8, 50):
            try:
                _place_tasks(poly, m, params, margin, "transport", 0.0)
            except InfeasibleError as exc:
                assert "opposite walls" in str(exc)
                refused[width].append(m)
    assert refused[w0] == []
    assert len(refused[w0 * (1 - 1e-3)]) >= 5  # where task-points come level on the walls
    with pytest.raises(InfeasibleError, match="give at least 0.725001") as info:
        generate("slot", robots=23, seed=0, width=0.725)
    assert info.value.field == "width"
    generate("slot", robots=23, seed=0, width=0.39)  # below 2 (DR + margin): none enters


@pytest.mark.parametrize("m", [23, 80])
def test_slots_stay_narrowest_and_lined_on_both_walls_as_the_object_grows(m):
    inst = generate("slot", robots=m, seed=1)
    assert inst.meta["options"]["width"] == generator.narrowest_slot(0.15, 0.05)
    slots = pockets(inst)
    assert len(slots) == 2
    for slot in slots:
        x0, _, x1, _ = slot.bounds
        assert x1 - x0 == pytest.approx(0.725001, abs=1e-8)
        inside = inst.tasks[shapely.contains_xy(slot, *inst.tasks[:, :2].T)]
        left, right = inside[inside[:, 0] < (x0 + x1) / 2], inside[inside[:, 0] > (x0 + x1) / 2]
        assert len(left) >= 2 and len(right) >= 2
    assert m == 23 or inst.meta["options"]["scale"] > 2  # the block grew, not the slots
    assert generate("slot", robots=m, seed=1, width=None).to_json() == inst.to_json()


def test_castle_notches_seal_and_keep_their_width():
    dr, margin = 0.15, 0.05
    for m in (23, 80):
        inst = generate("castle", robots=m, seed=0)
        notch = inst.meta["options"]["notch"]
        assert notch == 5 * dr + 2.25 * margin
        # task-points on both walls, but two robots level on them leave no room for a disc
        assert generator.narrowest_slot(dr, margin) <= notch < 6 * dr + 2 * margin
        widths = sorted(round(p.bounds[2] - p.bounds[0], 6) for p in pockets(inst))
        assert widths.count(notch) == 2  # the notches between 3 posts; the rest overhangs
    t_shape = generate("castle", robots=10, seed=0, posts=1)
    assert t_shape.n_vertices == 8


def test_ring_is_lined_inside_through_its_mouth_or_closed_off():
    inst = generate("ring", robots=43, seed=0)
    inner = shapely.Point(0, 0).buffer(1.3 * inst.meta["options"]["scale"] - 0.1)
    assert shapely.contains_xy(inner, *inst.tasks[:, :2].T).sum() >= 8
    for seed in (0, 1, 2):
        for layout in LAYOUTS:
            shut = generate("ring", robots=23, seed=seed, mouth=0.2, layout=layout)
            assert shut.meta["options"]["scale"] == 1.0  # a mouth narrower than 2 DR
            assert not shapely.contains_xy(inner, *shut.tasks[:, :2].T).any()
            assert not shapely.contains_xy(inner, *shut.robots[:, :2].T).any()


def test_fork_prongs_and_teeth_of_unequal_depth():
    for prongs in (2, 5):
        assert generate("fork", robots=10, seed=0, prongs=prongs).n_vertices == 4 * prongs + 4
    a = SHAPES["teeth"](np.random.default_rng(0), teeth=6)
    heights = np.unique(a[:, 1].round(9))
    assert len(heights) >= 1 + 1 + 6  # the bottom, the gaps' floor and six tooth tops
    b = SHAPES["teeth"](np.random.default_rng(0), teeth=6)
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------ speed at huge m, same bytes


@pytest.mark.parametrize("shape", ["random", "spiral", "comb", "ring", "castle", "star"])
def test_points_along_are_shapelys_interpolation(shape):
    # GEOS's interpolation, found by a binary search on the summed lengths: the same numbers
    # (for arc lengths >= 0, all the generator asks for; GEOS counts negative ones from the end)
    rng = np.random.default_rng(len(shape))
    inst = generate(shape, robots=30, seed=1)
    poly = shapely.Polygon(inst.object)
    for offset in (0.2, 0.35, 3.1):
        ring = shapely.buffer(poly, offset, quad_segs=16).exterior
        xy = shapely.get_coordinates(ring)
        d = np.diff(xy, axis=0)
        cum = np.cumsum(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]))
        m = int(rng.integers(1, 3000))
        s = np.r_[
            (np.arange(m) + 0.5) * ring.length / m,
            0.0,
            -0.0,
            ring.length,
            2 * ring.length,
            rng.uniform(0, ring.length, 50),
            cum,
            np.nextafter(cum, 0),
            np.nextafter(cum, np.inf),
        ]
        want = shapely.get_coordinates(shapely.line_interpolate_point(ring, s))
        np.testing.assert_array_equal(generator._points_along(ring, s), want)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shape", ["random", "spiral", "ring", "slot"])
def test_robot_grid_tested_by_tiles_keeps_the_same_robots(monkeypatch, shape, layout):
    # only the points of tiles that meet the band are tested: the robots of testing them all
    kw = {"robots": 400, "seed": 5, "layout": layout, "heading": "normal"}
    tiled = generate(shape, **kw)

    def every_tile(region, xs, ys, grow):
        size = generator._TILES[-1]
        return np.ones((-(-len(ys) // size), -(-len(xs) // size)), dtype=bool)

    monkeypatch.setattr(generator, "_tiles_near", every_tile)
    assert generate(shape, **kw).to_json() == tiled.to_json()
    monkeypatch.setattr(generator, "_GRID_BLOCK", 97)  # and in blocks not a tile high
    assert generate(shape, **kw).to_json() == tiled.to_json()
