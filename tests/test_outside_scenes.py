"""The world's shared rules on scenes drawn outside the project, and its stall judgement.

The scenes (tests/data/motion/outside, see its README) each stalled on one fault of
the shared world: arrival order between neighbouring task-points, two robots meeting
head-on in a passage one disc wide, a reciprocal stand-off at a mouth.  The judgement
tests build the world's state by hand and check the flags against what the rule says.
"""

from pathlib import Path

import numpy as np
import pytest
import shapely
from test_paths import scaled

import blabench
import solvers
from blabench.routes import DiscRoutes
from blabench.validate import motion_problems
from blabench.world import World

OUTSIDE = Path(__file__).resolve().parent / "data" / "motion" / "outside"
SCENES = {
    "comb-around-m50": ("moment",),
    "spiral-around-m50": ("moment",),
    "spiral-around-m100": ("moment",),
    "serp-side-m100": ("moment",),
    "spiral-side-m100": ("moment",),
    "comb-mixed-m20": ("moment", "orca"),
    "C220-around-m20": ("moment", "orca"),
    "tslot-around-m20": ("moment",),
    "tslot-deep-far-m16": ("moment",),
    "zigzagN-in-m28": ("moment",),
    "plus-narrow-m17": ("moment",),
    "L-w3-m4-mix": ("moment",),
    "zig-w2.2-m3-in2out": ("moment", "orca"),
    "ring-mouth2.003-m12": ("moment", "orca"),
    "E-dense-inside-m36": ("moment", "orca"),
    "slot-w2.0005-m3": ("moment", "orca"),
    "zig4-w2.05-m8-in2deep": ("moment", "orca"),
    "zig3-w2.7-m8-mix": ("moment",),
    "touching-tasks-2DR-m14": ("moment", "orca"),
    "touchvar-sp2.000-off1.05": ("moment", "orca"),
    "deadend-slot-2.1DR-m8-exit": ("moment", "orca"),
    "comb8-w2.6-m40-mix": ("moment",),
    "box-m58-corner-cluster": ("moment",),
    "rooms-in-series-m18": ("moment",),
    "grid2DR-above-bar-m30": ("moment", "orca"),
    "spiral-w2.5-m25-in2out": ("moment",),
    "rooms-misaligned-doors-m28": ("moment",),
    "slot-w2.00001-m6-queue": ("moment", "orca"),
    "slot-w2.05-m20-dtheta-pi": ("moment", "orca"),
}


def plan(inst, assign="bottleneck-linear"):
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    return pc, solvers.assign(pc.lengths, assign)


def _formed(name, assign, controller):
    inst = blabench.load_instance(OUTSIDE / f"{name}.json")
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    sim = blabench.simulate(inst, solvers.assign(pc.lengths, assign), pc, controller=controller)
    assert sim.status == "formed", (assign, controller, sim.stall_detail)
    assert not motion_problems(inst, sim), (assign, controller)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_outside_scenes_form(name):
    for assign in ("linear", "bottleneck-linear"):
        for controller in SCENES[name]:
            _formed(name, assign, controller)


@pytest.mark.parametrize("scale", [1e-4, 1e5])
def test_a_row_of_touching_points_fills_at_any_scale(scale):
    # The motion check and the filter judge touching discs by fractions of DR: the
    # same scene 1e-4 and 1e5 times as large forms under both controllers (neither
    # size did before the filter's sideways step and the relative check).
    inst = scaled(blabench.load_instance(OUTSIDE / "touchvar-sp2.000-off1.05.json"), scale)
    pc, a = plan(inst)
    for controller in ("moment", "orca"):
        sim = blabench.simulate(inst, a, pc, controller=controller)
        assert sim.status == "formed", (controller, sim.stall_detail)
        assert not motion_problems(inst, sim), controller


@pytest.mark.parametrize("scale", [1e-4, 1e5])
def test_rooms_in_series_form_at_any_scale(scale):
    # At each room's mouth two points guard a corridor one disc wide: the robot
    # making room there must not go first (back onto its point, sealing the other
    # in), and a choice of who goes first must not flip each step.  Before those
    # rules the moment controller formed 2 of the scene's 6 runs at 1, 1e-4, 1e5.
    inst = scaled(blabench.load_instance(OUTSIDE / "rooms-in-series-m18.json"), scale)
    for assign in ("linear", "bottleneck-linear"):
        pc, a = plan(inst, assign)
        sim = blabench.simulate(inst, a, pc, controller="moment")
        assert sim.status == "formed", (assign, sim.stall_detail)
        assert not motion_problems(inst, sim), assign


