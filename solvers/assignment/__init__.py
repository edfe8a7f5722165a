"""Assignment solvers: a square cost matrix → one task-point per robot.

Importing this package registers every built-in assignment solver.
"""

from solvers.assignment import (  # noqa: F401 - imported to register
    bottleneck,
    bottleneck_linear,
    bottleneck_linear_lp,
    bottleneck_linear_mip,
    elimination,
    linear,
)
from solvers.assignment.base import AssignmentSolver

__all__ = ["AssignmentSolver"]
