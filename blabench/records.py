"""Typed records of the results store's rows, one dataclass per kind of cell.

The store keeps each cell as a row whose ``metrics`` and ``times`` are JSON (the
on-disk contract, :doc:`/results-store`); the runner writes them, and what reads them
back (the report) gets these records instead: each metric a typed attribute, ``None``
where a row predates it or its cell produced no result, and a simulate row's label
(``"<assignment>+<controller>"``) already split.  An assignment record carries the
objective its method declares (:attr:`solvers.assignment.AssignmentSolver.objective`),
read from the row where the runner recorded it, else from the solver registry.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

__all__ = [
    "CellRecord",
    "PathsRecord",
    "AssignRecord",
    "SimulationRecord",
    "record_of",
    "split_label",
    "declared_objective",
    "BOTTLENECK_OBJECTIVES",
]

BOTTLENECK_OBJECTIVES = ("max", "max-then-sum", "lexicographic")
"""The objectives whose optimum has the least largest cost, z*."""

DEFAULT_CONTROLLER = "moment"  # a simulate label of before the controller was named


@dataclass(frozen=True)
class CellRecord:
    """What every row has: which cell, how it ended, how long it took.

    Attributes
    ----------
    key : str
        The instance key (``name@tag``); ``instance`` is how a report names it.
    kind : str
        ``"paths"``, ``"assign"`` or ``"simulate"``.
    method : str
        The row's method column (a simulate row's ``assignment+controller``).
    status : str
        ``ok``, ``failed``, ``timeout`` or ``unavailable``.
    times : dict
        Seconds of every timed repeat by phase (``total`` the whole).
    m, n : int or None
        Robots and polygon vertices.
    shape, layout : str
        The instance's generator shape and robot layout (``"other"``, ``"around"``
        when unknown).
    delta_theta : float or None
        The instance's heading tolerance (rad), None when its file cannot be read.
    """

    key: str
    instance: str
    kind: str
    method: str
    status: str
    message: str = ""
    suite: str = ""
    run: int | None = None
    median_s: float | None = None
    times: dict[str, list[float]] = field(default_factory=dict)
    m: int | None = None
    n: int | None = None
    peak_rss_mb: float | None = None
    rss_start_mb: float | None = None
    shape: str = "other"
    layout: str = "around"
    delta_theta: float | None = None

    @property
    def ok(self) -> bool:
        """Whether the cell produced a result."""
        return self.status == "ok"

    def samples(self, phase: str = "total") -> list[float]:
        """The seconds of every timed repeat of ``phase`` (``total``: the whole time).

        A row of before repeats were kept has only its median (``median_s``,
        ``<phase>_s``): that one value.
        """
        if phase in self.times:
            return [float(x) for x in self.times[phase]]
        one = self.median_s if phase == "total" else getattr(self, f"{phase}_s", None)
        return [] if _missing(one) else [float(one)]


@dataclass(frozen=True)
class PathsRecord(CellRecord):
    """A path method's PCM on one instance, against the suite's reference PCM.

    ``max_abs_error`` and ``pcm_max`` are lengths in the instance's length units; the
    phase medians (``*_s``) seconds; ``phase_peak_mb`` and ``phase_added_mb`` MiB per
    phase (``visibility``, ``prepare``, ``search``).
    """

    reference: str = ""
    max_abs_error: float | None = None
    wrong_entries: int | None = None
    entries: int | None = None
    pcm_max: float | None = None
    visibility_s: float | None = None
    prepare_s: float | None = None
    search_s: float | None = None
    phase_peak_mb: dict[str, float] = field(default_factory=dict)
    phase_added_mb: dict[str, float] = field(default_factory=dict)

    @property
    def is_reference(self) -> bool:
        """Whether this is the reference method compared with its own PCM."""
        return self.method == self.reference


@dataclass(frozen=True)
class AssignRecord(CellRecord):
    """An assignment method on an instance's reference PCM.

    ``max_cost`` and ``sum_cost`` are lengths in the instance's length units;
    ``certified`` says whether the method's certificate was checked and proves it
    optimal for its ``objective``.
    """

    objective: str | None = None
    max_cost: float | None = None
    sum_cost: float | None = None
    sorted_costs: list[float] = field(default_factory=list)
    solver_status: str | None = None
    certified: bool = False
    prepare_s: float | None = None
    solve_s: float | None = None
    certificate_s: float | None = None
    task_of: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class SimulationRecord(CellRecord):
    """A motion run: an assignment's task-points driven by a controller.

    ``outcome`` is the run's own status (``formed`` or ``stalled``), not the cell's.
    Lengths and clearances are in the instance's length units, ``steps`` and the
    bound in simulator steps, heading errors in radians.  The counts of the
    world's rules (``exchanges`` ...) are None in rows that predate them.
    """

    assignment: str = ""
    controller: str = DEFAULT_CONTROLLER
    outcome: str | None = None
    steps: int | None = None
    free_motion_bound: int | None = None
    stalled: int | None = None
    stall_reasons: list[str] = field(default_factory=list)
    stalled_robots: list[int] = field(default_factory=list)
    stall_detail: dict[str, str] = field(default_factory=dict)
    violations: int | None = None
    min_clearance: float | None = None
    max_heading_error: float | None = None
    arrival_heading_errors: list[float | None] | None = None
    travelled_sum: float | None = None
    travelled_max: float | None = None
    planned_sum: float | None = None
    planned_max: float | None = None
    detours: list[float | None] | None = None
    holds: int | None = None
    turn_steps: int | None = None
    exchanges: int | None = None
    overrides: int | None = None
    sealed: int | None = None
    steps_aside: int | None = None
    no_route: int | None = None
    planned_max_before: float | None = None
    planned_max_after: float | None = None
    planned_sum_before: float | None = None
    planned_sum_after: float | None = None
    task_of: list[int] = field(default_factory=list)
    trajectory: bool = False

    @property
    def formed(self) -> bool:
        """Whether every robot reached its task-point."""
        return self.outcome == "formed"

    @property
    def total_ratio(self) -> float | None:
        """Total travelled over total planned length, of a formed run with a plan."""
        if not self.formed or not self.planned_sum or self.travelled_sum is None:
            return None
        return self.travelled_sum / self.planned_sum

    @property
    def steps_over_bound(self) -> float | None:
        """Steps to formation over the free-motion bound (formed runs with a bound > 0)."""
        if not self.formed or not self.free_motion_bound or self.steps is None:
            return None
        return self.steps / self.free_motion_bound

    def reached_detours(self) -> list[float]:
        """Per-robot travelled/planned of the robots that reached their point (all, in old rows).

        A long list keeps its first robots' entries only (:attr:`detours_cut`).
        """
        detours = self.detours or []
        errors = self.arrival_heading_errors
        if errors is not None and len(errors) >= len(detours):
            detours = [
                d for d, e in zip(detours, errors[: len(detours)], strict=True) if e is not None
            ]
        return [float(d) for d in detours if d is not None]

    @property
    def detours_cut(self) -> bool:
        """Whether the row kept the detours of only its first robots."""
        return self.detours is not None and self.m is not None and len(self.detours) < self.m


def split_label(label: str) -> tuple[str, str]:
    """A simulate row's method column as (assignment method, controller).

    The controller is what follows the last ``+`` (a method string's brackets may hold
    none); a label without one is of before controllers were named: ``moment``.
    """
    if "+" not in label:
        return label, DEFAULT_CONTROLLER
    assignment, _, controller = label.rpartition("+")
    return assignment, controller


def declared_objective(method: str) -> str | None:
    """The objective an assignment method's class declares, None if unknown here."""
    try:
        import solvers

        return type(solvers.get("assignment", method)).objective
    except Exception:  # noqa: BLE001 - not registered here (a plugin not installed): unknown
        return None


