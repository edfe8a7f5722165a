"""Simulator benchmarks: a paper-like formation end to end, and the cost per step as m grows.

Targets (measured, not asserted): a whole run at m = 43 within 3 s; one step of the
world at m = 500 within 50 ms.
"""

import pytest

import blabench
import solvers


def _planned(shape, m, seed=1, layout="around", paths="two-direction"):
    inst = blabench.generate(shape, robots=m, seed=seed, layout=layout)
    pc = solvers.path_costs(inst, paths)
    return inst, pc, solvers.assign(pc.lengths, "bottleneck-linear")


@pytest.mark.parametrize("shape", ["hook", "cross", "star"])
def test_paper_like_43_robots_to_formation(benchmark, shape):
    inst, pc, a = _planned(shape, 43)
    benchmark.group = "simulate 43 robots to formation"
    sim = benchmark.pedantic(blabench.simulate, args=(inst, a, pc), rounds=3, iterations=1)
    benchmark.extra_info.update(shape=shape, m=43, steps=sim.steps, status=sim.status)
    assert sim.status == "formed"


@pytest.mark.parametrize("shape", ["comb", "hook"])
def test_motion_suite_run_43_robots(benchmark, shape):
    """A whole run of the motion suite at m = 43: clustered robots, csgraph paths, moment."""
    inst, pc, a = _planned(shape, 43, layout="side", paths="csgraph-dijkstra")
    benchmark.group = "simulate 43 robots, side layout (motion suite; target <= 3 s)"
    sim = benchmark.pedantic(
        blabench.simulate,
        args=(inst, a, pc),
        kwargs={"controller": "moment"},
        rounds=3,
        iterations=1,
    )
    benchmark.extra_info.update(
        shape=shape,
        m=43,
        layout="side",
        steps=sim.steps,
        status=sim.status,
        free_motion_bound=sim.free_motion_bound,
        **sim.counts,
    )
    assert sim.steps >= 1


WARM_STEPS, STEP_ROUNDS = 5, 20


@pytest.mark.parametrize("layout", ["around", "side"])
@pytest.mark.parametrize("shape", ["random", "convex"])
def test_one_world_step_m500(benchmark, shape, layout):
    """One step of the world at m = 500 (routes, arrival order, controller, step), warmed up.

    Each round is the next step of the same run (steps 6 to 25), so the median is that of
    a run's early steps, while most robots are still on their way.  In the side layout
    the robots start clustered on one side: many routes round standing discs.
    """
    from blabench.simulation import check_options
    from blabench.world import World

    inst, pc, a = _planned(shape, 500, layout=layout, paths="csgraph-dijkstra")
    controller = solvers.get("motion", "moment")
    world = World(inst, a.task_of, pc.lengths, 10_000)
    controller.start(world, **check_options({}, controller.options))

    def one_step():
        world._update_routes()
        world._update_order()
        world.step(controller.command(world))

    for _ in range(WARM_STEPS):
        one_step()
    benchmark.group = "one world step at m = 500 (target <= 50 ms)"
    benchmark.pedantic(one_step, rounds=STEP_ROUNDS, iterations=1)
    benchmark.extra_info.update(
        shape=shape,
        layout=layout,
        m=500,
        steps=world.step_no,
        arrived=int(world.aligned.sum()),
        **world.counts,
    )
    assert world.step_no > WARM_STEPS  # one round when benchmarks are disabled


STEPS = 30


@pytest.mark.parametrize("m", [50, 100, 200, 500])
def test_cost_per_step(benchmark, m):
    inst, pc, a = _planned("convex", m, layout="side")
    benchmark.group = f"simulate {STEPS} steps (per-step cost vs m)"
    sim = benchmark.pedantic(
        blabench.simulate, args=(inst, a, pc), kwargs={"max_steps": STEPS}, rounds=3, iterations=1
    )
    benchmark.extra_info.update(m=m, steps=sim.steps, per_step_ms=1e3 * sim.seconds / sim.steps)
    assert sim.steps <= STEPS


def test_small_whole_suite(benchmark, tmp_path):
    """A whole (tiny) suite through the runner: cells, store, export."""
    from blabench.runner import run_suite
    from blabench.store import Store
    from blabench.suite import load_suite

    suite_file = tmp_path / "tiny.toml"
    suite_file.write_text("""
name = "tiny"
repeats = 1
warmup = 0
[[instances]]
generate = { shape = "hook", robots = 10, seed = 1 }
[solvers]
paths = ["two-direction", "csgraph-dijkstra"]
assignment = ["linear", "bottleneck-linear"]
simulate = ["bottleneck-linear"]
""")
    suite = load_suite(suite_file)
    benchmark.group = "whole suite (tiny)"

    def run(k=[0]):  # noqa: B006 - a fresh output folder per round
        k[0] += 1
        out = tmp_path / f"out{k[0]}"
        counts = run_suite(suite, out)
        with Store(out) as store:
            store.export()
        return counts

    counts = benchmark.pedantic(run, rounds=3, iterations=1)
    assert counts["ok"] == counts["total"] == 5
