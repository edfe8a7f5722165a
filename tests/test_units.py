"""The unit of length enters no decision: scaling every length by a power of two, which
floating point represents exactly, gives bit for bit the same paths, assignment and motion.

Other factors (1e-3, 1e4) change the rounding of every length by about one part in 1e15;
that may break exact ties between optimal assignments differently, and a multi-robot run
is then a different run.  What this pins down is that no absolute tolerance is hidden in
the geometry, the solvers or the world: any such constant fails here at 2**-10 or 2**30.
"""

import numpy as np
import pytest
from test_paths import scaled

import blabench
import solvers


def _run(inst, assign, controller):
    pc = solvers.path_costs(inst, method="two-direction")
    a = solvers.assign(pc.lengths, method=assign)
    return pc, a, blabench.simulate(inst, a, pc, controller=controller)


@pytest.mark.parametrize(
    ("shape", "layout", "assign", "controller"),
    [
        ("comb", "side", "bottleneck-linear", "moment"),
        ("random", "around", "linear", "moment"),
        ("star", "side", "bottleneck-linear", "orca"),
    ],
)
def test_a_power_of_two_unit_gives_the_same_run_bit_for_bit(shape, layout, assign, controller):
    inst = blabench.generate(shape, robots=12, seed=3, layout=layout)
    pc, a, sim = _run(inst, assign, controller)
    for s in (2.0**-10, 2.0**30):
        pc_s, a_s, sim_s = _run(scaled(inst, s), assign, controller)
        np.testing.assert_array_equal(pc_s.lengths / s, pc.lengths)
        np.testing.assert_array_equal(a_s.task_of, a.task_of)
        assert (sim_s.status, sim_s.steps) == (sim.status, sim.steps)
        np.testing.assert_array_equal(sim_s.task_of, sim.task_of)
        np.testing.assert_array_equal(sim_s.poses[..., :2] / s, sim.poses[..., :2])
        np.testing.assert_array_equal(sim_s.poses[..., 2], sim.poses[..., 2])