def test_every_outside_scene_is_listed():
    assert sorted(p.stem for p in OUTSIDE.glob("*.json")) == sorted(SCENES)


def _world(name, assign="bottleneck-linear", max_steps=1000):
    inst = blabench.load_instance(OUTSIDE / f"{name}.json")
    pc, a = plan(inst, assign)
    return World(inst, a.task_of, pc.lengths, max_steps)


def test_a_route_that_only_ends_next_to_a_point_is_not_blocked_by_it():
    # Two points one above the other in a comb's slot, 2.05 DR apart: the robot bound
    # for the deep one passes the shallow one (its robot must wait), but the robot
    # bound for the shallow one only ends next to the deep one (its robot need not).
    w = _world("comb-around-m50")
    tasks, dr = w.instance.tasks[:, :2], w.params.DR
    deep, shallow = 8, 23
    assert abs(tasks[deep, 0] - tasks[shallow, 0]) < dr and tasks[deep, 1] < tasks[shallow, 1]
    gap = np.linalg.norm(tasks[deep] - tasks[shallow])
    assert 2 * dr < gap < (2 + w.options["block_margin"]) * dr
    rd, rs = (int(np.flatnonzero(w.task_of == t)[0]) for t in (deep, shallow))
    w.task_of[[rd, rs]] = deep, shallow
    w._plan(rd)
    w._plan(rs)
    lines = w._remaining_routes()
    # The geometry, from the routes themselves: the deep route passes the shallow
    # point; the shallow route's nearest approach to the deep point is its end.
    assert shapely.distance(shapely.points(tasks[shallow]), lines[rd]) < dr
    nearest = shapely.distance(shapely.points(tasks[deep]), lines[rs])
    assert nearest > 2 * dr and nearest == pytest.approx(gap, abs=1e-3 * dr)
    j, k = w._blocks()
    pairs = set(zip(j.tolist(), k.tolist(), strict=True))
    assert (rs, rd) in pairs and (rd, rs) not in pairs


def _judge_once(w):
    w._judge(np.zeros(w.m), w.remaining)


def _settled(w):
    """As if every robot had stood where it is for a while (no fresh progress)."""
    w._best[:] = w.remaining
    w._idle[:] = 0


def test_a_chain_of_waiters_behind_a_stalled_robot_is_flagged_whole():
    # 0 waits for 1, 1 for 2, and 2 is stalled: the lower-numbered waiter is checked
    # first, so a single pass over the robots would miss it.
    w = _world("comb-mixed-m20")
    w.held[:] = False
    w.held[[0, 1]] = True
    w.waits_for = [[] for _ in range(w.m)]
    w.waits_for[0], w.waits_for[1] = [1], [2]
    _settled(w)
    w._idle[2] = int(w.options["patience"])
    _judge_once(w)
    assert w.stalled == {2: "deadlock", 1: "waits", 0: "waits"}
    assert "waiting for robots [1]" in w.stall_detail[0]
    assert "stalled: [1]" in w.stall_detail[0]


def test_a_waiter_is_flagged_when_any_robot_it_waits_for_is():
    w = _world("comb-mixed-m20")
    w.held[:] = False
    w.held[0] = True
    w.waits_for = [[] for _ in range(w.m)]
    w.waits_for[0] = [1, 2]  # 2 stalled, 1 fine: 0 never goes, since 2 never passes
    _settled(w)
    w._idle[2] = int(w.options["patience"])
    _judge_once(w)
    assert w.stalled.get(0) == "waits"


def test_a_robot_held_on_and_off_is_still_flagged():
    # A robot standing still off its point, held every other step: the held steps pause
    # its count without restarting it, so it is flagged after 2 x patience steps.
    w = _world("comb-mixed-m20")
    patience = 20
    w.options["patience"] = patience
    w.waits_for = [[] for _ in range(w.m)]
    _settled(w)
    flagged = None
    for step in range(1, 3 * patience):
        w.step_no = step
        w.held[:] = False
        w.held[0] = step % 2 == 0
        w.waits_for[0] = [1] if w.held[0] else []
        _judge_once(w)
        if 0 in w.stalled and flagged is None:
            flagged = step
    assert flagged is not None and flagged <= 2 * patience + 1
    assert w.stalled[0] == "deadlock"


