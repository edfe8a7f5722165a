"""The solver plugin interface, shared by both families (after benchopt).

A solver is a small class: a ``name``, a ``family``, a ``parameters`` grid (the
first value of each is the default), the ``requirements`` it imports and an
``install`` hint.  ``prepare`` does the untimed set-up and ``solve`` the timed
work; ``run`` times both and returns the family's result type.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any, ClassVar

from blabench.errors import SolverUnavailableError, UnknownMethodError

__all__ = ["Solver", "method_name", "RUN_PARAMETERS"]

RUN_PARAMETERS: dict[str, tuple[Any, ...]] = {"threads": ("all", 1)}
"""Parameters every solver takes: ``threads=1`` runs its compiled kernels (numba,
BLAS) on one thread, the way a single-threaded rival runs."""


def method_name(name: str, params: dict[str, Any]) -> str:
    """The method string ``name[k=v,...]`` of a solver with non-default parameters."""
    if not params:
        return name
    return name + "[" + ",".join(f"{k}={v}" for k, v in params.items()) + "]"


class Solver:
    """Base class of every solver.

    Subclasses set the class attributes and implement ``prepare`` and ``solve``.
    """

    name: ClassVar[str]
    family: ClassVar[str]
    parameters: ClassVar[dict[str, tuple[Any, ...]]] = {}
    requirements: ClassVar[tuple[str, ...]] = ()
    install: ClassVar[str] = ""
    # packages that only some parameter values need: {("backend", "lap"): ("lap",)}
    parameter_requirements: ClassVar[dict[tuple[str, Any], tuple[str, ...]]] = {}
    exact: ClassVar[bool] = True
    summary: ClassVar[str] = ""

    def __init__(self, **params: Any) -> None:
        self.params = self.check_params(params)
        reason = self.unavailable_reason()
        if reason:
            raise SolverUnavailableError(f"method {self.name!r} cannot run here: {reason}")
        for (key, value), packages in self.parameter_requirements.items():
            missing = [r for r in packages if importlib.util.find_spec(r) is None]
            if self.params[key] == value and missing:
                raise SolverUnavailableError(
                    f"{self.name}[{key}={value}] needs {', '.join(missing)}; install with: "
                    'pip install "blabench[peers]"'
                )

    @classmethod
    def check_params(cls, params: dict[str, Any]) -> dict[str, Any]:
        """Check parameters against the grid; return all of them, defaults filled in.

        Raises
        ------
        UnknownMethodError
            On an unknown parameter or a value outside the grid.
        """
        grids = cls.grids()
        for key, value in params.items():
            if key not in grids:
                raise UnknownMethodError(
                    f"{cls.name!r} has no parameter {key!r} (parameters: {', '.join(grids)})",
                    field="method",
                    value=key,
                )
            grid = grids[key]
            if all(isinstance(g, int | float) and not isinstance(g, bool) for g in grid):
                # A numeric parameter (e.g. a time limit) takes any finite positive number.
                if (
                    isinstance(value, bool)
                    or not isinstance(value, int | float)
                    or not math.isfinite(value)
                    or value <= 0
                ):
                    raise UnknownMethodError(
                        f"{cls.name}[{key}] must be a finite positive number, got {value!r}",
                        field="method",
                        value=value,
                    )
            elif value not in grid:
                raise UnknownMethodError(
                    f"{cls.name}[{key}] must be one of {', '.join(map(str, grid))}, got {value!r}",
                    field="method",
                    value=value,
                )
        return {k: params.get(k, grid[0]) for k, grid in grids.items()}

    @classmethod
    def grids(cls) -> dict[str, tuple[Any, ...]]:
        """The solver's own parameters and those of every solver (:data:`RUN_PARAMETERS`)."""
        return {**cls.parameters, **RUN_PARAMETERS}

    @property
    def method(self) -> str:
        """The full method string, naming the parameters that differ from the defaults."""
        return self._method(self.params)

    @classmethod
    def method_of(cls, params: dict[str, Any]) -> str:
        """The method string of these parameters: one string for one solver.

        Defaults are left out, so ``linear[backend=scipy]`` is ``linear``.

        Raises
        ------
        UnknownMethodError
            On an unknown parameter or a value outside the grid.
        """
        return cls._method(cls.check_params(params))

    @classmethod
    def _method(cls, params: dict[str, Any]) -> str:
        grids = cls.grids()
        return method_name(cls.name, {k: v for k, v in params.items() if v != grids[k][0]})

    @classmethod
    def unavailable_reason(cls) -> str | None:
        """Why this solver cannot run here (a missing package), or None."""
        missing = [r for r in cls.requirements if importlib.util.find_spec(r) is None]
        if missing:
            return f"needs {', '.join(missing)}; install with: {cls.install}"
        return None

    def skip(self, problem: Any) -> str | None:
        """Why this solver declines this problem (e.g. too large for a peer), or None."""
        return None

    def prepare(self, problem: Any) -> None:  # pragma: no cover - interface
        """Untimed set-up for one problem."""
        raise NotImplementedError

    def solve(self) -> Any:  # pragma: no cover - interface
        """The timed work on the prepared problem."""
        raise NotImplementedError
