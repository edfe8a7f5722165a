"""blabench: assigning and driving robots into transport formations.

The core package: instances, geometry, the generator, the data types that flow
between solvers (PathCosts, Assignment, Simulation), the motion simulator and
the command line.  It knows no solver; the interchangeable solvers live in the
``solvers`` package.
"""

from importlib import import_module

from blabench import errors

# The rest of the API is loaded on first use (PEP 562): it brings numba and scipy,
# which the command line's --help and its light commands need not wait for.
_LAZY = {
    "generate": "blabench.generator",
    **dict.fromkeys(
        ("SCHEMA", "Instance", "Params", "load_instance", "save_instance"), "blabench.instance"
    ),
    **dict.fromkeys(("Simulation", "simulate"), "blabench.simulation"),
}

__all__ = [
    "SCHEMA",
    "Instance",
    "Params",
    "Simulation",
    "errors",
    "generate",
    "load_instance",
    "save_instance",
    "simulate",
]
__version__ = "0.1.0"


_MODULES = {
    "assignment",
    "benchcheck",
    "child",
    "cli",
    "generator",
    "geometry",
    "instance",
    "motion",
    "paths",
    "plotting",
    "report",
    "runner",
    "simulation",
    "store",
    "suite",
    "threads",
    "validate",
    "visgraph",
}


def __getattr__(name: str):
    """Import a name of the API (or a submodule, as an eager package would have) on first use."""
    if name in _MODULES:
        return import_module(f"blabench.{name}")
    if name not in _LAZY:
        raise AttributeError(f"module 'blabench' has no attribute {name!r}")
    value = getattr(import_module(_LAZY[name]), name)
    globals()[name] = value  # once only
    return value


def __dir__() -> list[str]:
    """The module's names, the ones not loaded yet among them."""
    return sorted({*globals(), *_LAZY})
