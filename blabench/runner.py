"""The suite runner: instances × solvers → cells → rows in the results store.

A cell is one (instance, kind, method): ``paths`` times a path method on the
instance, ``assign`` an assignment method on the instance's reference PCM,
``simulate`` drives the robots with an assignment method's result.  Before its
cells, each instance is prepared once per output folder (:func:`prepare`: the
instance file, its visibility graph and its reference PCM, saved beside the store;
set-up, not measurement).  A cell is a pure function of its description
(:func:`run_cell`), so it runs the same in this process or on a Dask worker; only
the client writes the store, one transaction per finished cell.  A cell that
raises is a ``failed`` row, one that overran the suite's timeout a ``timeout``
row, and the run goes on; so is one still running at its deadline, stopped, or
one that killed its process (a crash, the OOM killer): a serial run's child
process (:mod:`blabench.child`), or four Dask workers.  On Dask the client hands
out the work, one task per worker thread.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import os
import platform
import sys
import time
import traceback
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from blabench.errors import BlabenchError, ClusterError, RunnerError, SolverUnavailableError
from blabench.store import (
    FolderLock,
    Store,
    instance_file,
    read_trajectory,
    save_trajectory,
    subfolder,
    trajectory_file,
)
from blabench.suite import InstanceSpec, Suite

__all__ = [
    "Cell",
    "cells_of",
    "check_output_folder",
    "check_scheduler",
    "prepare",
    "run_cell",
    "run_suite",
    "environment",
]

_MAX_LISTED = 60  # longest cost vector / assignment kept in a row's metrics


@dataclass(frozen=True)
class Cell:
    """One unit of work of a suite."""

    suite: str
    instance: InstanceSpec
    kind: str  # "paths" | "assign" | "simulate"
    method: str
    repeats: int
    warmup: int
    timeout: float
    reference_paths: str
    controller: str = "moment"
    folder: str = ""  # the output folder: its saved instances and reference PCMs are reused

    @property
    def label(self) -> str:
        """The method column of the cell's row."""
        return f"{self.method}+{self.controller}" if self.kind == "simulate" else self.method

    @property
    def key(self) -> tuple[str, str, str]:
        """(instance, kind, method): the cell's identity in the store."""
        return self.instance.key, self.kind, self.label


def cells_of(suite: Suite, folder: str | Path = "") -> list[Cell]:
    """Every cell of a suite, in a stable order."""
    cells = []
    for spec in suite.instances:
        for kind, methods in (("paths", suite.paths), ("assign", suite.assignment)):
            for ms in methods:
                cells.append(
                    Cell(
                        suite.name,
                        spec,
                        kind,
                        ms.method,
                        ms.repeats or suite.repeats,
                        suite.warmup if ms.warmup is None else ms.warmup,
                        suite.timeout,
                        suite.reference_paths,
                        folder=str(folder),
                    )
                )
        for ms in suite.simulate:
            for ctrl in suite.controllers:
                cells.append(
                    Cell(
                        suite.name,
                        spec,
                        "simulate",
                        ms.method,
                        ms.repeats or 1,
                        0 if ms.warmup is None else ms.warmup,
                        suite.timeout,
                        suite.reference_paths,
                        ctrl.method,
                        str(folder),
                    )
                )
    return cells


Times = dict[str, list[float]]
"""Seconds of every timed repeat: ``{"total": [...], "<phase>": [...]}``, one entry a repeat."""


def _timed(
    fn: Callable[[], Any],
    repeats: int,
    warmup: int,
    phases: Callable[[Any], dict[str, float]] | None = None,
) -> tuple[Any, Times]:
    """Run ``fn`` ``warmup`` times untimed, then ``repeats`` times, keeping every repeat.

    ``phases`` reads the stage times a result carries (e.g. a PCM's ``search_s``);
    a repeat's ``total`` is then their sum, the method's work without the harness's
    checks around it, else the wall time of ``fn``.
    """
    for _ in range(warmup):
        fn()
    times: Times = {"total": []}
    result = None
    for _ in range(repeats):
        result = None  # the last repeat's result goes before the next is made (an m x m PCM)
        t = time.perf_counter()
        result = fn()
        wall = time.perf_counter() - t
        stages = phases(result) if phases else {}
        for phase, seconds in stages.items():
            times.setdefault(phase, []).append(float(seconds))
        times["total"].append(float(sum(stages.values())) if stages else wall)
    return result, times


def _medians(times: Times, suffix: str = "_s") -> dict[str, float]:
    """The median of each phase, as the metrics ``<phase>_s`` (the samples are in ``times``)."""
    return {f"{k}{suffix}": float(np.median(v)) for k, v in times.items() if k != "total"}


def _listed(a) -> list:
    return np.asarray(a).ravel()[:_MAX_LISTED].tolist()


