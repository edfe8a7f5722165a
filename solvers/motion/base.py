"""The motion family: (instance, assignment, path costs) in, a Simulation out."""

from __future__ import annotations

from typing import ClassVar

from solvers.base import Solver

__all__ = ["MotionSolver"]


class MotionSolver(Solver):
    """Base class of motion controllers; ``run`` returns a ``blabench.Simulation``."""

    family: ClassVar[str] = "motion"

    def run(self, instance, assignment, path_costs, **options):  # pragma: no cover - interface
        """Drive every robot to its task-point."""
        raise NotImplementedError
