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
