"""The typed errors of blabench.

Every error a user can cause derives from :class:`BlabenchError`; the CLI turns
each into one ``error:`` line and exit status 2.  Errors about input carry the
``field`` (e.g. ``"robots"``), the ``index`` (``3`` or ``(3, 1)``, or ``None``)
and the offending ``value``, and name all three in their message.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = [
    "BlabenchError",
    "CacheError",
    "ClusterError",
    "FolderBusyError",
    "InvalidInstanceError",
    "InvalidMatrixError",
    "InvalidRunError",
    "InfeasibleError",
    "OutputError",
    "RunnerError",
    "StaleInstanceError",
    "SolverError",
    "StoreError",
    "SolverUnavailableError",
    "UnknownMethodError",
    "plain",
]


def plain(value: Any) -> str:
    """A value as a message prints it: ``nan``, ``1.5``, ``-inf``, ``3``, not ``np.float64(nan)``.

    A numpy scalar is shown as the Python number or bool it holds; anything else by
    its ``repr`` (a string quoted, so that its kind stays clear).
    """
    np = sys.modules.get("numpy")  # not imported here: a numpy value means it is loaded
    if np is not None and isinstance(value, np.generic) and value.dtype.kind in "biufc":
        value = value.item()  # a Python bool, int, float or complex
        if isinstance(value, np.generic):  # a long double has none: its digits
            return str(value)
    return repr(value)


class BlabenchError(Exception):
    """Base class of every error blabench raises on purpose."""


def _where(field: str | None, index: Any) -> str:
    if field is None:
        return ""
    if index is None:
        return field
    idx = index if isinstance(index, tuple) else (index,)
    return field + "".join(f"[{i}]" for i in idx)


class _FieldError(BlabenchError):
    """An error about one field of an input, at an optional index."""

    def __init__(
        self,
        message: str,
        *,
        field: str | None = None,
        index: Any = None,
        value: Any = None,
        source: str | None = None,
    ):
        self.field = field
        self.index = index
        self.value = value
        self.reason = message
        self.source = source
        prefix = [p for p in (source, _where(field, index)) if p]
        super().__init__(": ".join([*prefix, message]))

    def with_source(self, source: str) -> _FieldError:
        """The same error, its message prefixed by ``source`` (e.g. a file name)."""
        return type(self)(
            self.reason, field=self.field, index=self.index, value=self.value, source=source
        )


class InvalidInstanceError(_FieldError, ValueError):
    """An instance (file, dict or arrays) breaks the schema or the geometry rules."""


class InvalidMatrixError(_FieldError, ValueError):
    """A cost matrix is not square, holds NaN, or is otherwise unusable."""


class InvalidRunError(_FieldError, ValueError):
    """A saved run (``simulate --trajectory``) is unreadable or does not fit its instance."""


class InfeasibleError(_FieldError):
    """The request is well formed but has no solution.

    Examples: an object too small for m task-points, a cost matrix with no
    finite perfect matching.
    """


class ClusterError(BlabenchError):
    """A Dask cluster cannot be used: a malformed scheduler address, or none answers there."""


class RunnerError(BlabenchError):
    """A suite cannot be run as asked (its child process cannot start, say)."""


class StaleInstanceError(BlabenchError):
    """An instance file changed while a run used it, or a cached copy is not the instance."""


class SolverError(BlabenchError):
    """A solver failed on input it accepted (a bug or a numerical failure)."""


class FolderBusyError(BlabenchError):
    """A results folder is held by another run (one run writes a folder at a time)."""


class StoreError(BlabenchError):
    """A results store cannot be used: not an SQLite database, or not one of blabench's."""


class SolverUnavailableError(BlabenchError):
    """A solver cannot run here, usually because an optional package is missing."""


class UnknownMethodError(_FieldError, ValueError):
    """A method string names no registered solver, or a parameter it does not have."""


class CacheError(_FieldError):
    """A cached file (a saved visibility graph) is damaged or belongs to another instance.

    Nothing is wrong with the input: the cache is to be rebuilt.
    """


class OutputError(BlabenchError):
    """An output file cannot be written where asked without harm.

    Raised for an existing target that is not a regular file (a FIFO, a device,
    a socket, a folder) or is a symbolic link; ``path`` names it.
    """

    def __init__(self, message: str, path: str):
        self.path = path
        super().__init__(f"{path}: {message}")
