"""The motion simulator: safety over every whole step, arrival, diagnosis, bad input."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from test_paths import scaled

import blabench
import solvers
from blabench.assignment import Assignment
from blabench.cli import main
from blabench.errors import InvalidInstanceError
from blabench.generator import LAYOUTS, SHAPES
from blabench.validate import motion_problems


def plan(inst, paths="two-direction", assign="bottleneck-linear"):
    pc = solvers.path_costs(inst, paths)
    return pc, solvers.assign(pc.lengths, assign)


def random_cases(count=120):
    # 120 (every shape 5 times in each layout, m from 1 to 60 twice over; 200 took 80 s):
    # the same invariants are checked on the paper-kind instances and the motion fixtures.
    shapes = list(SHAPES)
    for k in range(count):
        yield shapes[k % len(shapes)], LAYOUTS[(k // len(shapes)) % 2], 1 + (k * 17) % 60, k


@pytest.mark.parametrize("chunk", range(4))
def test_invariants_on_120_random_instances(chunk):
    cases = list(random_cases())[chunk::4]
    formed = 0
    for shape, layout, m, seed in cases:
        inst = blabench.generate(shape, robots=m, seed=seed, layout=layout)
        pc, a = plan(inst)
        sim = blabench.simulate(inst, a, pc, max_steps=300)
        problems = motion_problems(inst, sim)
        assert not problems, (inst.name, problems[:3])
        assert sim.status in ("formed", "stalled")
        assert sim.status == "formed" or set(sim.stalled.values()) <= {
            "deadlock",
            "livelock",
            "waits",
            "step cap",
        }
        assert set(sim.stall_detail) <= set(sim.stalled)
        arrived = sim.arrival_step >= 0
        assert (sim.travelled >= sim.planned - 1e-9)[arrived].all()
        assert sim.collisions == 0
        # the task-points after any exchange are still a permutation, on the same costs
        assert sorted(sim.task_of.tolist()) == list(range(m))
        np.testing.assert_array_equal(sim.planned, pc.lengths[np.arange(m), sim.task_of])
        formed += sim.status == "formed"
    assert formed >= 0.9 * len(cases)


# The paper's kind: robots all round an object, m = 23, 32 and 43 (its Figs. 3-5); every shape.
PAPER_KIND = [(shape, m) for shape in SHAPES for m in (23, 32, 43)]


@pytest.mark.parametrize(("shape", "m"), PAPER_KIND)
def test_paper_kind_instances_form(shape, m):
    inst = blabench.generate(shape, robots=m, seed=1)
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed", sim.stall_detail
    assert not motion_problems(inst, sim)
    assert np.nanmax(sim.heading_error) <= inst.params.delta_theta
    np.testing.assert_array_equal(sim.poses[-1, :, :2], inst.tasks[sim.task_of, :2])
    assert (sim.detour >= 1 - 1e-12).all()


def test_single_robot_and_determinism():
    inst = blabench.generate("hook", robots=1, seed=3)
    pc, a = plan(inst)
    one = blabench.simulate(inst, a, pc)
    assert one.status == "formed" and one.m == 1
    inst = blabench.generate("cross", robots=20, seed=3, layout="side")
    pc, a = plan(inst)
    s1, s2 = blabench.simulate(inst, a, pc), blabench.simulate(inst, a, pc)
    np.testing.assert_array_equal(s1.poses, s2.poses)


def test_progress_is_reported_every_step():
    inst = blabench.generate("cross", robots=12, seed=2, layout="side")
    pc, a = plan(inst)
    seen = []
    sim = blabench.simulate(inst, a, pc, progress=lambda *args: seen.append(args))
    assert [s for s, _, _ in seen] == list(range(1, sim.steps + 1))
    aligned = [n for _, n, _ in seen]
    assert aligned == sorted(aligned) and aligned[-1] == 12 and aligned[0] < 12
    assert {cap for _, _, cap in seen} == {sim.info["max_steps"]}
    with pytest.raises(InvalidInstanceError, match="progress: must be callable"):
        blabench.simulate(inst, a, pc, progress=5)


def test_stall_is_diagnosed_not_hung():
    inst = blabench.generate("spiral", robots=43, seed=1)
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc, max_steps=40)
    assert sim.status == "stalled" and sim.steps == 40
    assert set(sim.stalled.values()) == {"step cap"}
    assert not motion_problems(inst, sim)


def test_bad_inputs():
    inst = blabench.generate("comb", robots=6, seed=1)
    pc, a = plan(inst)
    short = Assignment.from_task_of(pc.lengths[:5, :5], np.arange(5), method="x")
    with pytest.raises(InvalidInstanceError, match="assignment: has 5 entries"):
        blabench.simulate(inst, short, pc)
    dup = Assignment.from_task_of(pc.lengths, [0, 0, 1, 2, 3, 4], method="x")
    with pytest.raises(InvalidInstanceError, match="not a permutation"):
        blabench.simulate(inst, dup, pc)
    other = blabench.generate("comb", robots=6, seed=2)
    pc_other, _ = plan(other)
    with pytest.raises(InvalidInstanceError, match="another instance"):
        blabench.simulate(inst, a, pc_other)
    small = blabench.generate("comb", robots=4, seed=1)
    with pytest.raises(InvalidInstanceError, match="path_costs: are 4x4"):
        blabench.simulate(inst, a, plan(small)[0])
    with pytest.raises(InvalidInstanceError, match="unknown simulator option 'k_atract'"):
        blabench.simulate(inst, a, pc, k_atract=2.0)


def test_orca_baseline_is_scored_by_blabench():
    info = {r.name: r for r in solvers.available("motion")}["orca"]
    if not info.available:
        pytest.skip(f"pyrvo is not installed: {info.reason}")
    inst = blabench.generate("hook", robots=12, seed=2)
    pc, a = plan(inst)
    sim = solvers.drive(inst, a, pc, "orca")
    assert sim.controller == "orca" and sim.poses.shape[1:] == (12, 3)
    assert sim.status in ("formed", "stalled")
    problems = motion_problems(inst, sim)  # overlaps, if any, are found by our check
    assert all(isinstance(p, str) for p in problems)


def test_motion_validator_catches_a_collision():
    inst = blabench.generate("convex", robots=2, seed=0)
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc)
    poses = sim.poses.copy()
    poses[-1, 1, :2] = poses[-1, 0, :2] + [0.1, 0]  # put robot 1 on top of robot 0
    bad = blabench.Simulation(**{**sim.__dict__, "poses": poses})
    assert any("apart, less than 2 DR" in p for p in motion_problems(inst, bad))
    poses = sim.poses.copy()
    poses[-1, 0, :2] = inst.object.mean(axis=0)  # drive robot 0 into the object
    bad = blabench.Simulation(**{**sim.__dict__, "poses": poses})
    assert any("from the object" in p for p in motion_problems(inst, bad))


def test_cli_simulate(tmp_path, capsys):
    inst = blabench.generate("hook", robots=8, seed=5)
    path = blabench.save_instance(inst, tmp_path / "h.json")
    png, npz, gif = tmp_path / "h.png", tmp_path / "h.npz", tmp_path / "h.gif"
    assert (
        main(
            [
                "simulate",
                str(path),
                "--paths",
                "two-direction",
                "--assign",
                "bottleneck-linear",
                "--json",
                "--plot",
                str(png),
                "--trajectory",
                str(npz),
                "--gif",
                str(gif),
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    # the contract's keys (docs/cli.rst), and fields added beside them
    assert {"status", "steps", "collisions", "min_clearance", "travelled", "planned"} <= set(out)
    assert {"free_motion_bound", "arrival_heading_error", "task_of", "counts"} <= set(out)
    assert len(out["arrival_step"]) == 8 and min(out["arrival_step"]) >= 0  # all arrived
    assert sorted(out["task_of_planned"]) == list(range(8))
    assert out["stall_detail"] == {}  # formed: no robot is stuck
    assert out["status"] == "formed" and out["collisions"] == 0
    data = np.load(npz)
    assert data["poses"].shape == (out["steps"] + 1, 8, 3) and data["task_of"].shape == (8,)
    assert png.read_bytes()[:4] == b"\x89PNG" and gif.read_bytes()[:3] == b"GIF"
    assert main(["simulate", str(path), "--json", "--max-steps", "3"]) == 0
    capped = json.loads(capsys.readouterr().out)
    assert capped["status"] == "stalled" and set(capped["stall_detail"]) == set(capped["stalled"])
    assert all(d.startswith("step cap 3 reached") for d in capped["stall_detail"].values())


def test_a_saved_run_is_re_checked_by_validate_and_a_tampered_one_fails(tmp_path, capsys):
    # simulate --trajectory saves what motion_problems reads; validate --run re-checks it
    # from the file alone: exit 0 when sound, 1 with a "problem:" line per fault (a robot
    # moved into the object), 2 with one error line for a file that is not such a run.
    path = blabench.save_instance(blabench.generate("hook", robots=4, seed=5), tmp_path / "h.json")
    npz = tmp_path / "run.npz"
    assert main(["simulate", str(path), "--trajectory", str(npz)]) == 0
    capsys.readouterr()
    assert main(["validate", str(path), "--run", str(npz)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].endswith("formed, no problems")
    run = dict(np.load(npz))
    assert set(run) == {"poses", "task_of", "arrival_step", "planned", "status", "stalled"}
    inst = blabench.load_instance(path)
    run["poses"][2, 1, :2] = inst.object.mean(axis=0)  # inside the object at step 2
    np.savez(tmp_path / "bad.npz", **run)
    assert main(["validate", str(path), "--run", str(tmp_path / "bad.npz")]) == 1
    problems = [x for x in capsys.readouterr().out.splitlines() if x.startswith("problem:")]
    assert problems and "robot 1" in problems[0] and "less than DR" in problems[0]
    np.savez(tmp_path / "old.npz", poses=run["poses"], task_of=run["task_of"])
    (tmp_path / "junk.npz").write_text("not an archive")
    for name, says in (("old.npz", "lacks arrival_step"), ("junk.npz", "not a run saved")):
        assert main(["validate", str(path), "--run", str(tmp_path / name)]) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1 and says in captured.err


@pytest.mark.parametrize(
    "argv", [["--plot", "x.jpg"], ["--controller", "teleport"], ["--trajectory", "t.npy"]]
)
def test_cli_simulate_bad_options(tmp_path, capsys, argv):
    inst = blabench.generate("hook", robots=3, seed=5)
    path = blabench.save_instance(inst, tmp_path / "h.json")
    argv = [a if not a.startswith(("x.", "t.")) else str(tmp_path / a) for a in argv]
    assert main(["simulate", str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.json"]


# ----------------------------------------------------------------------------- heading


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_heading_is_earned_not_set():
    inst = blabench.generate("comb", robots=23, seed=2)
    pc, a = plan(inst)
    max_turn = 0.3
    sim = blabench.simulate(inst, a, pc, max_turn=max_turn)
    assert sim.status == "formed"
    poses = sim.poses
    step = np.diff(poses[:, :, :2], axis=0)
    moved = np.linalg.norm(step, axis=2) > 1e-9 * inst.params.SR  # (not rounding-sized)
    # a moving robot faces the way it moves (the saved trajectory shows it)
    facing = np.arctan2(step[..., 1], step[..., 0])
    np.testing.assert_allclose(_wrap(poses[1:, :, 2] - facing)[moved], 0, atol=1e-12)
    # standing, it turns by at most max_turn a step, and those steps count
    still = np.linalg.norm(step, axis=2) == 0
    turned = np.abs(_wrap(np.diff(poses[:, :, 2], axis=0)))[still]
    assert turned.max() <= max_turn + 1e-12
    assert sim.counts["turn_steps"] > 0
    reach, arrive = sim.reach_step, sim.arrival_step
    assert (arrive >= reach).all() and sim.steps == arrive.max()
    err_needed = sim.arrival_heading_error
    assert (np.ceil(err_needed / max_turn - 1e-9) == arrive - reach).all()
    # the error on arrival is that of the pose at the step it reached its point
    goal_h = inst.tasks[sim.task_of, 2]
    at_reach = poses[reach, np.arange(inst.m), 2]
    np.testing.assert_allclose(np.abs(_wrap(at_reach - goal_h)), err_needed, atol=1e-12)


def test_heading_claim_can_fail():
    # transport headings all point one way; robots reach their points from every side
    inst = blabench.generate("convex", robots=12, seed=4, heading="transport")
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed"
    assert (sim.arrival_heading_error > inst.params.delta_theta).any()
    assert (sim.heading_error <= inst.params.delta_theta).all()  # after turning in place


# ----------------------------------------------------------------------------- the world's rules


def _wall_pair():
    """Two robots beside a long wall, each assigned the task-point beyond the other's."""
    obj = [[-4, -1], [4, -1], [4, 0], [-4, 0]]
    tasks = [[-1.0, 0.25, 0.0], [1.0, 0.25, 0.0]]
    robots = [[-3.0, 0.8, 0.0], [3.0, 0.8, 0.0]]
    return blabench.Instance(object=obj, robots=robots, tasks=tasks, name="wall")


