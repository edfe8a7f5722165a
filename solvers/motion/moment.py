"""``moment``: blabench's artificial-moment controller with its safety filter."""

from __future__ import annotations

from blabench.simulation import simulate
from solvers.motion.base import MotionSolver
from solvers.registry import register


@register
class Moment(MotionSolver):
    """The paper's improved artificial-moment controller (reconstructed; see blabench.simulate)."""

    name = "moment"
    summary = "artificial-moment controller with a swept safety filter (the paper's, rebuilt)"

    def run(self, instance, assignment, path_costs, **options):
        return simulate(instance, assignment, path_costs, **options)
