"""Disc routes and the attractive segment, checked against shapely and the point paths."""

import functools
import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import blabench
import solvers
from blabench.generator import SHAPES
from blabench.routes import DiscRoutes
from solvers.motion.moment import attractive_points

TOL = 1e-9


def _length(route):
    return float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())


def _clearance(route, polygon):
    return float(shapely.distance(shapely.LineString(route), shapely.Polygon(polygon)))


@settings(max_examples=40)
@given(
    shape=st.sampled_from(sorted(SHAPES)),
    m=st.integers(2, 12),
    seed=st.integers(0, 50),
    side=st.booleans(),
)
def test_routes_keep_a_disc_clear_and_are_no_shorter_than_point_paths(shape, m, seed, side):
    inst = blabench.generate(shape, robots=m, seed=seed, layout="side" if side else "around")
    dr = inst.params.DR
    routes = DiscRoutes(inst.object, inst.tasks, dr)
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    for i in range(m):
        j = (i * 7 + seed) % m
        route = routes.route(inst.robots[i], j)
        assert route is not None
        np.testing.assert_array_equal(route[0], inst.robots[i, :2])
        np.testing.assert_array_equal(route[-1], inst.tasks[j, :2])
        # shapely's own distance, not the project's kernels
        assert _clearance(route, inst.object) >= dr * (1 - TOL)
        # a disc route is a point path too, so it is no shorter than the shortest one
        assert _length(route) >= pc.lengths[i, j] * (1 - 1e-9)


@settings(max_examples=25)
@given(shape=st.sampled_from(["comb", "hook", "castle", "slot", "star"]), seed=st.integers(0, 30))
def test_routes_round_standing_discs_pass_two_radii_clear(shape, seed):
    inst = blabench.generate(shape, robots=10, seed=seed)
    dr = inst.params.DR
    routes = DiscRoutes(inst.object, inst.tasks, dr)
    standing = inst.tasks[1:6, :2]  # five robots already on their points
    route = routes.route(inst.robots[0], 0, avoid=standing)
    if route is None:
        return  # sealed: no way round; test_sealed_is_none checks the other side
    line = shapely.LineString(route)
    assert shapely.distance(line, shapely.points(standing)).min() >= 2 * dr * (1 - 1e-6)
    assert _clearance(route, inst.object) >= dr * (1 - TOL)
    assert _length(route) >= _length(routes.route(inst.robots[0], 0)) * (1 - 1e-9)


def test_sealed_mouth_has_no_route_and_an_open_one_has():
    # a notch whose mouth a standing disc closes
    obj = [[-3, -1], [3, -1], [3, 1], [0.4, 1], [0.4, -0.5], [-0.4, -0.5], [-0.4, 1], [-3, 1]]
    inst = blabench.Instance(object=obj, robots=[[0, 3, 0]], tasks=[[0, -0.3, 0]], name="n")
    routes = DiscRoutes(inst.object, inst.tasks, inst.params.DR)
    assert routes.route([0, 3], 0) is not None
    assert routes.route([0, 3], 0, avoid=np.array([[0.0, 0.9]])) is None
    assert routes.route([0, 3], 0, avoid=np.array([[2.0, 1.4]])) is not None


def test_route_lengths_scale_with_units():
    inst = blabench.generate("castle", robots=8, seed=2)
    base = DiscRoutes(inst.object, inst.tasks, inst.params.DR)
    for s in (1e-3, 1e5):
        scaled = DiscRoutes(inst.object * s, inst.tasks * [s, s, 1], inst.params.DR * s)
        for i in range(8):
            a = _length(base.route(inst.robots[i], i))
            b = _length(scaled.route(inst.robots[i] * [s, s, 1], i))
            assert b == pytest.approx(a * s, rel=1e-6)


@settings(max_examples=30)
@given(shape=st.sampled_from(sorted(SHAPES)), seed=st.integers(0, 40), steps=st.integers(0, 30))
def test_attractive_points_are_in_view_and_on_the_route_side(shape, seed, steps):
    """The choice made where the paper is silent: the attractive point is one the disc can
    slide to from the robot and from A_st, and from which it can go on along its route."""
    inst = blabench.generate(shape, robots=8, seed=seed)
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    a = solvers.assign(pc.lengths, "bottleneck-linear")
    sim = blabench.simulate(inst, a, pc, max_steps=steps + 1)
    p = inst.params
    from blabench.world import World

    world = World(inst, a.task_of, pc.lengths, 10)
    world.pos = sim.poses[-1, :, :2].copy()
    for i in range(inst.m):
        world._plan(i)
    before = world.pos.copy()
    at = attractive_points(
        world.pos,
        before,
        np.ascontiguousarray(world.waypoint),
        np.ascontiguousarray(world.next_waypoint()),
        world.cur == world.last,
        p.lambda_a * p.DS,
        p.delta_theta,
        world.polygon,
        p.DR * (1 + 1e-6),
    )
    poly = shapely.Polygon(inst.object)
    for i in range(inst.m):
        for a_, b_ in (
            (world.pos[i], at[i]),
            (world.waypoint[i], at[i]),
            (at[i], world.next_waypoint()[i]),
        ):
            if np.array_equal(a_, b_):
                continue
            seg = shapely.LineString([a_, b_])
            assert shapely.distance(seg, poly) >= p.DR * (1 - 1e-6) or np.array_equal(
                at[i], world.waypoint[i]
            )
        assert np.linalg.norm(at[i] - world.waypoint[i]) <= p.lambda_a * p.DS * (1 + 1e-12)
    assert math.isfinite(float(at.sum()))


