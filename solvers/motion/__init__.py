"""Motion controllers: drive the robots of an instance to their assigned task-points.

``moment`` is blabench's own artificial-moment controller
(:func:`blabench.simulate`); ``orca`` is the ORCA baseline through the peer
``pyrvo``.  Both return a :class:`blabench.simulation.Simulation`, scored by
blabench's own metrics.
"""

from solvers.motion import moment, orca  # noqa: F401 - imported to register
from solvers.motion.base import MotionSolver

__all__ = ["MotionSolver"]