def test_mutual_blocks_are_resolved_by_an_exchange_that_is_reported():
    inst = _wall_pair()
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    crossed = Assignment.from_task_of(pc.lengths, [1, 0], method="hand")
    sim = blabench.simulate(inst, crossed, pc)
    assert sim.status == "formed" and not motion_problems(inst, sim)
    assert sim.counts["exchanges"] == 1
    assert sim.task_of.tolist() == [0, 1] and sim.task_of_planned.tolist() == [1, 0]
    assert sim.info["planned_max_after"] < sim.info["planned_max_before"]
    np.testing.assert_array_equal(sim.planned, pc.lengths[[0, 1], [0, 1]])


# Runs of the motion suite that stalled on a waiter in the way of the robot it waited for:
# against the wall at a corner (convex, star); inside a slot two task-points wide, where a
# stale wait of an exchanged pair also let the wrong robot in first; and in a queue along a
# castle's post, where a pair must exchange again once their task-points have changed.
IN_THE_WAY = [
    ("convex", "side", 1, "linear"),
    ("star", "side", 1, "bottleneck-linear"),
    ("slot", "around", 2, "bottleneck-linear"),
    ("castle", "side", 3, "linear"),
]


@pytest.mark.parametrize(("shape", "layout", "seed", "method"), IN_THE_WAY)
def test_a_waiter_in_the_way_exchanges_with_the_robot_it_waits_for(shape, layout, seed, method):
    inst = blabench.generate(shape, robots=80, seed=seed, layout=layout)
    pc, a = plan(inst, paths="csgraph-dijkstra", assign=method)
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed", sim.stall_detail
    assert not motion_problems(inst, sim)
    assert sim.counts["exchanges"] > 0
    np.testing.assert_array_equal(sim.planned, pc.lengths[np.arange(80), sim.task_of])


