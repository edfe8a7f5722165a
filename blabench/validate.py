"""Validators that recompute results from the raw data (public, for users and tests).

They share no code with the solvers: path checks use shapely's exact DE-9IM
predicates, not the visibility kernel of :mod:`blabench.geometry`.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from blabench.assignment import Assignment, rounded_sum
from blabench.errors import InvalidRunError, plain
from blabench.instance import TOUCH, Instance
from blabench.paths import PathCosts

__all__ = [
    "path_problems",
    "is_valid_path_costs",
    "is_valid_assignment",
    "assignment_cost",
    "certificate_problems",
    "check_certificate",
    "motion_problems",
    "SavedRun",
    "load_run",
]

_ULPS = 8 * np.finfo(float).eps  # a few ulps: the solvers keep within 4, plus rounding


def path_problems(
    instance: Instance,
    costs: PathCosts,
    *,
    rtol: float = 1e-9,
    bends_at_vertices: bool = True,
    pairs=None,
) -> list[str]:
    """Everything wrong with the paths of a PCM, as readable lines (empty when all is well).

    Each polyline must start at its robot, end at its task-point, bend only at
    polygon vertices (when ``bends_at_vertices``), not enter the object's
    interior, and be exactly as long as its entry in ``costs.lengths``.

    Parameters
    ----------
    pairs : iterable of (i, j), optional
        The pairs to check (default: all m**2).
    """
    poly = shapely.Polygon(instance.object)
    vertices = {tuple(v) for v in instance.object.tolist()}
    problems = []
    lines, where = [], []
    m = instance.m
    for i, j in pairs if pairs is not None else ((i, j) for i in range(m) for j in range(m)):
        p = costs.path(i, j)
        tag = f"path({i}, {j})"
        if not np.array_equal(p[0], instance.robots[i, :2]):
            problems.append(f"{tag} starts at {p[0].tolist()}, not at robot {i}")
        if not np.array_equal(p[-1], instance.tasks[j, :2]):
            problems.append(f"{tag} ends at {p[-1].tolist()}, not at task {j}")
        if bends_at_vertices:
            stray = [q for q in p[1:-1].tolist() if tuple(q) not in vertices]
            if stray:
                problems.append(f"{tag} bends at {stray[0]}, not a polygon vertex")
        length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        want = float(costs.lengths[i, j])
        if not abs(length - want) <= rtol * max(1.0, abs(want)):
            problems.append(f"{tag} is {plain(length)} long but lengths[{i}, {j}] = {plain(want)}")
        for a, b in zip(p[:-1], p[1:], strict=True):
            if not np.array_equal(a, b):
                lines.append(shapely.LineString([a, b]))
                where.append(tag)
    if lines:
        enters = shapely.relate_pattern(np.array(lines, dtype=object), poly, "T********")
        for k in np.flatnonzero(enters)[:20]:
            problems.append(f"{where[k]}: segment {lines[k].wkt} enters the object")
    return problems


def is_valid_path_costs(instance: Instance, costs: PathCosts, **kwargs) -> bool:
    """Whether :func:`path_problems` finds nothing."""
    return not path_problems(instance, costs, **kwargs)


# ----------------------------------------------------------------------------- assignments


def is_valid_assignment(cost, task_of) -> bool:
    """Whether ``task_of`` is a permutation choosing only finite entries of ``cost``."""
    cost = np.asarray(cost, dtype=float)
    t = np.asarray(task_of)
    m = len(cost)
    if t.shape != (m,) or not np.issubdtype(t.dtype, np.integer):
        return False
    if m == 0:
        return True
    if t.min() < 0 or t.max() >= m or len(np.unique(t)) != m:
        return False
    return bool(np.isfinite(cost[np.arange(m), t]).all())


def assignment_cost(cost, task_of) -> tuple[float, float, np.ndarray]:
    """The maximum, the sum and the descending cost vector of an assignment, from the matrix."""
    cost = np.asarray(cost, dtype=float)
    c = cost[np.arange(len(cost)), np.asarray(task_of, dtype=np.intp)]
    return (float(c.max()) if len(c) else 0.0), rounded_sum(c), np.sort(c)[::-1]


_BLOCK_ENTRIES = 1 << 21
"""Entries per block of rows in the O(m**2) checks: their temporaries stay ~16 MB each
(at m = 40000 a whole-matrix temporary would be 12.8 GB)."""


def _row_blocks(m: int):
    """Slices of consecutive rows of an m x m matrix, about :data:`_BLOCK_ENTRIES` a block."""
    step = max(1, _BLOCK_ENTRIES // max(m, 1))
    for lo in range(0, m, step):
        yield slice(lo, min(m, lo + step))


def _first_in_blocks(m: int, bad_rows) -> tuple[int, int] | None:
    """The first (row-major) ``(i, j)`` where ``bad_rows(rows)`` (a block's bool mask) holds."""
    for rows in _row_blocks(m):
        bad = bad_rows(rows)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            return int(i) + rows.start, int(j)
    return None


def _dual_problems(cost, chosen_at, cert) -> list[str]:
    """What the duals of a certificate fail to prove (see :func:`certificate_problems`)."""
    m = len(cost)
    k = int(cert.scale)

    def units(rows):  # the units the duals are in
        return np.ldexp(cost[rows], -k) if k else cost[rows]

    def undivided(rows):  # 2**k rounds these entries away (unscaled: only NaN is not itself)
        return ~(np.ldexp(units(rows), k) == cost[rows]) if k else np.isnan(cost[rows])

    if _first_in_blocks(m, undivided) is not None:
        return [f"the scale 2**{cert.scale} does not divide the matrix exactly"]
    u, v = np.asarray(cert.u, float), np.asarray(cert.v, float)
    if u.shape != (m,) or v.shape != (m,) or not (np.isfinite(u).all() and np.isfinite(v).all()):
        return [f"the duals must be {m} finite numbers each"]
    if cert.allowed_max is not None and m and cost[chosen_at].max() > cert.allowed_max:
        return ["a chosen entry exceeds the allowed maximum"]

    def slack_tol(c, ur, vc):  # c in the duals' units, broadcast against u and v
        with np.errstate(invalid="ignore", over="ignore"):
            slack = c - ur - vc
        # Rounding is allowed for per inequality, relative to the numbers it involves.
        return slack, _ULPS * np.maximum(np.abs(c), np.maximum(np.abs(ur), np.abs(vc)))

    def infeasible(rows):
        allowed = np.isfinite(cost[rows])
        if cert.allowed_max is not None:
            allowed &= cost[rows] <= cert.allowed_max
        slack, tol = slack_tol(units(rows), u[rows, None], v[None, :])
        return allowed & ~(slack >= -tol)  # NaN (an overflow) fails too

    def entries(i, j):  # slack and tolerance of the entries [i, j] (index arrays)
        return slack_tol(np.ldexp(cost[i, j], -k), u[i], v[j])

    problems = []
    at = _first_in_blocks(m, infeasible)
    if at is not None:
        i, j = at
        slack = entries(i, j)[0]
        problems.append(
            f"dual infeasible at [{i}, {j}]: u + v exceeds the cost by "
            f"{-slack:.3g} (2**{cert.scale} units)"
        )
    slack, tol = entries(*chosen_at)
    loose = ~(np.abs(slack) <= tol)
    if loose.any():
        i = int(np.flatnonzero(loose)[0])
        problems.append(
            f"chosen entry [{i}, {chosen_at[1][i]}] is not tight "
            f"(slack {slack[i]:.3g}, 2**{cert.scale} units)"
        )
    return problems


def certificate_problems(cost, assignment: Assignment) -> list[str]:
    """Everything its certificate fails to prove about an assignment (empty when it holds).

    The bottleneck part holds when the cover has fewer than m lines, covers every
    entry below z*, and the assignment's maximum is z* (exact comparisons).  The
    sum part holds when the duals, in units of ``2**scale``, satisfy
    ``u[i] + v[j] <= cost[i, j]`` on every allowed entry, with equality on the
    chosen ones, each to a few ulps of ``max(|u[i]|, |v[j]|, |cost[i, j]|)``.
    Each check is O(m**2) in time, done a block of rows at a time so that its
    temporaries stay small (no copy of a float64 matrix either).
    """
    cost = np.asarray(cost, dtype=float)
    cert = assignment.certificate
    m = len(cost)
    if cert is None:
        return ["the assignment carries no certificate"]
    problems = []
    if not is_valid_assignment(cost, assignment.task_of):
        problems.append("not a permutation of finite entries")
        return problems
    chosen_at = (np.arange(m), np.asarray(assignment.task_of))
    chosen = cost[chosen_at]
    if cert.bottleneck is not None:
        z = cert.bottleneck
        if m and chosen.max() != z:
            problems.append(
                f"the maximum {plain(chosen.max())} is not the claimed bottleneck {plain(z)}"
            )
        rows, cols = np.asarray(cert.cover_rows, bool), np.asarray(cert.cover_cols, bool)
        if rows.shape != (m,) or cols.shape != (m,):
            problems.append("the cover has the wrong shape")
        else:
            if rows.sum() + cols.sum() >= m:
                lines = int(rows.sum() + cols.sum())
                problems.append(f"the cover has {lines} lines, not fewer than {m}")
            at = _first_in_blocks(m, lambda r: (cost[r] < z) & ~rows[r, None] & ~cols[None, :])
            if at is not None:
                i, j = at
                problems.append(f"entry [{i}, {j}] = {plain(cost[i, j])} < z* is not covered")
    if cert.u is not None:
        problems += _dual_problems(cost, chosen_at, cert)
    if cert.bottleneck is None and cert.u is None:
        problems.append("the certificate is empty")
    return problems


def check_certificate(cost, assignment: Assignment) -> bool:
    """Whether the certificate of an assignment proves it optimal (:func:`certificate_problems`)."""
    return not certificate_problems(cost, assignment)


# ----------------------------------------------------------------------------- motion


def motion_problems(instance: Instance, sim, *, tol: float = TOUCH) -> list[str]:
    """Everything wrong with a simulated run, checked over each whole step.

    Each robot moves on a straight segment in each step.  Checked: no disc
    comes closer than DR to the object at any point of its segment (shapely
    distance of the segment), no two discs come closer than 2 DR at any time of
    the step (closest approach of the relative motion), every robot counted as
    arrived stands on its task-point with a heading error of at most
    delta_theta, and no robot travelled less than its planned length.

    ``tol`` is the fraction of DR by which discs may touch, the instance
    format's own (``blabench.instance.TOUCH``, 1e-9: task-points may lie
    2 DR (1 - 1e-9) apart): a disc may come DR (1 - tol) near the object and
    two discs 2 DR (1 - tol) near each other, less the rounding of the
    coordinates.  Relative, so that a run and the
    same run scaled by any factor are judged alike.
    """
    p = instance.params
    poly = shapely.Polygon(instance.object)
    poses = np.asarray(sim.poses)
    problems = []
    if poses.shape[1:] != (instance.m, 3):
        return [f"poses have shape {poses.shape}, expected (steps + 1, {instance.m}, 3)"]
    rounding = _ULPS * float(np.abs(poses[:, :, :2]).max(initial=0.0))
    near_object, near_disc = p.DR * (1 - tol) - rounding, 2 * p.DR * (1 - tol) - rounding
    for t in range(len(poses) - 1):
        a, b = poses[t, :, :2], poses[t + 1, :, :2]
        segs = shapely.linestrings(np.stack([a, b], axis=1))
        d_obj = shapely.distance(segs, poly)
        bad = np.flatnonzero(d_obj < near_object)
        if bad.size:
            problems.append(
                f"step {t + 1}: robot {bad[0]} comes {d_obj[bad[0]]:.6g} from the "
                f"object, less than DR"
            )
        if instance.m > 1:
            i, j = np.triu_indices(instance.m, 1)
            r0 = a[i] - a[j]
            v = (b[i] - a[i]) - (b[j] - a[j])
            vv = np.einsum("ij,ij->i", v, v)
            s = np.clip(-np.einsum("ij,ij->i", r0, v) / np.where(vv > 0, vv, 1), 0, 1)
            closest = np.linalg.norm(r0 + s[:, None] * v, axis=1)
            k = np.flatnonzero(closest < near_disc)
            if k.size:
                problems.append(
                    f"step {t + 1}: robots {i[k[0]]} and {j[k[0]]} come "
                    f"{closest[k[0]]:.6g} apart, less than 2 DR"
                )
        if len(problems) > 20:
            break
    arrived = np.asarray(sim.arrival_step) >= 0
    goal = instance.tasks[np.asarray(sim.task_of)]
    final = poses[-1]
    off = np.linalg.norm(final[:, :2] - goal[:, :2], axis=1)
    err = np.abs((final[:, 2] - goal[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    for r in np.flatnonzero(
        arrived & ((off > tol * p.DR + rounding) | (err > p.delta_theta + 1e-12))
    ):
        problems.append(
            f"robot {r} counts as arrived but stands {off[r]:.3g} from its "
            f"task-point with heading error {err[r]:.3g}"
        )
    travelled = np.linalg.norm(np.diff(poses[:, :, :2], axis=0), axis=2).sum(axis=0)
    planned = np.asarray(sim.planned)
    # Each step's length rounds by about an ulp of the coordinates (1e14 is an ulp of 0.016),
    # and so does each segment of the planned path: allow that much per step.
    scale = np.maximum(np.abs(poses[:, :, :2]).max(axis=(0, 2)), planned)
    slack = tol * p.DR + _ULPS * len(poses) * scale
    for r in np.flatnonzero(arrived & (travelled < planned - slack)):
        problems.append(
            f"robot {r} travelled {travelled[r]:.6g}, less than its planned {sim.planned[r]:.6g}"
        )
    if sim.status == "formed" and not arrived.all():
        problems.append("status 'formed' but not every robot arrived")
    if sim.status != "formed" and not sim.stalled:
        problems.append("stalled without a diagnosis")
    return problems


@dataclass(frozen=True)
class SavedRun:
    """A run as ``blabench simulate --trajectory`` saves it: what :func:`motion_problems` reads.

    Attributes
    ----------
    poses : ndarray, shape (steps + 1, m, 3)
    task_of, arrival_step : ndarray of int, shape (m,)
    planned : ndarray, shape (m,)
    status : str
    stalled : tuple of int
        The robots flagged as stalled.
    """

    poses: np.ndarray
    task_of: np.ndarray
    arrival_step: np.ndarray
    planned: np.ndarray
    status: str
    stalled: tuple[int, ...]


def load_run(path: str | Path, m: int) -> SavedRun:
    """Read a run saved by ``blabench simulate --trajectory``, checked against its m robots.

    Raises
    ------
    InvalidRunError
        The file is not such an NPZ (or predates its ``arrival_step``, ``planned``,
        ``status`` and ``stalled``), or a field has the wrong shape, holds a
        non-finite pose, or is not a permutation of the task-points.
    """
    path, src = Path(path), str(path)

    def bad(message: str, field: str | None = None) -> InvalidRunError:
        return InvalidRunError(message, field=field, value=src, source=src)

    if not path.is_file():  # missing, a folder, a FIFO (np.load would block)
        raise bad("no such regular file" if not path.exists() else "not a regular file")
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a lone .npy array
            raise ValueError("one array")
        with data:
            fields = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        raise bad("not a run saved by simulate --trajectory (an .npz of arrays)") from None
    need = ("poses", "task_of", "arrival_step", "planned", "status", "stalled")
    missing = [k for k in need if k not in fields]
    if missing:
        raise bad(f"lacks {', '.join(missing)} (save it again with simulate --trajectory)")
    poses = fields["poses"]
    if poses.ndim != 3 or poses.shape[1:] != (m, 3) or poses.dtype.kind not in "fi":
        raise bad(f"expected numbers of shape (steps + 1, {m}, 3), got {poses.shape}", "poses")
    if not np.isfinite(poses).all():
        raise bad("holds NaN or inf", "poses")
    for key in ("task_of", "arrival_step", "planned", "stalled"):
        a = fields[key]
        if a.ndim != 1 or (key != "stalled" and len(a) != m) or a.dtype.kind not in "fiu":
            raise bad(f"expected {m if key != 'stalled' else 'some'} numbers, got {a.shape}", key)
    task_of, stalled = fields["task_of"], fields["stalled"]
    if task_of.dtype.kind == "f" or not np.array_equal(np.sort(task_of), np.arange(m)):
        raise bad(f"not a permutation of the {m} task-points", "task_of")
    if stalled.dtype.kind == "f" or ((stalled < 0) | (stalled >= m)).any():
        raise bad(f"not robot numbers in [0, {m})", "stalled")
    status = fields["status"]
    if status.ndim != 0 or status.dtype.kind != "U":
        raise bad("expected a string", "status")
    return SavedRun(
        poses=poses.astype(float),
        task_of=task_of.astype(np.intp),
        arrival_step=fields["arrival_step"].astype(np.int64),
        planned=fields["planned"].astype(float),
        status=str(status),
        stalled=tuple(int(r) for r in stalled),
    )