def _paths_cell(cell: Cell, inst) -> tuple[dict, Times]:
    """A path method's whole work on one instance, timed repeat by repeat.

    A graph method builds the visibility graph it searches (phase ``visibility``)
    in every repeat, a peer its own structures: ``total`` is the whole PCM's work.
    """
    import solvers

    solver = solvers.get("paths", cell.method)
    memory: dict[str, float] = {}

    def phases(pc) -> dict[str, float]:
        for phase, mark in pc.memory.items():  # the largest over the repeats
            if mark.get("peak_mb") is not None:
                for key, value in (
                    (f"{phase}_peak_mb", mark["peak_mb"]),
                    (f"{phase}_added_mb", mark["peak_mb"] - mark["start_mb"]),
                ):
                    memory[key] = max(memory.get(key, value), value)
        return {"visibility": pc.visibility_s, "prepare": pc.prepare_s, "search": pc.search_s}

    pc, times = _timed(lambda: solver.run(inst), cell.repeats, cell.warmup, phases)
    errors = _errors(pc.lengths, cell, inst)
    return {
        "m": inst.m,
        "n": inst.n_vertices,
        **_medians(times),
        **errors,
        "pcm_max": float(pc.lengths.max()),
        "reference": cell.reference_paths,
        **memory,
    }, times


_ROWS_BYTES = 1 << 26  # a block of PCM rows compared at a time (64 MB)