def _u_slot(width, scale):
    """A block cut by one slot ``width`` DR wide, a task-point deep in it and one at its mouth."""
    dr, w = 0.15, width * 0.15 / 2
    obj = np.array(
        [[-1.5, -1], [1.5, -1], [1.5, 1], [w, 1], [w, -0.5], [-w, -0.5], [-w, 1], [-1.5, 1]]
    )
    tasks = np.array(
        [
            [0.0, -0.5 + dr + 0.01, np.pi / 2],
            [0.0, 0.3, np.pi / 2],
            [1.0, 1 + dr + 0.05, 0.0],
            [-1.0, 1 + dr + 0.05, 0.0],
        ]
    )
    robots = np.array([[-1.0, 2.5, 0.0], [0.0, 2.5, 0.0], [1.0, 2.5, 0.0], [2.0, 2.0, 0.0]])
    p = blabench.Params()
    return blabench.Instance(
        object=obj * scale,
        robots=robots * [scale, scale, 1],
        tasks=tasks * [scale, scale, 1],
        params=blabench.Params(
            DR=dr * scale,
            SR=p.SR / p.DR * dr * scale,
            DS=p.DS / p.DR * dr * scale,
            lambda_a=p.lambda_a,
            delta_theta=p.delta_theta,
        ),
        name=f"u{width}",
    )


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
@pytest.mark.parametrize("width", [2.0001, 2.001, 2.003, 2.0059, 2.0065, 2.008, 2.01, 2.02, 2.07])
def test_robots_enter_a_slot_a_hair_wider_than_their_disc(width, scale):
    # Two faults kept robots out: a re-planned route began at a portal 1e-5 from the robot
    # (its direction was rounding noise), and no whole increment of delta_theta off the
    # controller's heading fits a gap 0.004 DR wider than the disc (the route's heading does).
    inst = _u_slot(width, scale)
    pc = solvers.path_costs(inst, "two-direction")
    for method in ("linear", "bottleneck-linear"):
        sim = blabench.simulate(inst, solvers.assign(pc.lengths, method), pc)
        assert sim.status == "formed", (method, sim.stall_detail)
        assert not motion_problems(inst, sim)