def _has_cycle(waits):
    colour = [0] * len(waits)  # 0 new, 1 on the stack, 2 done

    def visit(a):
        colour[a] = 1
        for b in waits[a]:
            if colour[b] == 1 or (colour[b] == 0 and visit(b)):
                return True
        colour[a] = 2
        return False

    return any(colour[a] == 0 and visit(a) for a in range(len(waits)))


def test_every_cycle_of_waits_is_broken():
    # One strongly connected set with two cycles, only one of them through the robot
    # nearest its goal: releasing that robot alone leaves the other cycle.
    w = _world("comb-mixed-m20")
    rem = w.remaining
    a, b, c = (int(i) for i in np.argsort(rem)[:3])  # a is the nearest its goal
    waits = [[] for _ in range(w.m)]
    waits[a], waits[b], waits[c] = [b], [a, c], [b]
    assert _has_cycle(waits)
    j = np.array([x for x in range(w.m) for _ in waits[x]], dtype=np.intp)
    k = np.array([y for x in range(w.m) for y in waits[x]], dtype=np.intp)
    j, k = w._break_cycles(j, k)
    out = [k[j == x].tolist() for x in range(w.m)]
    assert not _has_cycle(out)
    assert all(set(o) <= set(x) for o, x in zip(out, waits, strict=True))


class _Still(solvers.motion.MotionSolver):
    """A controller that never moves a robot."""

    name = "still"

    def command(self, world):
        from blabench.world import Command

        return Command(heading=np.zeros(world.m), length=np.zeros(world.m))


def test_a_huge_step_cap_ends_with_every_robot_flagged_and_why():
    inst = blabench.load_instance(OUTSIDE / "comb-mixed-m20.json")
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc, controller=_Still(), max_steps=10**12, patience=20)
    assert sim.status == "stalled" and sim.steps < 100
    # Robots within a step of their points step on; every other robot is flagged.
    assert set(sim.stalled) == set(np.flatnonzero(sim.arrival_step < 0).tolist())
    assert len(sim.stalled) > inst.m // 2
    assert set(sim.stalled.values()) <= {"deadlock", "waits"} and "waits" in sim.stalled.values()
    for i, kind in sim.stalled.items():
        assert sim.stall_detail[i].startswith(f"{kind}: ")
        assert "from its task-point" in sim.stall_detail[i]
        if kind == "waits":
            assert "waiting for robot" in sim.stall_detail[i]


def test_a_step_cap_stall_says_what_each_robot_was_doing():
    inst = blabench.load_instance(OUTSIDE / "comb-mixed-m20.json")
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc, max_steps=5)
    assert sim.status == "stalled" and set(sim.stalled.values()) == {"step cap"}
    for detail in sim.stall_detail.values():
        assert detail.startswith("step cap 5 reached: ")
        assert "from its task-point" in detail
        assert "waiting for robot" in detail or "no progress for" in detail or "turning" in detail


def test_robots_that_meet_head_on_at_a_mouth_yield_or_exchange():
    inst = blabench.load_instance(OUTSIDE / "C220-around-m20.json")
    pc, a = plan(inst, "linear")
    sim = blabench.simulate(inst, a, pc, controller="orca")
    assert sim.status == "formed", sim.stall_detail
    assert sim.counts["yields"] + sim.counts["exchanges"] > 0


def test_robots_in_a_queue_exchange_only_towards_its_order():
    # Two robots in a line heading for two points on it: the one ahead bound for the
    # shallow point and the one behind for the deep one.  Giving the deep point to the
    # one ahead lowers the summed squares of their route lengths; the swap back would
    # raise it, so in a queue a pair cannot undo its exchange.
    def world(x0, x1):  # robot 0 bound for the shallow point, robot 1 for the deep one
        inst = blabench.Instance(
            object=[[-1, -1], [1, -1], [1, 1], [-1, 1]],
            robots=[[x0, 0, 0], [x1, 0, 0]],
            tasks=[[1.2, 0, 0], [2, 0, 0]],  # deep, shallow
        )
        return World(inst, np.array([1, 0]), plan(inst)[0].lengths, 100)

    w = world(4, 5)  # robot 0 ahead
    assert w._squares_fall(0, 1) and w._squares_fall(1, 0)  # (2^2 + 3.8^2 > 2.8^2 + 3^2)
    w.task_of[:] = [0, 1]
    assert not w._squares_fall(0, 1) and not w._squares_fall(1, 0)
    w = world(6, 5)  # robot 0 now behind, the one ahead bound for the deep point
    assert not w._squares_fall(0, 1)


