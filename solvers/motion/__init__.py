"""Motion controllers: steer the robots of an instance to their assigned task-points.

``moment`` is the paper's artificial-moment controller, rebuilt; ``orca`` is the
ORCA baseline through the peer ``pyrvo``.  Both are driven through the shared
world (:mod:`blabench.world`) by :func:`blabench.simulate`, and return a
:class:`blabench.simulation.Simulation` scored by blabench's own metrics.
"""

from solvers.motion import moment, orca  # noqa: F401 - imported to register
from solvers.motion.base import MotionSolver

__all__ = ["MotionSolver"]