def test_arrival_order_holds_the_robot_whose_point_would_seal_a_pocket():
    # a notch one disc deep beyond another: the robot for the mouth waits
    obj = [[-3, -1], [3, -1], [3, 1], [0.35, 1], [0.35, -0.2], [-0.35, -0.2], [-0.35, 1], [-3, 1]]
    tasks = [[0.0, 0.05, 0.0], [0.0, 0.6, 0.0]]  # deep, then at the mouth
    robots = [[0.0, 2.6, 0.0], [0.6, 1.6, 0.0]]  # the mouth's robot is the nearer
    inst = blabench.Instance(object=obj, robots=robots, tasks=tasks, name="notch")
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    a = Assignment.from_task_of(pc.lengths, [0, 1], method="hand")
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed" and not motion_problems(inst, sim)
    assert sim.holds > 0 and sim.reach_step[0] <= sim.reach_step[1]


def test_a_blocked_route_is_replanned_round_standing_robots():
    inst = blabench.generate("hook", robots=23, seed=1, layout="side")
    pc, a = plan(inst, assign="linear")
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed" and not motion_problems(inst, sim)
    assert sim.counts["replans"] > 0


class _Stubborn(solvers.motion.MotionSolver):
    """A third-party controller that never lets a robot move."""

    name = "stubborn"

    def command(self, world):
        from blabench.world import Command

        return Command(heading=np.zeros(world.m), length=np.zeros(world.m))


class _Shuttle(solvers.motion.MotionSolver):
    """A third-party controller that shuttles every robot back and forth."""

    name = "shuttle"

    def command(self, world):
        from blabench.world import Command

        sign = 1 if world.step_no % 10 < 5 else -1
        return Command(heading=np.full(world.m, 0.0 if sign > 0 else np.pi))