def test_a_row_of_standing_robots_steps_aside_at_a_t_junction():
    # A T-slot, its stem one disc wide, both arms of the crossbar lined with points
    # a third of DR short of touching; points 8 and 13 stand either side of the junction.
    # The premise, from the router: with a disc on either point, no disc route leads
    # from the stem's foot to the other, so no order of arrivals forms it.
    inst = blabench.load_instance(OUTSIDE / "tslot-around-m20.json")
    tasks = inst.tasks[:, :2]
    routes = DiscRoutes(inst.object, tasks, inst.params.DR)
    foot = np.array([3.0, -0.5])
    for a, b in ((8, 13), (13, 8)):
        assert routes.route(foot, b) is not None
        assert routes.route(foot, b, tasks[[a]]) is None
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed", sim.stall_detail
    assert not motion_problems(inst, sim)
    # A robot on a junction point stepped off it, and the one behind it closed up.
    assert sim.counts["steps_aside"] >= 2
    poses = np.asarray(sim.poses)
    goal = tasks[sim.task_of]
    off = np.linalg.norm(poses[:, :, :2] - goal, axis=2) > 1e-9
    left = (~off[:-1] & off[1:]).any(axis=0)  # stood on its point, then moved off it
    assert left.sum() >= 2


def test_a_stuck_robots_detail_names_the_robots_in_its_way():
    # A block with a slot 1.33 discs wide open at the bottom: robot 1 deep in it, bound
    # out, robot 0 a disc below it on its way out, waiting; robot 2 far off.
    block = [[-3, 0], [-0.2, 0], [-0.2, 3], [0.2, 3], [0.2, 0], [3, 0], [3, 4], [-3, 4]]
    inst = blabench.Instance(
        object=block,
        robots=[[0.0, 1.0, 0], [0.0, 1.35, 0], [5.0, -2.0, 0]],
        tasks=[[-1, -1, 0], [1, -1, 0], [4, -2, 0]],
    )
    w = World(inst, np.arange(3), plan(inst)[0].lengths, 100)
    w._stuck[1] = w.held[0] = True
    assert w.doing(1).endswith("; it took no step last step; in its way: robot 0 (waiting)")
    w.held[0] = False
    assert w.doing(1).endswith("in its way: robot 0 (moving)")
    w._stuck[2] = True
    assert "in its way" not in w.doing(2)


def test_a_robot_pressed_into_the_coarse_routers_margin_has_a_free_length():
    # A zigzag slot a hair over a disc wide: a robot in it, 0.1509 from the wall (DR
    # 0.15), is inside the coarse router's grown object and has a route by the fine
    # router only.  Its free length (read by the in-the-way exchange) is that route's;
    # inf made every exchange with it look like no gain, and the run stalled.
    w = _world("zigzagN-in-m28", "linear")
    robot, task, spot = 27, 4, np.array([-1.989, -0.018])
    wall = shapely.distance(shapely.Polygon(w.instance.object), shapely.Point(spot))
    assert w.params.DR < wall < 1.01 * w.params.DR
    assert w.routes.route(spot, task) is None
    fine = DiscRoutes(w.instance.object, w.instance.tasks[:, :2], w.params.DR, fine=True)
    route = fine.route(spot, task)
    assert route is not None
    w.pos[robot] = spot
    expected = np.linalg.norm(np.diff(route, axis=0), axis=1).sum()
    assert w._free_length(robot, task) == pytest.approx(expected, rel=1e-12)