@settings(max_examples=60, deadline=None)
@given(
    half=st.floats(0.25, 1.0),  # the notch's half-angle, radians
    depth=st.floats(0.0, 1.0),  # where in the band a disc fits but the grown object covers
    across=st.floats(-1.0, 1.0),
)
def test_a_disc_deep_in_a_narrow_corner_has_a_fine_route_out(half, depth, across):
    # A V notch cut into a block: deep in it a disc still fits (DR from both walls)
    # but lies inside the fine router's grown object.  Its portal must be a point
    # just outside the grown object, not a push off the nearest wall into the other
    # one's margin (from there no route led out, and the robot stalled).
    dr, top = 0.15, 2.0
    w = top * math.tan(half)
    obj = [[-4, -2], [4, -2], [4, top], [w, top], [0, 0], [-w, top], [-4, top]]
    inst = blabench.Instance(object=obj, robots=[[0, 3, 0]], tasks=[[0, 3, 0]], name="v")
    routes = DiscRoutes(inst.object, inst.tasks, dr, fine=True)
    y_fit = dr / math.sin(half)  # on the bisector, DR from both walls
    y = y_fit + depth * (routes.offset / math.sin(half) - y_fit)
    start = np.array([across * (y * math.sin(half) - dr) / math.cos(half) * 0.99, y])
    assert shapely.distance(shapely.Polygon(obj), shapely.Point(start)) >= dr * (1 - 1e-9)
    portal = routes._portals(start[None])[0]
    assert shapely.distance(shapely.Polygon(obj), shapely.Point(portal)) >= routes.offset * (
        1 - 1e-9
    )
    route = routes.route(start, 0)
    assert route is not None
    np.testing.assert_array_equal(route[0], start)
    assert _clearance(route, obj) >= dr * (1 - 1e-6)


@settings(max_examples=60, deadline=None)
@given(
    width=st.floats(2.0001, 2.0059),  # in DR: a disc fits, the fine grown object fills it
    depth=st.floats(0.5, 3.0),
    where=st.floats(0.0, 1.0),  # how deep in the slot the point lies
    below=st.floats(0.1, 1.5),  # how much block lies under the slot's end
)
def test_a_point_in_a_slot_the_grown_object_fills_has_a_route_by_the_mouth(
    width, depth, where, below
):
    # A dead-end slot a hair wider than a disc: the fine grown object (1.003 DR)
    # fills it.  The nearest point outside that object can lie behind the slot's
    # end, under the block; the portal must be one the point sees with a disc's
    # clearance (at the mouth), or the last leg runs through the object.
    dr = 0.15
    h = width * dr / 2
    bottom = -depth - below
    obj = [[-2, bottom], [2, bottom], [2, 0], [h, 0], [h, -depth], [-h, -depth], [-h, 0], [-2, 0]]
    y = -depth + dr * (1 + 1e-9) + where * (depth - 2 * dr)
    inside, outside = [0.0, y], [0.0, 1.0]
    routes = DiscRoutes(np.array(obj, float), np.array([inside, outside]), dr, fine=True)
    for start, goal in ((outside, 0), (inside, 1)):  # in, and out
        route = routes.route(np.array(start), goal)
        assert route is not None
        np.testing.assert_array_equal(route[[0, -1]], [start, routes.goals[goal]])
        assert _clearance(route, obj) >= dr * (1 - 1e-6)


def _ring_with_a_mouth(width, dr=0.15):
    """A ring (radii 2 and 2.6) whose only mouth, on the +x axis, is ``width`` DR wide."""
    ring = (
        shapely.Point(0, 0)
        .buffer(2.6, quad_segs=16)
        .difference(shapely.Point(0, 0).buffer(2.0, quad_segs=16))
    )
    obj = ring.difference(shapely.box(1.5, -width * dr / 2, 3, width * dr / 2))
    return np.asarray(shapely.Polygon(obj.exterior).exterior.coords)[:-1]


