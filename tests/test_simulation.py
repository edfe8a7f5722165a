"""The motion simulator: safety over every whole step, arrival, diagnosis, bad input."""

import json

import numpy as np
import pytest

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


def random_cases(count=200):
    shapes = list(SHAPES)
    for k in range(count):
        yield shapes[k % len(shapes)], LAYOUTS[(k // len(shapes)) % 2], 1 + (k * 17) % 60, k


@pytest.mark.parametrize("chunk", range(4))
def test_invariants_on_200_random_instances(chunk):
    cases = list(random_cases())[chunk::4]
    formed = 0
    for shape, layout, m, seed in cases:
        inst = blabench.generate(shape, robots=m, seed=seed, layout=layout)
        pc, a = plan(inst)
        sim = blabench.simulate(inst, a, pc, max_steps=300)
        problems = motion_problems(inst, sim)
        assert not problems, (inst.name, problems[:3])
        assert sim.status in ("formed", "stalled")
        assert sim.status == "formed" or set(sim.stalled.values()) <= {"deadlock", "livelock",
                                                                       "step cap"}
        assert (sim.travelled >= sim.planned - 1e-9)[sim.arrival_step >= 0].all()
        assert sim.collisions == 0
        formed += sim.status == "formed"
    assert formed >= 0.6 * len(cases)


# The paper's kind: robots all round an object, m = 23, 32 and 43 (its Figs. 3-5); every shape.
PAPER_KIND = [(shape, m) for shape in SHAPES for m in (23, 32, 43)]


@pytest.mark.parametrize(("shape", "m"), PAPER_KIND)
def test_paper_kind_instances_form(shape, m):
    inst = blabench.generate(shape, robots=m, seed=1)
    pc, a = plan(inst)
    sim = blabench.simulate(inst, a, pc)
    assert sim.status == "formed", sim.stalled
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
    assert main(["simulate", str(path), "--paths", "two-direction", "--assign",
                 "bottleneck-linear", "--json", "--plot", str(png), "--trajectory", str(npz),
                 "--gif", str(gif)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"status", "steps", "collisions", "min_clearance", "travelled", "planned"}
    assert out["status"] == "formed" and out["collisions"] == 0
    data = np.load(npz)
    assert data["poses"].shape == (out["steps"] + 1, 8, 3) and data["task_of"].shape == (8,)
    assert png.read_bytes()[:4] == b"\x89PNG" and gif.read_bytes()[:3] == b"GIF"


@pytest.mark.parametrize("argv", [["--plot", "x.jpg"], ["--controller", "teleport"],
                                  ["--trajectory", "t.npy"]])
def test_cli_simulate_bad_options(tmp_path, capsys, argv):
    inst = blabench.generate("hook", robots=3, seed=5)
    path = blabench.save_instance(inst, tmp_path / "h.json")
    argv = [a if not a.startswith(("x.", "t.")) else str(tmp_path / a) for a in argv]
    assert main(["simulate", str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.json"]
