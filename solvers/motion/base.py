"""The motion family: controllers that steer robots through the shared world.

A controller is a :class:`MotionSolver` with two methods: ``start(world,
**options)`` once and ``command(world)`` every step, returning a
:class:`blabench.world.Command` (a direction and a step length per robot).
The world (:mod:`blabench.world`) does the rest alike for every controller:
routes, arrival order, the swept safety check, arrival, turning in place and
the stall diagnosis.  A third party adds one by subclassing and registering it
(``solvers.register``, or the ``blabench.solvers`` entry point).
"""

from __future__ import annotations

from typing import ClassVar

from solvers.base import Solver

__all__ = ["MotionSolver"]


class MotionSolver(Solver):
    """Base class of motion controllers; ``run`` returns a ``blabench.Simulation``.

    Attributes
    ----------
    options : dict
        The controller's own options: name → (default, lo, hi).
    """

    family: ClassVar[str] = "motion"
    options: ClassVar[dict[str, tuple[float, float, float]]] = {}

    def start(self, world, **options: float) -> None:
        """Set up for one run (``options`` checked against :attr:`options`, defaults filled)."""
        self.opt = options

    def command(self, world):  # pragma: no cover - interface
        """The proposed step of every robot (a ``blabench.world.Command``)."""
        raise NotImplementedError

    def run(self, instance, assignment, path_costs, **options):
        """Drive every robot to its task-point (:func:`blabench.simulate` with this controller)."""
        from blabench.simulation import simulate
        from blabench.threads import limited_threads

        with limited_threads(self.params["threads"]):
            return simulate(instance, assignment, path_costs, controller=self, **options)
