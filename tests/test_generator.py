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