def test_stalls_are_flagged_per_robot_with_the_reason(own_registry):
    inst = blabench.generate("convex", robots=4, seed=1)
    pc, a = plan(inst)
    solvers.register(_Stubborn)
    sim = solvers.drive(inst, a, pc, "stubborn", patience=20)
    assert sim.status == "stalled" and sim.steps < 40
    assert set(sim.stalled) == set(range(4)) and set(sim.stalled.values()) == {"deadlock"}
    assert all("no progress for" in d for d in sim.stall_detail.values())
    shuttle = blabench.simulate(inst, a, pc, controller=_Shuttle(), patience=30)
    assert set(shuttle.stalled.values()) == {"livelock"}
    assert not motion_problems(inst, sim) and not motion_problems(inst, shuttle)


def test_a_third_party_controller_object_runs_in_the_same_world():
    class Straight(solvers.motion.MotionSolver):
        name = "straight"

        def command(self, world):
            from blabench.world import Command

            to = world.waypoint - world.pos
            return Command(heading=np.arctan2(to[:, 1], to[:, 0]))

    inst = blabench.generate("convex", robots=6, seed=2)
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc, controller=Straight())
    assert sim.status == "formed" and sim.controller == "straight"
    assert not motion_problems(inst, sim)


def test_runs_do_not_depend_on_units():
    inst = blabench.generate("hook", robots=16, seed=3, layout="side")
    runs = []
    for s in (1e-2, 1.0, 1e4):
        p = inst.params
        scaled = blabench.Instance(
            object=inst.object * s,
            robots=inst.robots * [s, s, 1],
            tasks=inst.tasks * [s, s, 1],
            params=blabench.Params(
                DR=p.DR * s,
                SR=p.SR * s,
                DS=p.DS * s,
                lambda_a=p.lambda_a,
                delta_theta=p.delta_theta,
            ),
            name=f"x{s:g}",
        )
        pc, a = plan(scaled)
        sim = blabench.simulate(scaled, a, pc)
        assert sim.status == "formed", (s, sim.stall_detail)
        assert not motion_problems(scaled, sim)
        runs.append(sim)
    steps = [r.steps for r in runs]
    ratio = [r.travelled.sum() / r.planned.sum() for r in runs]
    assert max(steps) <= 1.1 * min(steps), steps
    np.testing.assert_allclose(ratio, ratio[1], rtol=0.02)


def test_bad_world_options_name_the_option():
    inst = blabench.generate("comb", robots=3, seed=1)
    pc, a = plan(inst)
    with pytest.raises(InvalidInstanceError, match="max_turn: must be a number in"):
        blabench.simulate(inst, a, pc, max_turn=4.0)
    with pytest.raises(InvalidInstanceError, match="patience"):
        blabench.simulate(inst, a, pc, patience=0)
    with pytest.raises(InvalidInstanceError, match="unknown simulator option 'escape_distance'"):
        blabench.simulate(inst, a, pc, escape_distance=1.2)


# ------------------------------------------------------------------------- objects drawn by hand

HAND_DRAWN = sorted((Path(__file__).parent / "data" / "motion").glob("*.json"))


@pytest.mark.parametrize("path", HAND_DRAWN, ids=[p.stem for p in HAND_DRAWN])
def test_hand_drawn_objects_form(path):
    """Objects the generator cannot make (tests/data/motion), at 0.01, 1 and 1e4 units."""
    inst = blabench.load_instance(path)
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    for method in ("linear", "bottleneck-linear"):
        a = solvers.assign(pc.lengths, method)
        sim = blabench.simulate(inst, a, pc)
        assert sim.status == "formed", (method, sim.stall_detail)
        assert not motion_problems(inst, sim)
        assert sim.travelled.sum() <= 1.35 * sim.planned.sum()


# ----------------------------------------------------------------------------- bad controllers


class _Garbage(solvers.motion.MotionSolver):
    name = "garbage"

    def __init__(self, make):
        super().__init__()
        self.make = make

    def command(self, world):
        return self.make(world)


def _cmd(**kw):
    from blabench.world import Command

    return Command(**kw)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda w: _cmd(heading=np.full(w.m, np.nan)), "heading must be 3 finite numbers"),
        (lambda w: _cmd(heading=np.zeros(w.m + 1)), r"heading must be 3 finite numbers, got shape"),
        (lambda w: _cmd(heading=np.zeros(w.m), length=-np.ones(w.m)), "length must be >= 0"),
        (lambda w: _cmd(heading=np.zeros(w.m), order=np.arange(w.m) + 10**9), "permutation"),
        (lambda w: _cmd(heading=np.zeros(w.m), order=np.zeros(w.m, int)), "permutation"),
        (lambda w: np.zeros(w.m), "expected a blabench.world.Command, got ndarray"),
        (lambda w: _cmd(heading="north"), "heading is not numbers"),
    ],
)
def test_a_controllers_bad_command_is_a_clear_error(make, message):
    from blabench.errors import SolverError

    inst = blabench.generate("convex", robots=3, seed=1)
    pc, a = plan(inst)
    with pytest.raises(SolverError, match=message):
        blabench.simulate(inst, a, pc, controller=_Garbage(make))


