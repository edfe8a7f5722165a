"""The solver registry: method strings, availability and third-party plugins.

Built-in solvers register themselves when their family package is imported;
third-party solvers register through the entry-point group ``blabench.solvers``
(each entry point names a :class:`~solvers.base.Solver` subclass).  A solver
whose optional package is missing stays listed, as unavailable with its install
hint; an entry point that fails to load is listed the same way.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from blabench.errors import UnknownMethodError
from solvers.base import Solver

__all__ = [
    "MethodInfo",
    "register",
    "parse_method",
    "get",
    "solver_class",
    "available",
    "snapshot",
    "restore",
    "ENTRY_POINT_GROUP",
]

ENTRY_POINT_GROUP = "blabench.solvers"
FAMILIES = ("paths", "assignment", "motion")

_REGISTRY: dict[str, dict[str, type[Solver]]] = {f: {} for f in FAMILIES}
_BROKEN: list[tuple[str, str]] = []  # (entry point, reason)
_plugins_loaded = False

_METHOD = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9_.-]*)\s*(?:\[(.*)\])?\s*$")


@dataclass(frozen=True)
class MethodInfo:
    """One row of :func:`available`."""

    name: str
    family: str
    available: bool
    reason: str
    parameters: dict[str, tuple[Any, ...]]
    exact: bool
    summary: str
    objective: str | None = None  # what an assignment method minimises (AssignmentSolver)


def register(cls: type[Solver]) -> type[Solver]:
    """Class decorator: add a solver to the registry of its family."""
    if cls.family not in _REGISTRY:
        raise ValueError(f"unknown solver family {cls.family!r}")
    _REGISTRY[cls.family][cls.name] = cls
    return cls


def snapshot() -> dict[str, Any]:
    """The registry as it is in this process, plugins loaded, to :func:`restore` in another.

    The serial runner gives it to its child process, so that a solver registered at
    run time (a user's, a test's) runs there too.
    """
    _load_plugins()
    return {"solvers": {f: dict(v) for f, v in _REGISTRY.items()}, "broken": list(_BROKEN)}


def restore(saved: dict[str, Any]) -> None:
    """Make this process's registry the one of a :func:`snapshot`."""
    global _plugins_loaded
    _REGISTRY.clear()
    _REGISTRY.update(saved["solvers"])
    _BROKEN[:] = saved["broken"]
    _plugins_loaded = True


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, Solver)):
                raise TypeError(f"{ep.value} is not a Solver subclass")
            register(cls)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the listing
            _BROKEN.append((ep.name, f"{type(exc).__name__}: {exc}"))


def _value(text: str) -> Any:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_method(text: str) -> tuple[str, dict[str, Any]]:
    """Split ``name[k=v,...]`` into the name and its parameters.

    Examples
    --------
    >>> parse_method("two-direction[variant=literal]")
    ('two-direction', {'variant': 'literal'})
    """
    match = _METHOD.match(text) if isinstance(text, str) else None
    if not match:
        raise UnknownMethodError(
            f"not a method string: {text!r} (expected name or name[k=v])",
            field="method",
            value=text,
        )
    name, inner = match.groups()
    params: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in (inner or "").split(","))):
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise UnknownMethodError(
                f"parameter {item!r} in {text!r} is not k=v", field="method", value=text
            )
        if key.strip() in params:
            raise UnknownMethodError(
                f"parameter {key.strip()!r} is given twice in {text!r}", field="method", value=text
            )
        params[key.strip()] = _value(raw.strip())
    return name, params


def solver_class(family: str, method: str) -> type[Solver]:
    """The solver class of a method string, its parameters checked (no availability check).

    Raises
    ------
    UnknownMethodError
        If no solver of the family has that name or parameter.
    """
    _load_plugins()
    name, params = parse_method(method)
    try:
        cls = _REGISTRY[family][name]
    except KeyError:
        known = ", ".join(sorted(_REGISTRY.get(family, {})))
        raise UnknownMethodError(
            f"unknown {family} method {name!r} (known: {known})", field="method", value=method
        ) from None
    cls.check_params(params)
    return cls


def get(family: str, method: str) -> Solver:
    """A ready solver instance for a method string.

    Raises
    ------
    UnknownMethodError
        If no solver of the family has that name or parameter.
    SolverUnavailableError
        If the solver exists but cannot run here (a missing optional package).
    """
    cls = solver_class(family, method)
    return cls(**parse_method(method)[1])


def available(family: str | None = None) -> list[MethodInfo]:
    """Every registered method of a family (or of all), with whether it can run here.

    Returns
    -------
    list of MethodInfo
        Sorted by family, then name.  A method that cannot run has
        ``available=False`` and a ``reason`` with its install hint.
    """
    _load_plugins()
    if family is not None and family not in _REGISTRY:
        raise UnknownMethodError(
            f"unknown family {family!r} (families: {', '.join(FAMILIES)})",
            field="family",
            value=family,
        )
    rows = []
    for fam in [family] if family else FAMILIES:
        for name, cls in sorted(_REGISTRY[fam].items()):
            reason = cls.unavailable_reason()
            rows.append(
                MethodInfo(
                    name,
                    fam,
                    reason is None,
                    reason or "",
                    dict(cls.parameters),
                    cls.exact,
                    cls.summary,
                    getattr(cls, "objective", None),
                )
            )
    for ep_name, reason in _BROKEN:
        rows.append(
            MethodInfo(
                ep_name,
                "?",
                False,
                f"plugin failed to load: {reason}",
                {},
                False,
                "third-party plugin",
            )
        )
    return rows
