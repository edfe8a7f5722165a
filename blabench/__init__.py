"""blabench: assigning and driving robots into transport formations.

The core package: instances, geometry, the generator, the data types that flow
between solvers (PathCosts, Assignment, Simulation), the motion simulator and
the command line.  It knows no solver; the interchangeable solvers live in the
``solvers`` package.
"""

from blabench import errors
from blabench.generator import generate
from blabench.instance import SCHEMA, Instance, Params, load_instance, save_instance
from blabench.simulation import Simulation, simulate

__all__ = ["SCHEMA", "Instance", "Params", "Simulation", "errors", "generate", "load_instance",
           "save_instance", "simulate"]
__version__ = "0.1.0"