def test_something_that_is_not_a_controller_is_refused():
    inst = blabench.generate("convex", robots=3, seed=1)
    pc, a = plan(inst)
    with pytest.raises(InvalidInstanceError, match="controller: must be a motion method name"):
        blabench.simulate(inst, a, pc, controller=object())


def test_a_gap_just_wider_than_a_disc_is_routed_and_driven():
    from blabench.routes import DiscRoutes

    dr = 0.15
    half = 1.025 * dr  # a notch 2.05 DR wide: the coarse router closes it, the fine one not
    obj = [[-2, -1], [2, -1], [2, 1], [half, 1], [half, -0.5], [-half, -0.5], [-half, 1], [-2, 1]]
    inst = blabench.Instance(object=obj, robots=[[0, 2.5, 0]], tasks=[[0, -0.3, 0]], name="gap")
    assert DiscRoutes(inst.object, inst.tasks, dr).route([0, 2.5], 0) is None
    route = DiscRoutes(inst.object, inst.tasks, dr, fine=True).route([0, 2.5], 0)
    assert route is not None
    assert shapely.distance(shapely.LineString(route), shapely.Polygon(obj)) >= dr * (1 - 1e-9)
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    sim = blabench.simulate(inst, solvers.assign(pc.lengths, "linear"), pc)
    assert sim.status == "formed" and not motion_problems(inst, sim)


@pytest.mark.parametrize("across", [-3e-4, 1e-4, 4e-4])
def test_the_safety_filter_steps_onto_a_route_point_when_every_step_past_it_hits(across):
    # Above the mouth of a slot 2.0005 DR wide (slack 4e-5 a side), a hair off its
    # centre line: the route point is the mouth's centre, 0.002 below.  Every heading
    # at SR, SR/2, SR/4 (the proposal's and the route's) runs into a wall; only the
    # step onto the route point itself is safe.
    from blabench.motion import MOVE, SHORT, safety_filter

    dr, sr = 0.15, 0.24
    h = 2.0005 * dr / 2
    poly = np.array([[-2, -3], [2, -3], [2, 0], [h, 0], [h, -2], [-h, -2], [-h, 0], [-2, 0]], float)
    point = np.array([0.0, 0.009])
    pos = np.array([[across, 0.011]])
    to = point - pos[0]
    move, code = safety_filter(
        pos,
        np.array([-np.pi / 2]),  # proposed: straight down the slot, off its centre line
        np.array([sr]),
        np.array([[0.0, -1.9]]),  # its task-point, deep in the slot
        np.array([True]),
        np.array([True]),
        np.array([0]),
        np.array([0, 0]),
        np.zeros(0, np.int64),
        poly,
        dr,
        sr,
        blabench.Params().delta_theta,
        8,
        np.array([np.arctan2(to[1], to[0])]),
        np.array([np.hypot(*to)]),
    )
    assert code[0] in (MOVE, SHORT)
    np.testing.assert_allclose(pos[0] + move[0], point, atol=1e-15)
    seg = shapely.LineString([pos[0], pos[0] + move[0]])
    assert shapely.distance(seg, shapely.Polygon(poly)) >= dr


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 8),
    heading=st.floats(-np.pi, np.pi),
    length=st.floats(1e-3, 0.24),
)
def test_the_moment_step_stops_where_its_disc_would_touch_a_standing_one(seed, k, heading, length):
    # Shapely distances: the step cut short keeps 2 DR from every standing disc, and
    # is cut only where a step a hair longer would come nearer (or the disc touches
    # one already ahead, when the filter slides it round).
    from types import SimpleNamespace

    from solvers.motion.moment import Moment

    p = blabench.Params()
    rng = np.random.default_rng(seed)
    others = rng.uniform(-0.7, 0.7, (k, 2))
    others = others[np.linalg.norm(others, axis=1) > 2 * p.DR * (1 + 1e-6)]
    pos = np.vstack([[0.0, 0.0], others])
    reached = np.r_[False, rng.random(len(others)) < 0.7]
    world = SimpleNamespace(params=p, pos=pos, reached=reached)
    headings = np.full(len(pos), heading)
    out = Moment._short_of_standing(world, headings, np.full(len(pos), length))
    np.testing.assert_array_equal(out[reached], length)  # only robots on their way are cut
    assert 0 <= out[0] <= length
    u = np.array([np.cos(heading), np.sin(heading)])
    standing = shapely.points(pos[reached])
    if not len(pos[reached]):
        assert out[0] == length
        return

    def clearance(t):
        return float(shapely.distance(shapely.LineString([pos[0], t * u]), standing).min())

    if out[0] < length:
        assert clearance(out[0]) >= 2 * p.DR * (1 - 1e-9)
        assert clearance(min(length, out[0] * (1 + 1e-6) + 1e-9)) < 2 * p.DR * (1 + 1e-9)
    elif clearance(length) < 2 * p.DR * (1 - 1e-9):
        # uncut yet hitting: only a disc touching already (within 1e-3 DR of contact)
        gaps = np.linalg.norm(pos[reached], axis=1) - 2 * p.DR
        assert gaps.min() < 2e-3 * p.DR