def _errors(lengths: np.ndarray, cell: Cell, inst) -> dict[str, Any]:
    """How far a PCM is from the reference PCM: the largest error, the entries off by > 1e-9.

    The reference saved in the output folder is read a block of rows at a time (an
    m x m PCM is 12.8 GB at m = 40000: it is not held twice, nor their difference);
    without one that reads, it is made (and saved) as before.
    """
    target = _pcm_file(cell.folder, cell.instance, cell.reference_paths) if cell.folder else None
    if target is not None and target.is_file():
        with contextlib.suppress(*_UNREADABLE):  # damaged or stale: made again below
            return _compare(lengths, _saved_rows(target, inst))
    ref = _reference_pcm(cell.folder, cell.instance, inst, cell.reference_paths)
    step = max(1, _ROWS_BYTES // (8 * max(1, ref.shape[1])))
    return _compare(lengths, ((r, ref[r : r + step]) for r in range(0, len(ref), step)))


def _compare(lengths: np.ndarray, blocks) -> dict[str, Any]:
    """``max_abs_error`` (NaN if any entry is), ``wrong_entries``, ``entries`` of blocks of rows."""
    largest, wrong, entries = [], 0, 0
    for r0, ref in blocks:
        err = _differences(lengths[r0 : r0 + len(ref)], ref)
        largest.append(err.max() if err.size else -np.inf)
        wrong += int((err > 1e-9).sum())
        entries += int(err.size)
    if entries != lengths.size:
        raise ValueError(f"the reference PCM has {entries} entries, this one {lengths.size}")
    return {"max_abs_error": float(np.max(largest)), "wrong_entries": wrong, "entries": entries}


def _differences(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``|got - ref|`` entry by entry, 0 where they are equal (both ``inf`` among them).

    An unreachable pair is ``inf`` in both PCMs: subtracting would make ``inf - inf``
    (NaN, and numpy's invalid-value warning) of an entry that is right.
    """
    err = np.zeros(got.shape)
    differ = got != ref  # NaN differs from everything: its error stays NaN
    err[differ] = np.abs(got[differ] - ref[differ])
    return err


def _saved_rows(path: Path, inst):
    """The rows of a reference PCM saved by :func:`_reference_pcm`, a block at a time.

    Checked first: the instance's digest and the shape; the zip member's CRC-32 when
    its last block is read (a damaged file raises then).
    """
    with zipfile.ZipFile(path) as z:
        with z.open("instance.npy") as f:
            digest = str(np.lib.format.read_array(f, allow_pickle=False))
        with z.open("pcm.npy") as f:
            version = np.lib.format.read_magic(f)
            header = {
                (1, 0): np.lib.format.read_array_header_1_0,
                (2, 0): np.lib.format.read_array_header_2_0,
            }.get(version)
            if header is None:
                raise ValueError(f"{path}: npy format {version}")
            shape, fortran, dtype = header(f)
            if digest != inst.digest or shape != (inst.m, inst.m) or fortran or dtype != np.float64:
                raise ValueError(f"{path} is not the PCM of this instance")
            step = max(1, _ROWS_BYTES // (8 * max(1, inst.m)))
            for r0 in range(0, inst.m, step):
                rows = min(step, inst.m - r0)
                data = f.read(rows * inst.m * 8)
                if len(data) != rows * inst.m * 8:
                    raise EOFError(f"{path}: truncated")
                yield r0, np.frombuffer(data, dtype=np.float64).reshape(rows, inst.m)
            f.read()  # to the end: the CRC is checked


# The set-up's files in the output folder: each named by its instance's content tag, and
# checked against it when read; one that is damaged or not the instance's is made again.


def _graph_file(folder: str | Path, spec: InstanceSpec) -> Path:
    return Path(folder) / "visgraph" / f"{spec.tag}.npz"


def _pcm_file(folder: str | Path, spec: InstanceSpec, reference: str) -> Path:
    return Path(folder) / "pcm" / f"{spec.tag}__{reference}.npz"


# What reading a damaged, truncated or foreign file raises (numpy's and zipfile's own among
# them); any other error is a bug, and fails the cell.
_UNREADABLE = (BlabenchError, OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def _cached(
    target: Path | None,
    read: Callable[[Path], Any],
    make: Callable[[], Any],
    write: Callable[[Any, Any], None],
) -> Any:
    """What ``target`` holds if it reads back whole and right, else made (and saved there).

    ``target`` None (no output folder) makes it.  Any failure to read (a truncated or
    garbled file, another instance's) counts as no file: a cache is made again, never
    trusted and never a reason for a cell to fail.
    """
    if target is not None and target.is_file():
        with contextlib.suppress(*_UNREADABLE):  # damaged or stale: made again below
            return read(target)
    value = make()
    if target is not None:
        _write_atomically(target, lambda f: write(value, f))
    return value


def _instance_of(spec: InstanceSpec, folder: str | Path = ""):
    """The instance of a spec: the copy saved in ``folder`` if it is this content, else made.

    Raises
    ------
    StaleInstanceError
        If the spec's file no longer holds the instance the suite was loaded with.
    """
    from blabench.errors import StaleInstanceError
    from blabench.instance import load_instance

    def read(path):
        inst = load_instance(path)
        if inst.digest != spec.digest:
            raise StaleInstanceError(f"{path} is not instance {spec.key}")
        return inst

    def make():
        inst = spec.load()
        if spec.digest is not None and inst.digest != spec.digest:
            raise StaleInstanceError(
                f"{spec.file or spec.name}: the instance changed after the suite was loaded "
                "(its results would be mixed with the old one's); run the command again"
            )
        return inst

    target = instance_file(folder, spec.key) if folder and spec.digest else None
    return _cached(target, read, make, lambda inst, f: f.write(inst.to_json().encode()))


def _visibility_graph(folder: str | Path, spec: InstanceSpec, inst):
    """An instance's visibility graph: the one saved in ``folder``, else built (and saved)."""
    from blabench.visgraph import load_graph, save_graph, visibility_graph

    target = _graph_file(folder, spec) if folder else None
    return _cached(
        target,
        lambda path: load_graph(path, inst),
        lambda: (_load_kernels(), visibility_graph(inst))[1],
        save_graph,
    )


def _graph_for(cell: Cell, inst, solver):
    """The cell's instance's visibility graph if ``solver`` searches one, else None."""
    return (
        _visibility_graph(cell.folder, cell.instance, inst)
        if solver.uses_visibility_graph
        else None
    )


def _reference_pcm(
    folder: str | Path, spec: InstanceSpec, inst, reference: str, graph=None
) -> np.ndarray:
    """The reference PCM of an instance: the one saved in ``folder``, else computed (and saved).

    ``graph``, the instance's visibility graph if the caller has it, spares building it again.
    """
    import solvers

    def read(path):
        with np.load(path, allow_pickle=False) as saved:  # (an .npz: CRC-32 per member)
            pcm = saved["pcm"]
            if str(saved["instance"]) != inst.digest or pcm.shape != (inst.m, inst.m):
                raise ValueError(f"{path} is not the PCM of instance {spec.key}")
        return pcm

    def make():
        g = (
            graph
            if graph is not None or not solvers.get("paths", reference).uses_visibility_graph
            else _visibility_graph(folder, spec, inst)
        )
        return solvers.path_costs(inst, reference, g).lengths

    target = _pcm_file(folder, spec, reference) if folder else None
    return _cached(
        target, read, make, lambda pcm, f: np.savez(f, pcm=pcm, instance=np.str_(inst.digest))
    )


def _saved_pcm_reads(folder: str | Path, spec: InstanceSpec, inst, reference: str) -> bool:
    """Whether the output folder holds the instance's reference PCM, whole and right.

    Read through a block of rows at a time (a resumed run need not hold an m x m
    PCM only to check it); the visibility graph is then not needed.
    """
    target = _pcm_file(folder, spec, reference) if folder else None
    if target is None or not target.is_file():
        return False
    try:
        for _ in _saved_rows(target, inst):
            pass
    except _UNREADABLE:
        return False
    return True


def prepare(spec: InstanceSpec, folder: str | Path, reference_paths: str) -> str:
    """The set-up of one instance's cells, done once per output folder and not measured.

    Saves the instance file (so reports need nothing else), its visibility graph
    and its reference PCM in ``folder``, or checks the ones there.  It runs on a
    worker like a cell.

    Returns
    -------
    str
        ``""``, or why it failed (then every cell of the instance fails with that
        message, serial or on Dask); it never raises.
    """
    try:
        inst = _instance_of(spec, folder)
        if not _saved_pcm_reads(folder, spec, inst, reference_paths):
            _reference_pcm(
                folder, spec, inst, reference_paths, _visibility_graph(folder, spec, inst)
            )
    except Exception as exc:  # noqa: BLE001 - reported by the cells
        return f"{type(exc).__name__}: {exc}"
    return ""


@functools.cache
def _load_kernels() -> None:
    """Load the compiled visibility kernels once per process.

    So a graph's ``build_s`` (the cells' ``visibility_s``) times the build, not this
    one-off load.
    """
    from blabench.generator import generate
    from blabench.visgraph import visibility_graph

    visibility_graph(generate("convex", robots=2, seed=0))


def _write_atomically(target: Path, write: Callable[[Any], None]) -> None:
    """Write a file of the output folder whole or not at all (a killed run leaves no part)."""
    from blabench.instance import write_atomic

    subfolder(target.parent.parent, target.parent.name)
    write_atomic(target, write)


def _assign_cell(cell: Cell, inst) -> tuple[dict, Times]:
    import solvers
    from blabench.validate import check_certificate

    pcm = _reference_pcm(cell.folder, cell.instance, inst, cell.reference_paths)
    a, times = _timed(
        lambda: solvers.assign(pcm, cell.method),
        cell.repeats,
        cell.warmup,
        lambda a: {"prepare": a.prepare_s, "solve": a.seconds, "certificate": a.certificate_s},
    )
    return {
        "m": inst.m,
        "n": inst.n_vertices,
        # what the method minimises, as its class declares it: the report judges it on that
        "objective": type(solvers.get("assignment", cell.method)).objective,
        "max_cost": a.max_cost,
        "sum_cost": a.sum_cost,
        "sorted_costs": _listed(a.sorted_costs),
        "status": a.status,
        "certified": bool(a.certificate is not None and check_certificate(pcm, a)),
        **_medians(times),
        "task_of": _listed(a.task_of),
        "info": {k: v for k, v in a.info.items() if isinstance(v, int | float | str)},
    }, times


_WARM_CONTROLLERS: set[str] = set()
"""Motion controllers whose compiled kernels this process has run (see :func:`_warm`)."""


def _warm(controller: str) -> None:
    """Run a controller once on a tiny scene, untimed, the first time a process meets it.

    A simulate cell is one long run, without the suite's warm-up (a second run
    would double the suite's time), so the first one in a process would count
    the simulator's just-in-time compilation (30-50 s on a fresh clone, seen):
    a timeout and a safety verdict could come from the compiler.
    """
    if controller in _WARM_CONTROLLERS:
        return
    import solvers
    from blabench.generator import generate

    inst = generate("convex", robots=3, seed=0, layout="side")
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    solvers.drive(inst, solvers.assign(pc.lengths, "linear"), pc, controller, max_steps=40)
    _WARM_CONTROLLERS.add(controller)


def _simulate_cell(cell: Cell, inst) -> tuple[dict, Times]:
    import solvers
    from blabench.validate import motion_problems

    reference = solvers.get("paths", cell.reference_paths)
    pc = reference.run(inst, _graph_for(cell, inst, reference))
    a = solvers.assign(pc.lengths, cell.method)
    _warm(cell.controller)
    sim, times = _timed(
        lambda: solvers.drive(inst, a, pc, cell.controller), cell.repeats, cell.warmup
    )
    problems = motion_problems(inst, sim)
    arrived = sim.arrival_step >= 0
    return {
        "m": inst.m,
        "n": inst.n_vertices,
        "status": sim.status,
        "steps": sim.steps,
        "stalled": len(sim.stalled),
        "stall_reasons": sorted(set(sim.stalled.values())),
        "stalled_robots": sorted(sim.stalled),
        "violations": len(problems),
        "first_violation": problems[0] if problems else "",
        "min_clearance": sim.min_clearance,
        "max_heading_error": float(np.nanmax(sim.heading_error)) if arrived.any() else None,
        "travelled_sum": float(sim.travelled.sum()),
        "planned_sum": float(sim.planned.sum()),
        "travelled_max": float(sim.travelled.max()),
        "planned_max": float(sim.planned.max()),
        "detour_max": float(sim.detour[arrived].max()) if arrived.any() else None,
        "shortened": sim.shortened,
        "waits": sim.waits,
        "holds": sim.holds,
        "free_motion_bound": sim.free_motion_bound,
        "detours": sim.detour.tolist(),
        "arrival_heading_errors": [
            None if np.isnan(e) else float(e) for e in sim.arrival_heading_error
        ],
        "stall_detail": {str(k): v for k, v in sorted(sim.stall_detail.items())},
        **{k: int(v) for k, v in sim.counts.items()},
        **{
            k: sim.info[k]
            for k in (
                "planned_max_before",
                "planned_sum_before",
                "planned_max_after",
                "planned_sum_after",
            )
        },
        # per robot, whole: the trajectory file is checked against task_of
        "task_of_planned": sim.task_of_planned.tolist(),
        "task_of": sim.task_of.tolist(),
        "poses": sim.poses.tolist() if sim.poses.size <= 400_000 else None,
    }, times


_KINDS = {"paths": _paths_cell, "assign": _assign_cell, "simulate": _simulate_cell}


def _failed_row(cell: Cell, message: str, status: str = "failed") -> dict[str, Any]:
    """The row of a cell that produced no result (yet): ``failed``, or ``timeout``."""
    return {
        "suite": cell.suite,
        "instance": cell.instance.key,
        "kind": cell.kind,
        "method": cell.label,
        "repeats": cell.repeats,
        "median_s": None,
        "spread_s": None,
        "times": {},
        "metrics": {},
        "status": status,
        "message": message,
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell and return its row; never raises (a failure is a ``failed`` row).

    Its metrics hold the peak resident set of the process during the cell
    (``peak_rss_mb``, MiB, loading the instance and any reference PCM included) and
    its resident set as the cell began (``rss_start_mb``): a serial run's child
    process or a Dask worker runs one cell at a time (:mod:`blabench.memory`).
    """
    from blabench.memory import PeakMemory

    row = _failed_row(cell, "")
    try:
        peak = PeakMemory().start()
        inst = _instance_of(cell.instance, cell.folder)
        metrics, times = _KINDS[cell.kind](cell, inst)
        mark = peak.stop()
        metrics.update(peak_rss_mb=mark["peak_mb"], rss_start_mb=mark["start_mb"])
        q1, med, q3 = np.percentile(times["total"], [25, 50, 75])
        row.update(
            metrics=metrics, times=times, median_s=float(med), spread_s=float(q3 - q1), status="ok"
        )
        if med > cell.timeout:
            row.update(
                status="timeout",
                message=f"median {med:.3g} s exceeds the suite's timeout {cell.timeout} s",
            )
    except SolverUnavailableError as exc:
        row.update(status="unavailable", message=str(exc))
    except Exception as exc:  # noqa: BLE001 - one bad cell must not end the suite
        last = traceback.extract_tb(exc.__traceback__)[-1]
        row.update(
            status="failed",
            message=f"{type(exc).__name__}: {exc} ({Path(last.filename).name}:{last.lineno})",
        )
    row["finished_at"] = datetime.now(UTC).isoformat(timespec="seconds")
    return row


def environment() -> list[tuple[str, str]]:
    """Package versions and machine facts, recorded with every run."""
    items = [
        ("python", platform.python_version()),
        ("platform", platform.platform()),
        ("cpus", str(os.cpu_count())),
        ("recorded_at", datetime.now(UTC).isoformat()),
    ]
    for pkg in (
        "blabench",
        "numpy",
        "scipy",
        "shapely",
        "networkx",
        "numba",
        "ortools",
        "cvxpy",
        "highspy",
        "pandas",
        "dask",
        "distributed",
        "lap",
        "extremitypathfinder",
        "pyvisgraph",
        "pyrvo",
    ):
        try:
            items.append((pkg, metadata.version(pkg)))
        except metadata.PackageNotFoundError:
            items.append((pkg, "not installed"))
    return items


def _execution(jobs: int | None, scheduler: str | None) -> str:
    """How a run ran its cells, for the report: timings depend on it."""
    if scheduler is not None:
        return f"on the Dask cluster at {scheduler}"
    if jobs is not None:
        return f"on a local Dask cluster of {jobs} single-threaded worker{'s' * (jobs != 1)}"
    return "serially, one cell at a time"


def _schedule_order(cell: Cell) -> tuple[int, int]:
    """Biggest instance first, and within one, the kinds whose cells usually take longest."""
    return -_size(cell.instance), ("simulate", "assign", "paths").index(cell.kind)


def _size(spec: InstanceSpec) -> int:
    """A rough cost of an instance's cells for scheduling: m times n, from its arguments."""
    g = spec.generate or {}
    return int(g.get("robots", 50)) * int(g.get("vertices", 50))


def _save_trajectory(folder: Path, row: dict) -> None:
    """Save a simulate row's poses beside the store (``metrics["trajectory"]`` says if it is).

    One that cannot be saved (a link planted in its place) fails its row, not the run.
    """
    poses = row["metrics"].pop("poses", None)
    if poses is None:
        return
    target = trajectory_file(folder, row["instance"], row["method"])
    try:
        _write_atomically(
            target,
            lambda f: save_trajectory(
                f, row["instance"], row["method"], poses, row["metrics"]["task_of"]
            ),
        )
    except BlabenchError as exc:
        row.update(status="failed", message=f"its trajectory cannot be saved: {exc}")
    else:
        row["metrics"]["trajectory"] = True


def _trajectory_lost(folder: Path, key: tuple[str, str, str], metrics: str) -> bool:
    """Whether a simulate row saved a trajectory that is now missing, damaged or another's."""
    saved = json.loads(metrics)
    if key[1] != "simulate" or not saved.get("trajectory"):
        return False
    try:
        read_trajectory(folder, key[0], key[2], saved.get("m"))
    except ValueError:
        return True
    return False


_RETRIED = ("failed", "timeout", "unavailable")
_SUBFOLDERS = ("instances", "visgraph", "pcm", "trajectories", "figures", "tables")
_OUTPUTS = ("results.parquet", "results.csv", "report.md", "report.html")


def run_suite(
    suite: Suite,
    out: str | Path,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    retry_failed: bool = False,
    on_plan: Callable[[int, int], None] | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> dict[str, int]:
    """Run every cell of a suite not already in the store of ``out``.

    The folder is held for the run (:class:`blabench.store.FolderLock`): a second
    run on it fails at once.  Rows of an instance whose content changed since they
    were written (same name, another digest) are dropped from the store.

    Parameters
    ----------
    jobs : int, optional
        Run on a local Dask cluster of this many single-threaded worker processes.
    scheduler : str, optional
        Run on an existing Dask distributed cluster (``tcp://host:8786``).
    force : bool
        Run every cell again.  Each new row replaces the cell's old one as it is
        written, so a run stopped half way keeps the old rows of the cells it had
        not reached; once every cell has run, the suite's rows of other runs
        (cells no longer in it) are deleted.
    retry_failed : bool
        Run again the cells whose row is ``failed``, ``timeout`` or ``unavailable``,
        keeping the rest.
    on_plan : callable, optional
        Called once with the number of cells and of those already done, before any runs.
    on_row : callable, optional
        Called with each finished row (the CLI's progress bar).

    Returns
    -------
    dict
        Counts: ``total``, ``skipped`` (already done), ``ok``, ``failed``, ``timeout``,
        ``unavailable`` (a solver whose optional package is not installed here).

    Raises
    ------
    FolderBusyError
        If another run holds ``out``.
    RunnerError
        If the run's child process cannot start (e.g. a script that calls this
        without ``if __name__ == "__main__":``).
    """
    _refuse_in_a_child()
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise RunnerError(f"jobs must be a whole number of worker processes >= 1, got {jobs!r}")
    if scheduler is not None:
        check_scheduler(scheduler)  # before anything is written
    out = Path(out)
    counts = {"total": 0, "skipped": 0, "ok": 0, "failed": 0, "timeout": 0, "unavailable": 0}
    with FolderLock(out), Store(out) as store:
        check_output_folder(out)
        keys = {spec.key for spec in suite.instances}
        names = {_name_of(key) for key in keys}
        store.forget(
            suite.name,
            {
                key
                for key, _, _ in store.done(suite.name)  # edited files
                if _name_of(key) in names and key not in keys
            },
        )
        run = store.begin_run([*environment(), ("execution", _execution(jobs, scheduler))])
        folder = str(out.resolve())
        cells = cells_of(suite, folder)
        done = store.done(suite.name)
        lost = {
            k
            for k, m in store.metrics(suite.name, "simulate").items()
            if _trajectory_lost(out, k, m)
        }  # the report's figures need them: run again
        todo = [
            c
            for c in cells
            if force
            or c.key not in done
            or c.key in lost
            or (retry_failed and done[c.key] in _RETRIED)
        ]
        counts.update(total=len(cells), skipped=len(cells) - len(todo))
        if on_plan is not None:
            on_plan(counts["total"], counts["skipped"])

        def finish(row):
            _save_trajectory(out, row)
            store.write(row, run)
            counts[row["status"]] += 1
            if on_row is not None:
                on_row(row)

        if jobs is None and scheduler is None:
            _run_here(suite, todo, folder, finish)
        elif todo:
            _run_on_dask(suite, todo, folder, finish, jobs, scheduler)
        if force:  # every cell is this run's now: older rows are of cells no longer in it
            store.forget_older(suite.name, run)
        # Reports need every instance here, and a remote cluster's disk may not be this one.
        for spec in suite.instances:
            with contextlib.suppress(Exception):  # the instance's cells hold the error
                _instance_of(spec, folder)
    return counts


def check_output_folder(out: str | Path) -> None:
    """Make the folders a run writes in ``out``, refusing links that would lead out of it.

    Raises
    ------
    OutputError
        If one of them is a symbolic link or not a folder, or an export or report file
        is not a regular file.
    """
    from blabench.instance import check_output

    for name in _SUBFOLDERS:
        subfolder(out, name)
    for name in _OUTPUTS:  # written after the run: refused now, before any work
        check_output(Path(out) / name)


def _name_of(key: str) -> str:
    return key.rpartition("@")[0]


def _refuse_in_a_child() -> None:
    """Refuse to start a run in a process that is importing a script to run a cell.

    A spawned child imports the parent's main module; a script that calls
    :func:`run_suite` outside ``if __name__ == "__main__":`` would start a run in it.
    """
    frame = sys._getframe(1)
    while frame is not None:  # a spawned process imports the main script as __mp_main__
        if frame.f_globals.get("__name__") == "__mp_main__":
            raise RunnerError(
                f"a process importing your script to run cells was asked to "
                f"start a run: {_UNGUARDED}"
            )
        frame = frame.f_back


_UNGUARDED = (
    'call it under if __name__ == "__main__": (the runner\'s processes import '
    "your script, and would run it again)"
)


def _set_up_rows(spec: InstanceSpec, cells: list[Cell], message: str) -> list[dict]:
    """The rows of an instance's cells when its set-up failed: each says why (serial or Dask)."""
    return [_failed_row(c, f"set-up: {message}") for c in cells if c.instance.key == spec.key]


def _run_here(suite: Suite, todo: list[Cell], folder: str, finish: Callable[[dict], None]) -> None:
    """Run the set-ups, then the cells, one at a time in a child process of this one.

    A set-up or cell still running at its :func:`_deadline` is stopped, one that
    kills its process (a crash, the OOM killer) ends only that process: each is a
    row, and the next runs in a fresh child (:class:`blabench.child.Child`).
    A child that cannot even start ends the run (:class:`RunnerError`).
    """
    from blabench.child import Child, ChildDied, ChildOverran

    failed = set()
    with Child(setup=_solvers_here()) as child:
        for spec in _instances_of(todo):
            try:
                message = child.call(
                    prepare, spec, folder, suite.reference_paths, deadline=_deadline(spec, suite)
                )
            except ChildDied as exc:
                if not exc.started:
                    raise RunnerError(
                        f"the run's child process could not start ({exc}); "
                        "its error is printed above; if you run a suite from "
                        f"a script, {_UNGUARDED}"
                    ) from None
                message = _stopped(exc, spec, suite)
            except Exception as exc:  # noqa: BLE001 - its cells say why
                message = _stopped(exc, spec, suite)
            if message:
                failed.add(spec.key)
                for row in _set_up_rows(spec, todo, message):
                    finish(row)
        for cell in todo:
            if cell.instance.key in failed:
                continue
            try:
                row = child.call(run_cell, cell, deadline=_deadline(cell, suite))
            except Exception as exc:  # noqa: BLE001 - one bad cell must not end the suite
                row = _failed_row(
                    cell,
                    _stopped(exc, cell, suite),
                    "timeout" if isinstance(exc, ChildOverran) else "failed",
                )
            finish(row)


def _solvers_here() -> Callable[[], None]:
    """A set-up for another process: use this one's solver registry (a user's solvers too).

    Its solvers are pickled by reference where they can be imported, by value (cloudpickle)
    where not, as a class defined in a script or a notebook.
    """
    from solvers import registry

    known = registry.snapshot()
    return lambda: registry.restore(known)


def _solvers_plugin():
    """A Dask worker plugin: the workers use this process's solver registry."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class UseOurSolvers(WorkerPlugin):
        name = "blabench-solvers"

        def __init__(self, use):
            self.use = use

        def setup(self, worker):
            self.use()

    return UseOurSolvers(_solvers_here())


def _stopped(exc: Exception, job: Cell | InstanceSpec, suite: Suite) -> str:
    """Why a job run in the child process has no result: it overran, died, or could not run.

    (:func:`run_cell` and :func:`prepare` never raise: what does comes from the child's
    own set-up, or from a result that does not pickle.)
    """
    from blabench.child import ChildDied, ChildOverran

    if isinstance(exc, ChildOverran):
        return _overran(job, suite)
    if isinstance(exc, ChildDied):
        return f"{exc}; {_NOT_AGAIN}"
    return f"{type(exc).__name__}: {exc}"


def _overran(job: Cell | InstanceSpec, suite: Suite) -> str:
    rule = _DEADLINE_RULE[job.kind if isinstance(job, Cell) else "set-up"]
    return (
        f"still running after {_deadline(job, suite):g} s (the deadline is "
        f"{rule}, at least {_LEAST_DEADLINE:g} s): stopped"
    )


def _instances_of(cells: list[Cell]) -> list[InstanceSpec]:
    """The distinct instances of some cells, biggest first."""
    return sorted({c.instance.key: c.instance for c in cells}.values(), key=lambda s: -_size(s))


_PROBE_S = 10.0
"""Seconds a TCP scheduler address gets to accept a connection before the run starts."""


def check_scheduler(address: str) -> None:
    """Raise :class:`ClusterError` unless ``address`` resolves and something listens there.

    A ``tcp://`` address is probed with one TCP connection, so that no scheduler
    answering fails before the output folder is made; other schemes only resolve.
    """
    import socket

    from distributed.comm import parse_address, resolve_address
    from distributed.comm.addressing import parse_host_port

    try:
        resolved = resolve_address(address)
    except (ValueError, OSError) as exc:
        raise ClusterError(
            f"scheduler address {address!r}: {exc} (expected one like tcp://host:8786)"
        ) from None
    scheme, location = parse_address(resolved)
    if scheme != "tcp":
        return
    try:
        socket.create_connection(parse_host_port(location), timeout=_PROBE_S).close()
    except OSError as exc:
        raise ClusterError(
            f"no Dask scheduler answers at {address}: {exc.strerror or exc}"
        ) from None


def _local_cluster(jobs: int):
    """A local Dask cluster of ``jobs`` single-threaded worker processes, tuned for cells."""
    import dask
    from dask.distributed import LocalCluster

    # Dask's workers return freed memory to the system at once (MALLOC_TRIM_THRESHOLD_),
    # which turns off glibc's adaptive mmap threshold: every large temporary array is then
    # a fresh mapping to fault in (measured: 2.8x the page faults, cells 10-40 % slower).
    # A run's workers live only as long as the run, so they keep glibc's default.
    # Nor do they sample their own stacks every 10 ms (Dask's profiler, for its dashboard):
    # that would interrupt the code they time (measured: ~2 % on a pure-Python loop).
    # Dask's other housekeeping wakes every 20-500 ms (event-loop health ticks, system and
    # memory monitors, and work stealing, which _dispatch has no need of): it kept an idle
    # 2-worker cluster 10 % of a core busy, 2 % at these intervals, and the scale suite
    # ran 8 % faster (medians of 8 runs each, measured).
    with dask.config.set(
        {
            "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
            "distributed.worker.profile.enabled": False,
            "distributed.admin.tick.interval": "1s",
            "distributed.admin.system-monitor.interval": "5s",
            "distributed.worker.memory.monitor-interval": "1s",
            "distributed.scheduler.work-stealing": False,
        }
    ):
        # One numba thread per worker: the workers already fill the cores.
        return LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            env={"NUMBA_NUM_THREADS": "1"},
            silence_logs=logging.ERROR,
        )  # the rows say what went wrong


def _run_on_dask(
    suite: Suite,
    todo: list[Cell],
    folder: str,
    finish: Callable[[dict], None],
    jobs: int | None,
    scheduler: str | None,
) -> None:
    """Prepare the instances and run the cells on Dask workers; ``finish`` each row here."""
    from dask.distributed import Client

    try:
        cluster = _local_cluster(jobs) if scheduler is None else None
    except Exception as exc:  # noqa: BLE001 - e.g. workers that died importing the script
        raise RunnerError(
            f"the local Dask cluster could not start ({type(exc).__name__}: "
            f"{exc}); if you run a suite from a script, {_UNGUARDED}"
        ) from None
    try:
        try:
            client = Client(cluster if cluster is not None else scheduler)
        except OSError as exc:  # a timeout among them
            raise ClusterError(f"no Dask scheduler answers at {scheduler}: {exc}") from None
        with client:
            client.register_plugin(_solvers_plugin())  # restarted workers run it again
            try:
                _dispatch(client, suite, todo, folder, finish)
            except KeyboardInterrupt:
                if cluster is not None:
                    _kill_workers(cluster)
                raise
    finally:  # on Ctrl-C too, else its workers outlive the run by seconds
        if cluster is not None:
            cluster.close()


def _kill_workers(cluster) -> None:
    """Stop a local cluster's workers at once: Ctrl-C should not wait for their cells.

    Closing them gently waits 4 s for each running cell, and a worker still alive when
    the scheduler is gone logs its failed heartbeats with a traceback.
    """
    for nanny in list(cluster.workers.values()):
        with contextlib.suppress(Exception):  # gone already, or never started
            cluster.sync(nanny.kill, timeout=0.1)


def _dispatch(
    client, suite: Suite, todo: list[Cell], folder: str, finish: Callable[[dict], None]
) -> None:
    """List scheduling on the cluster: a task per worker thread, the next sent as one ends.

    First the set-ups (:func:`prepare`), biggest instance first; an instance's cells
    become ready when its set-up is done, and go in :func:`_schedule_order`.  Given
    all at once, Dask would queue tasks on its workers ahead of time by its own guess
    of their durations (every cell is one ``run_cell`` to it): one worker was left
    with the two longest cells, 21.7 s busy against the other's 14.8 s.

    A task still running at its :func:`_deadline` is stopped (:func:`_stop`); a cell
    so stopped is a ``timeout`` row.
    """
    import heapq

    from dask.distributed import KilledWorker, wait

    rank = {c.key: k for k, c in enumerate(sorted(todo, key=_schedule_order))}
    cells_of_instance: dict[str, list[Cell]] = {}
    for c in todo:
        cells_of_instance.setdefault(c.instance.key, []).append(c)
    # (order, job): set-ups before cells, each in its own order
    ready = [((0, k), spec) for k, spec in enumerate(_instances_of(todo))]
    heapq.heapify(ready)
    sent: dict[Any, tuple[Cell | InstanceSpec, float]] = {}  # future: (job, deadline)

    def send() -> None:
        if not ready:
            return
        slots = max(1, sum(client.nthreads().values()))  # a worker may join or leave
        while ready and len(sent) < slots:
            _, job = heapq.heappop(ready)
            if isinstance(job, Cell):
                fut = client.submit(run_cell, job, pure=False)
            else:
                fut = client.submit(prepare, job, folder, suite.reference_paths, pure=False)
            sent[fut] = job, time.monotonic() + _deadline(job, suite)

    send()
    while sent:
        first_due = min(due for _, due in sent.values())
        try:
            done = wait(
                list(sent),
                timeout=max(0.0, first_due - time.monotonic()),
                return_when="FIRST_COMPLETED",
            ).done
        except TimeoutError:
            done = set()
        now = time.monotonic()
        overdue = {f for f, (_, due) in sent.items() if due <= now and f not in done}
        stopped = _stop(client, list(overdue)) if overdue else ""
        ended = [(f, sent.pop(f)[0]) for f in [*done, *overdue]]
        rows = []
        for fut, job in ended:
            if fut in overdue:
                outcome = _overran(job, suite) + stopped
            else:
                try:
                    outcome = fut.result()
                except KilledWorker as exc:  # Dask tried it on allowed_failures + 1 workers
                    outcome = (
                        f"the worker died {exc.allowed_failures + 1} times while "
                        f"running this (a crash, or out of memory); {_NOT_AGAIN}"
                    )
                except Exception as exc:  # noqa: BLE001 - a lost worker fails its cell only
                    outcome = f"worker: {type(exc).__name__}: {exc}"
            if isinstance(job, Cell):
                rows.append(
                    outcome
                    if isinstance(outcome, dict)
                    else _failed_row(job, outcome, "timeout" if fut in overdue else "failed")
                )
            elif outcome:  # a failed set-up fails its cells, as in a serial run
                rows += _set_up_rows(job, cells_of_instance[job.key], outcome)
            else:  # its cells are ready
                for c in cells_of_instance[job.key]:
                    heapq.heappush(ready, ((1, rank[c.key]), c))
        send()  # before writing rows: the workers wait for nothing but the scheduler
        for row in rows:
            finish(row)


_NOT_AGAIN = "not tried again (--force tries every cell again)"
_LEAST_DEADLINE = 10.0  # s: a cold process's imports and an instance's loading fit in it
_DEADLINE_RULE = {
    "paths": "(warmup + repeats + 1) x the suite's timeout",
    "assign": "(warmup + repeats + 1) x the suite's timeout",
    "simulate": "(warmup + repeats + 2) x the suite's timeout, one for the controller's warm-up",
    "set-up": "2 x the suite's timeout, for a set-up",
}


def _deadline(job: Cell | InstanceSpec, suite: Suite) -> float:
    """Seconds a set-up or cell may run: past this, no timing of it could be ``ok``."""
    if isinstance(job, Cell):
        # a simulate cell first warms its controller on a tiny scene (see _warm)
        rule = (job.warmup + job.repeats + 1 + (job.kind == "simulate")) * job.timeout
    else:
        rule = 2 * suite.timeout  # a set-up builds one visibility graph and one PCM
    return max(rule, _LEAST_DEADLINE)


def _stop(client, futures: list) -> str:
    """Cancel running tasks and restart their workers (a running thread cannot be stopped).

    Returns
    -------
    str
        ``""``, or why a worker could not be restarted (e.g. one without a nanny).
    """
    keys = {f.key for f in futures}
    workers = [w for w, running in client.processing().items() if keys & set(running)]
    client.cancel(futures)
    try:
        client.restart_workers(workers)
    except Exception as exc:  # noqa: BLE001 - the run goes on with a busy worker
        return f"; its worker could not be restarted ({type(exc).__name__}: {exc})"
    return "; its worker was restarted"