@settings(max_examples=60, deadline=None)
@given(x=st.floats(1.80, 2.05), y=st.floats(-0.02, 0.02))
def test_a_point_in_a_hole_of_the_grown_object_gets_no_route_through_a_wall(x, y):
    # Inside the ring, by its 2.003 DR mouth, which the fine router's grown object
    # closes: the ring's inside is a hole of it.  The nearest point outside it was
    # beyond the mouth, behind its wall, and the fine router's route from there ran
    # through the wall.  It must find none (the tight router finds one) or a clear one.
    dr = 0.15
    obj, fine, tight = _ring_routes(dr)
    start = np.array([x, y])
    assume(shapely.distance(shapely.Polygon(obj), shapely.Point(start)) >= dr * (1 + 1e-6))
    route = fine.route(start, 0)
    assert route is None or _clearance(route, obj) >= dr * (1 - 1e-6)
    route = tight.route(start, 0)
    assert route is not None and _clearance(route, obj) >= dr * (1 - 1e-6)


@functools.cache
def _ring_routes(dr):
    """The 2.003 DR ring and its fine and tight routers to a goal outside (built once)."""
    obj = _ring_with_a_mouth(2.003, dr)
    goal = np.array([[0.0, 3.5]])
    return obj, DiscRoutes(obj, goal, dr, fine=True), DiscRoutes(obj, goal, dr, tight=True)


@settings(max_examples=30, deadline=None)
@given(width=st.floats(2.0001, 2.0059), y=st.floats(-1.0, 1.0))
def test_the_tight_router_enters_a_square_ring_through_a_mouth_down_to_2_0001_dr(width, y):
    # A square ring whose only mouth, a straight channel, is a ten-thousandth of DR
    # wider than a disc or more: the tight router's grown object keeps it open, and
    # its routes in and out keep a disc clear.
    dr = 0.15
    h = width * dr / 2
    ring = shapely.box(-2, -2, 2, 2).difference(shapely.box(-1.5, -1.5, 1.5, 1.5))
    obj = ring.difference(shapely.box(1.4, -h, 2.1, h))
    obj = np.asarray(shapely.Polygon(obj.exterior).exterior.coords)[:-1]
    inside, outside = np.array([-1.0, y]), np.array([0.0, 3.0])
    routes = DiscRoutes(obj, np.array([inside, outside]), dr, tight=True)
    for start, goal in ((outside, 0), (inside, 1)):
        route = routes.route(start, goal)
        assert route is not None
        assert _clearance(route, obj) >= dr * (1 - 1e-6)


def test_a_ring_entered_through_a_mouth_under_the_fine_margin_has_a_tight_route_in():
    # A ring whose only mouth is 2.003 DR wide: the fine router's grown object (1.003 DR)
    # closes it, so the ring's inside is a hole of it, and a point there with no
    # straight view out through the mouth has no route; the tight router's (1.00003 DR)
    # keeps the mouth open, and its route keeps a disc clear.
    dr = 0.15
    obj = _ring_with_a_mouth(2.003, dr)
    inside, outside = [0.0, -1.4], [0.0, 3.5]
    for tight, reached in ((False, False), (True, True)):
        routes = DiscRoutes(obj, np.array([inside]), dr, fine=True, tight=tight)
        route = routes.route(np.array(outside), 0)
        assert (route is not None) == reached
    assert _clearance(route, obj) >= dr * (1 - 1e-6)
    np.testing.assert_array_equal(route[[0, -1]], [outside, inside])


@functools.cache
def _ring_points_and_routers(mouth, dr=0.15):
    """Points inside a ring with a ``mouth`` DR wide, and the tight router's routes to them."""
    obj = _ring_with_a_mouth(mouth, dr)
    r, t = np.meshgrid(np.linspace(0.2, 2.0 - dr * 1.01, 6), np.linspace(-np.pi, np.pi, 13))
    inside = np.c_[(r * np.cos(t)).ravel(), (r * np.sin(t)).ravel()]
    inside = np.vstack([inside, [[1.0, 0.0], [1.9, 0.01], [1.5, -0.4]]])  # on, near the mouth
    room = shapely.distance(shapely.Polygon(obj), shapely.points(inside)) >= dr * (1 + 1e-6)
    inside = inside[room]  # a disc there clears the ring's chords
    return obj, inside, DiscRoutes(obj, inside, dr, tight=True)


@pytest.mark.parametrize("mouth", [2.00003, 2.0001])
def test_a_point_the_validation_keeps_has_a_route_a_disc_can_drive(mouth):
    # The validator's question (GrownObject.closed_in) against the router itself: a
    # point inside a ring it does not refuse has a tight route in from outside, which
    # keeps a disc clear of the object (measured by shapely); one it refuses has none.
    # Past a mouth under TIGHT_GAP (2.00006 DR) only points in straight view through
    # the mouth are kept; above it, all of them.
    from blabench.routes import TIGHT_GAP, GrownObject

    dr = 0.15
    obj, inside, routes = _ring_points_and_routers(mouth)
    shut = GrownObject(obj, dr, tight=True).closed_in(inside)
    assert shut.any() == (mouth < TIGHT_GAP) and not shut.all()
    for g in range(len(inside)):
        route = routes.route(np.array([0.0, 3.5]), g)
        assert (route is None) == shut[g], inside[g]
        if route is not None:
            assert _clearance(route, obj) >= dr * (1 - 1e-6), inside[g]