@pytest.mark.parametrize("scale", [1e-4, 1.0, 1e5])
@pytest.mark.parametrize(
    "spacing, start, codes",
    [
        (2.0, (0.0, 1e-3), ["ARRIVE"]),
        (2.0, (2e-9, 1e-3), ["SHORT", "ARRIVE"]),
        (2.0, (2e-7, 1e-3), ["SHORT", "ARRIVE"]),
        (2.015, (0.5, 1.43), ["SHORT", "ARRIVE"]),
    ],
)
def test_a_robot_refused_by_a_standing_neighbour_steps_sideways_onto_the_way_in(
    scale, spacing, start, codes
):
    # The middle robot of a row of points ``spacing`` DR apart, standing neighbours on
    # either side, starts at ``start`` (in DR from its point).  Points 2 DR apart (discs
    # touching, as the instance format allows): straight above its point it steps onto
    # it, ending as near its neighbours as the points lie (the filter asked 2 DR
    # (1 + 1e-9) of every step, so no robot could fill such a row); a hair towards one
    # neighbour (still 2 DR off it), the straight step in passes nearer it than the
    # points lie, by DR (off / 1e-3)**2.  Points 2.015 DR apart, coming from below and
    # aside, it passes 1.9 DR from one (tester-34's box, where a robot circled its point
    # for good).  Refused, the filter steps it sideways onto the line square to the row,
    # then onto its point.  Every step keeps the discs as far apart as the points lie
    # (shapely), at every scale.
    from blabench import motion

    dr, sr = 0.15 * scale, 0.24 * scale
    row = [[0.0, 0.0], [-spacing * dr, 0.0], [spacing * dr, 0.0]]
    pos, goal = np.array([[start[0] * dr, start[1] * dr], *row[1:]]), np.array(row)
    done = []
    for _ in range(2):
        move, code = motion.safety_filter(
            pos,
            np.full(3, -np.pi / 2),
            np.full(3, sr),
            goal,
            np.ones(3, bool),
            np.array([True, False, False]),
            np.arange(3),
            np.array([0, 2, 2, 2]),
            np.array([1, 2]),
            np.array([[-1.0, -1], [1, -1], [1, -0.5], [-1, -0.5]]) * scale,
            dr,
            sr,
            blabench.Params().delta_theta,
            45,
            np.full(3, -np.pi / 2),
            np.zeros(3),
        )
        step = shapely.LineString([pos[0], pos[0] + move[0]])
        assert float(shapely.distance(step, shapely.points(goal[1:])).min()) >= 2 * dr * (1 - 1e-12)
        done.append(int(code[0]))
        pos = pos.copy()
        pos[0] = pos[0] + move[0]
        if code[0] == motion.ARRIVE:
            break
    assert done == [getattr(motion, c) for c in codes]
    np.testing.assert_array_equal(pos[0], goal[0])


@pytest.mark.parametrize("scale", [1e-4, 1.0, 1e5])
def test_the_motion_check_lets_discs_touch_by_the_instance_formats_fraction(scale):
    # Two discs (2 DR) apart less 5e-10 of DR pass, less 3e-9 of DR fail, at any scale,
    # in the independent check and in the run's own count of collisions
    # (an absolute 1e-9 passed an overlap of 7e-5 of DR at 1e-4 times the size, and
    # failed 7e-14 of DR at 1e5 times).
    inst = blabench.generate("convex", robots=2, seed=0)
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc)
    p, big = inst.params, scaled(inst, scale)
    pcs = solvers.path_costs(big, "csgraph-dijkstra")
    scaled_sim = blabench.simulate(big, solvers.assign(pcs.lengths, "linear"), pcs)
    assert scaled_sim.touch == pytest.approx(1e-9 * p.DR * scale, rel=1e-12)
    for short, flagged in ((5e-10, False), (3e-9, True)):
        poses = sim.poses.copy()
        poses[:, :, :2] *= scale
        poses[:, 1, :2] = poses[:, 0, :2] + [2 * p.DR * scale * (1 - short / 2), 0]
        run = blabench.Simulation(**{**sim.__dict__, "poses": poses})
        found = [q for q in motion_problems(big, run) if "apart, less than 2 DR" in q]
        assert bool(found) == flagged, (short, found)
        # and the run's own count (the ``collisions`` field) judges alike
        touching = dataclasses.replace(scaled_sim, min_robot_clearance=-short * p.DR * scale)
        assert touching.collisions == int(flagged)