def _mouth_world(behind_at):
    # A block with a slot one disc wide (2.27 DR) down into it; robot 0 at its mouth,
    # bound deep in; robot 1 beside the mouth, on 0's route, yields to it; robot 2
    # (held) at ``behind_at``.
    block = [[-3, -3], [3, -3], [3, 0], [0.17, 0], [0.17, -2.5], [-0.17, -2.5], [-0.17, 0]]
    block += [[-3, 0]]
    inst = blabench.Instance(
        object=block,
        robots=[[0.0, 0.42, 0], [-0.24, 0.16, 0], [*behind_at, 0]],
        tasks=[[0, -2.3, 0], [-2, 1, 0], [2, 1, 0]],
    )
    w = World(inst, np.arange(3), plan(inst)[0].lengths, 100)
    w._yields = {1: (0, w.pos[1].copy())}
    w._stuck[1] = w.held[1] = w.held[2] = True
    return w


def test_robots_behind_a_yielder_that_cannot_step_off_make_room():
    w = _mouth_world((-0.56, 0.2))  # touching robot 1, farther from 0's route
    assert w._route_distance(w.pos[[1]], 0)[0] < 2 * w.params.DR  # 1 is in 0's way
    w._step_aside()
    assert w._aside == {2: (0, 1)}  # one disc deeper: it keeps (2 + margin + 2) DR off
    assert w.counts["steps_aside"] == 1
    w._yields_now([])  # and the yield is not turned round: room is being made
    assert w._yields[1][0] == 0 and not w._turned
    w._yields = {}  # the yield ends (0 has passed): so does the room made behind it
    w._step_aside()
    assert not w._aside


def test_a_waiter_too_close_to_two_routes_steps_off_that_of_the_robot_on_its_way():
    # Robot 1 waits for 0 (on its way along y = 0) and for 2 (held: making room, say),
    # whose route passes nearer it.  Stepping off 2's route drove it onto 0's: in a
    # zigzag 2.7 DR wide the waiter, squeezed so, stood in the way of the robot it
    # yielded to for good.  It steps off the route of the robot on its way.
    inst = blabench.Instance(
        object=[[10, 10], [11, 10], [11, 11], [10, 11]],
        robots=[[-1, 0, 0], [0, 0.3, 0], [-1, 0.58, 0]],
        tasks=[[1, 0, 0], [-3, 3, 0], [1, 0.56, 0]],
    )
    w = World(inst, np.arange(3), plan(inst)[0].lengths, 100)
    w.held[:] = [False, True, True]
    w._waiting = (np.array([1, 1]), np.array([0, 2]))
    d0, d2 = (w._route_distance(w.pos[[1]], k)[0] for k in (0, 2))
    clear = (2 + w.options["block_margin"]) * w.params.DR
    assert d2 < d0 < clear  # too close to both, nearer 2's route
    heading, length = np.zeros(3), np.full(3, w.params.SR)
    w._hold_moves(heading, length)
    assert heading[1] == pytest.approx(np.pi / 2)  # straight up, away from y = 0
    assert length[1] == pytest.approx(clear - d0)


def test_a_stuck_robot_whose_leg_crosses_a_standing_disc_is_re_planned_from_there():
    # Robot 0's route was planned round the robots standing then, from elsewhere; now
    # it touches robot 1 (standing) and its leg to its point crosses 1's disc.  No more
    # robots stand than at its last try, but it took no step, from a new spot: it is
    # re-planned round 1 from there.  Only once from one spot.
    inst = blabench.Instance(
        object=[[10, 10], [11, 10], [11, 11], [10, 11]],
        robots=[[0, 0, 0], [2, 0.05, 0]],
        tasks=[[4, 0, 0], [2, 0.05, 0]],
    )
    w = World(inst, np.arange(2), plan(inst)[0].lengths, 100)
    w.reached[1] = True
    w.pos[0] = [2 - 0.3 * np.cos(0.1), 0.05 - 0.3 * np.sin(0.1)]  # touching 1
    w._plan(0)  # straight on, through 1's disc
    w._avoid_tried[0], w._avoid_from[0] = 1, [0.0, 0.0]  # tried from the start
    disc = shapely.Point(w.pos[1]).buffer(2 * w.params.DR * (1 - 1e-9), 256)

    def crosses():
        return shapely.LineString(np.vstack([w.pos[0], w.route_of(0)])).intersects(disc)

    assert crosses()
    w._avoid_standing()  # it moved on last step: not tried again
    assert crosses()
    w._stuck[0] = True
    w._avoid_standing()
    assert not crosses() and w.counts["replans"] == 1
    w._plan(0)
    w._avoid_standing()  # stuck again on the same spot: not tried again
    assert crosses() and w.counts["replans"] == 1