def record_of(
    row: Mapping[str, Any],
    facts: tuple[str, str, float | None] = ("other", "around", None),
    shown: str | None = None,
    objective_of: Callable[[str], str | None] = declared_objective,
) -> CellRecord:
    """The typed record of one store row (``Store.frame()``'s columns as a mapping).

    Parameters
    ----------
    row : mapping
        The row: ``instance``, ``kind``, ``method``, ``status``, ``metrics``, ``times`` ...
    facts : (shape, layout, delta_theta)
        The row's instance's, read from its kept file by the caller.
    shown : str, optional
        How a report names the instance (default: its key).
    objective_of : callable
        An assignment method's objective where the row does not record it.
    """
    metrics = row.get("metrics")
    metrics = dict(metrics) if isinstance(metrics, Mapping) else {}
    times = row.get("times")
    run = row.get("run")
    base: dict[str, Any] = {
        "key": str(row["instance"]),
        "instance": shown if shown is not None else str(row["instance"]),
        "kind": str(row["kind"]),
        "method": str(row["method"]),
        "status": str(row["status"]),
        "message": str(row.get("message") or ""),
        "suite": str(row.get("suite") or ""),
        "run": None if _missing(run) else int(run),
        "median_s": _number(row.get("median_s")),
        "times": dict(times) if isinstance(times, Mapping) else {},
        "shape": facts[0],
        "layout": facts[1],
        "delta_theta": facts[2],
    }
    kind = base["kind"]
    if kind == "simulate":
        assignment, controller = split_label(base["method"])
        base |= {"assignment": assignment, "controller": controller}
        if "status" in metrics:
            metrics["outcome"] = metrics.pop("status")
        cls: type[CellRecord] = SimulationRecord
    elif kind == "assign":
        if "status" in metrics:
            metrics["solver_status"] = metrics.pop("status")
        if metrics.get("objective") is None:
            metrics["objective"] = objective_of(base["method"])
        cls = AssignRecord
    elif kind == "paths":
        metrics |= _phase_memory(metrics)
        cls = PathsRecord
    else:
        cls = CellRecord
    names = {f.name for f in fields(cls)} - set(base)
    values = {k: None if _missing(v) else v for k, v in metrics.items() if k in names}
    values = {k: v for k, v in values.items() if v is not None or _nullable(cls, k)}
    return cls(**base, **values)


def _phase_memory(metrics: dict[str, Any]) -> dict[str, dict[str, float]]:
    """A paths row's ``<phase>_peak_mb`` and ``<phase>_added_mb`` as two dicts by phase."""
    out: dict[str, dict[str, float]] = {"phase_peak_mb": {}, "phase_added_mb": {}}
    for key, value in metrics.items():
        for suffix, target in (("_peak_mb", "phase_peak_mb"), ("_added_mb", "phase_added_mb")):
            if key.endswith(suffix) and key != "peak_rss_mb" and not _missing(value):
                out[target][key[: -len(suffix)]] = float(value)
    return out


_DEFAULTS: dict[type, dict[str, Any]] = {}


def _nullable(cls: type, name: str) -> bool:
    """Whether a field's default is None (a missing value may stand); else keep its default."""
    if cls not in _DEFAULTS:
        _DEFAULTS[cls] = {f.name: f.default for f in fields(cls)}
    return _DEFAULTS[cls].get(name) is None


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _number(value: Any) -> float | None:
    return None if _missing(value) else float(value)
