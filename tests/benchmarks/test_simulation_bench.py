"""Simulator benchmarks: a paper-like formation end to end, and the cost per step as m grows."""

import pytest

import blabench
import solvers


def _planned(shape, m, seed=1, layout="around"):
    inst = blabench.generate(shape, robots=m, seed=seed, layout=layout)
    pc = solvers.path_costs(inst, "two-direction")
    return inst, pc, solvers.assign(pc.lengths, "bottleneck-linear")


@pytest.mark.parametrize("shape", ["hook", "cross", "star"])
def test_paper_like_43_robots_to_formation(benchmark, shape):
    inst, pc, a = _planned(shape, 43)
    benchmark.group = "simulate 43 robots to formation"
    sim = benchmark.pedantic(blabench.simulate, args=(inst, a, pc), rounds=3, iterations=1)
    benchmark.extra_info.update(shape=shape, m=43, steps=sim.steps, status=sim.status)
    assert sim.status == "formed"


STEPS = 30


@pytest.mark.parametrize("m", [50, 100, 200, 500])
def test_cost_per_step(benchmark, m):
    inst, pc, a = _planned("convex", m, layout="side")
    benchmark.group = f"simulate {STEPS} steps (per-step cost vs m)"
    sim = benchmark.pedantic(blabench.simulate, args=(inst, a, pc),
                             kwargs={"max_steps": STEPS}, rounds=3, iterations=1)
    benchmark.extra_info.update(m=m, steps=sim.steps, per_step_ms=1e3 * sim.seconds / sim.steps)
    assert sim.steps <= STEPS