def test_a_route_from_a_hair_off_a_slots_centre_line_keeps_a_disc_clear():
    # At the mouth of a slot 2.00001 DR wide (5e-6 DR a side), 9e-5 DR off its centre
    # line: the route's first point, on the line, lies within 1e-3 DR of the robot.
    # Dropped as rounding, the robot aimed along the slot from where it stood and no
    # step could follow; kept, the first leg and every leg keep DR from the object.
    w = _world("slot-w2.00001-m6-queue", "linear")
    w.pos[4] = [-0.010911104068, 0.999986588896]
    w._plan(4)
    legs = np.vstack([w.pos[4], w.route_of(4)])
    assert np.linalg.norm(legs[1] - legs[0]) < 1e-3 * w.params.DR  # the near point is kept
    gap = shapely.distance(shapely.LineString(legs), shapely.Polygon(w.polygon))
    assert gap >= w.params.DR * (1 - 1e-9)


def test_a_waiters_detail_says_why_it_waits_for_each_robot():
    w = _mouth_world((-0.56, 0.2))
    w.waits_for[1], w.waits_for[2] = [0], [0, 1]
    assert w.doing(1).startswith("waiting for robot 0 (yielding: they hold each other up), at [")
    w._aside[2] = (0, 1)
    assert w.doing(2).startswith(
        "waiting for robots [1] (their routes pass its task-point); robot 0 (making room for it)"
    )
    assert "has not moved yet" not in w.doing(2)
    w.pos *= 1e-3  # positions keep 4 digits at any scale
    assert "at [-0.00056, 0.0002]" in w.doing(2)
    w.pos[2] = w.goal[2]  # standing on the point it gave up: said, not hidden
    assert w.doing(2).endswith(
        "0 from its task-point (it stepped off its point to make room, and has not moved yet)"
    )


def test_a_yield_with_no_one_behind_to_make_room_is_turned_round():
    w = _mouth_world((2.5, 2.5))  # robot 2 far off
    w._step_aside()
    assert not w._aside
    w._yields_now([])
    assert w._yields == {0: (1, pytest.approx(w.pos[0]))} and w._turned == {(0, 1)}


def test_a_robot_stuck_behind_a_yielder_in_its_way_exchanges_with_it():
    # Robot 1 yields to robot 0 at the slot's mouth but stands on 0's route; 0 has made
    # no progress for half its patience and took no step.  They exchange, whatever the
    # lengths, the yield ends, and no other rule exchanges them back; the waiter goes
    # first: 0 yields to it, a yield not turned round, and in a cycle of waits 1 goes.
    w = _mouth_world((2.5, 2.5))
    w._exchanged.add(w._key(0, 1, "in the way"))  # (that exchange was made once before)
    none = np.zeros(0, np.intp)
    assert w._deadlocks(none, none) == []  # 0 not idle long enough yet
    w._stuck[0] = True
    w._idle[0] = w.options["patience"] / 2
    assert w._deadlocks(none, none) == [(1, 0)]
    tasks = w.task_of.copy()
    assert w._exchange(none, none, []) == {0, 1}
    assert w.task_of.tolist() == [tasks[1], tasks[0], tasks[2]]
    assert 1 not in w._yields and w.counts["exchanges"] == 1
    assert {w._key(0, 1, r) for r in ("mutual", "in the way", "hold-up")} <= w._exchanged
    assert w._yields[0][0] == 1 and (0, 1) in w._turned
    # 1 waits for 0 too (0 stands by 1's new point): 1 goes first all the same, though 0
    # is nearer its goal.
    far = w.remaining[1] > w.remaining[0]
    j, k = w._break_cycles(np.array([0, 1]), np.array([1, 0]))
    assert far and (j.tolist(), k.tolist()) == ([0], [1])
    # The other way round: once more, then never (each exchange once).
    w._stuck[1], w._idle[1] = True, w.options["patience"]
    w.held[0] = True
    assert w._deadlocks(none, none) == [(0, 1)]
    assert w._exchange(none, none, []) == {0, 1} and w.task_of.tolist() == tasks.tolist()
    w.held[1], w._yields = True, {1: (0, w.pos[1].copy())}
    assert w._deadlocks(none, none) == []