@pytest.mark.parametrize("scale", [1e-4, 1.0, 1e5])
def test_a_route_point_round_a_standing_disc_is_kept_until_reached(scale):
    # A route P -> C -> N round a robot standing at S (its legs 2.11 DR off it), the
    # straight way P -> N 1 DR off it: once within ``passed`` of C the robot drops C
    # (and the object is far), unless that way would graze the standing disc; at C
    # itself it goes on.  Dropped, the robot between two standing neighbours 2.1 DR off
    # its point (tester-32's E) came in along a leg into one of them, and stalled.
    from blabench.motion import advance_waypoints

    dr = 1.0 * scale
    wp = np.array([[0.0, 2.3], [3.0, 1.0]]) * scale  # C, N
    far = np.array([[50.0, 50], [51, 50], [51, 51], [50, 51]]) * scale
    standing = np.array([[0.0, 0.0]]) * scale

    def cur_after(at, standing):
        cur = np.array([0])
        advance_waypoints(
            np.array([at]) * scale, np.array([True]), cur, np.array([1]), wp, far,
            dr, 4.0 * scale, standing, 2 * dr * (1 - 1e-9),
        )  # fmt: skip
        return int(cur[0])

    assert cur_after([-3.0, 1.0], np.zeros((0, 2))) == 1  # nothing standing: C dropped
    assert cur_after([-3.0, 1.0], standing) == 0  # P -> N grazes S: C kept
    assert cur_after([-3.0, 4.0], standing) == 1  # P -> N clear of S: C dropped
    assert cur_after([0.0, 2.3 - 1e-4], standing) == 1  # at C: on to N


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_a_disc_may_touch_the_object_as_the_instance_format_lets_it(scale):
    # A task-point exactly DR from a box's wall, and one deep in a slot exactly 2 DR
    # wide (tester-36's): the instance format lets a disc touch the object (to 1e-9 DR),
    # so validation accepts both, and the robot must get there.  Asked for DR (1 + 1e-9)
    # off the object, the filter let no robot onto the first (either controller) nor
    # into the second.
    box = blabench.Instance(
        object=np.array([[2.0, 0], [2, 2], [0, 2], [0, 0]]) * scale,
        robots=np.array([[-1.0, 3, 0]]) * scale,
        tasks=np.array([[1.0, 2.15, 0]]) * scale,
        params=blabench.Params(DR=0.15 * scale, SR=0.24 * scale, DS=1.2 * scale),
    )
    slot = blabench.Instance(
        object=np.array(
            [[2.0, 2], [2, 0], [0, 0], [0, 2], [0.85, 2], [0.85, 0.6], [1.15, 0.6], [1.15, 2]]
        )
        * scale,  # fmt: skip
        robots=np.array([[1.0, 3.2, -np.pi / 2]]) * scale,
        tasks=np.array([[1.0, 0.76, -np.pi / 2]]) * scale,
        params=box.params,
    )
    for inst, controllers in ((box, ("moment", "orca")), (slot, ("moment",))):
        pc, a = plan(inst)
        for controller in controllers:
            sim = blabench.simulate(inst, a, pc, controller=controller)
            assert sim.status == "formed", (controller, sim.stall_detail)
            assert not motion_problems(inst, sim), controller


@pytest.mark.parametrize("delta_theta", [np.pi, 3.14159, 2.0, 1.0])
def test_the_filter_never_turns_past_max_deviation(delta_theta):
    # A robot 0.15 short of a wall proposes a full step into it.  With delta_theta
    # over max_deviation (pi / 2) no turn of it is allowed: the half step ahead is
    # taken, not a full one turned round (tester-35's delta_theta = pi went back a
    # full step, then on again, for good: max_deviation / delta_theta was rounded).
    from blabench.world import Command, World

    inst = blabench.Instance(
        object=[[1, -1], [3, -1], [3, 1], [1, 1]],
        robots=[[0.7, 0, 0]],
        tasks=[[0.7, 3, 0]],
        params=blabench.Params(delta_theta=delta_theta),
    )
    w = World(inst, np.arange(1), np.array([[3.0]]), 100)
    w.step(Command(heading=np.array([0.0])))  # at SR 0.24 its disc would reach 1.09
    moved = w.pos[0] - [0.7, 0]
    if delta_theta <= w.options["max_deviation"]:  # one turn allowed: a full step, turned
        assert np.isclose(abs(np.arctan2(moved[1], moved[0])), delta_theta)
        assert np.isclose(np.hypot(*moved), inst.params.SR)
    else:
        np.testing.assert_allclose(moved, [inst.params.SR / 2, 0], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 400),
    q=st.integers(0, 400),
    span=st.sampled_from([1, 50, 250_000, 2**40]),  # a table, and too wide for one
)
def test_pair_membership_is_numpys_isin(seed, n, q, span):
    from blabench.world import _among

    rng = np.random.default_rng(seed)
    known = rng.integers(0, span, n)
    codes = np.concatenate([rng.integers(-5, span + 5, q), known[: q // 2]])
    np.testing.assert_array_equal(_among(codes, known), np.isin(codes, known))
