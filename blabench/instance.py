"""The instance model and its JSON format, schema ``blabench.instance/1``.

An :class:`Instance` is validated when it is made, whether from arrays, a dict or
a file, so a solver never sees a robot inside the object or a polygon that
crosses itself.  Every rejection is an :class:`~blabench.errors.InvalidInstanceError`
naming the field, the index and the value.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import reprlib
import stat
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree

from blabench.errors import InvalidInstanceError, OutputError, plain
from blabench.geometry import normalize_polygon

__all__ = [
    "SCHEMA",
    "COORD_LIMIT",
    "RESOLUTION",
    "TOUCH",
    "PARAM_LIMITS",
    "Params",
    "Instance",
    "load_instance",
    "save_instance",
    "write_atomic",
    "atomic_path",
    "brief",
]

SCHEMA = "blabench.instance/1"
_KEYS = ("schema", "name", "object", "robots", "tasks", "params", "meta")
_REQUIRED = ("schema", "object", "robots", "tasks")
# Discs may touch to within this fraction of DR: coordinates are stored rounded.  The
# motion check (validate.motion_problems) and a run's collision count judge by it too.
TOUCH = 1e-9
# Reachability grows the object by DR (1 - _REACH_TOL): a gap exactly 2 DR wide (discs
# touching both walls, within TOUCH) stays open by 2e-6 DR, far above float noise at any
# scale (DR >= RESOLUTION x the coordinates).  Arcs are drawn with _REACH_QUAD_SEGS
# segments a quarter, inscribed: a gap between two corners may look open up to 3e-4 DR
# narrower than 2 DR, never closed when it is not.
_REACH_TOL = 1e-6
_REACH_QUAD_SEGS = 32

COORD_LIMIT = 1e15
"""Largest magnitude of any coordinate or heading (and of DR, SR, DS).

Far below float overflow: differences and products of coordinates stay finite.
"""

RESOLUTION = 1e-6
"""DR, SR, DS and the object's extent must be at least this times max(1, R).

R is the largest ``|coordinate|`` of the instance.  Below it, float spacing and the
geometry's tolerance (1e-9 of the scene, ``blabench.geometry.EPS_REL``) are no
longer small against a robot, and a step SR that small would make a simulation
run ~1e6 * R / SR steps.  The floor max(1, R) keeps lengths above 1e-6, where
squares of lengths cannot underflow.
"""

PARAM_LIMITS: dict[str, tuple[float, float]] = {
    "DR": (RESOLUTION, COORD_LIMIT),
    "SR": (RESOLUTION, COORD_LIMIT),
    "DS": (RESOLUTION, COORD_LIMIT),
    "lambda_a": (1e-6, 100.0),
    "delta_theta": (1e-3, math.pi),  # the safety filter tries up to pi / delta_theta headings
}
"""The closed range of every parameter (before the relative rule of :data:`RESOLUTION`)."""


def brief(value: Any, limit: int = 60) -> str:
    """A short repr of any value, safe for huge ints, long strings and deep nesting."""
    if isinstance(value, np.generic):
        return plain(value)  # nan, 1.5, not np.float64(nan)
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of {value.bit_length()} bits"
    short = reprlib.Repr()
    short.maxlevel, short.maxstring, short.maxother, short.maxlong = 3, limit, limit, 40
    try:
        text = short.repr(value)
    except (ValueError, RecursionError):  # an int too long for str(), a deep custom object
        return f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass(frozen=True)
class Params:
    """Robot and controller parameters; the defaults are the paper's.

    Attributes
    ----------
    DR : float
        Robot radius.
    SR : float
        Longest step (length of a robot's PMDline; a task-point's is 2 SR); at most DS.
    DS : float
        Influence distance of obstacles and robots.
    lambda_a : float
        Attractive-segment factor: A_end lies lambda_a * DS from A_st.
    delta_theta : float
        Angle increment in radians (pi / 90).
    """

    DR: float = 0.15
    SR: float = 0.24
    DS: float = 1.2
    lambda_a: float = 0.8
    delta_theta: float = 0.0349066

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = PARAM_LIMITS[f.name]
            where = {"field": f"params.{f.name}", "value": value}
            if isinstance(value, bool | np.bool_) or not isinstance(
                value, int | float | np.integer | np.floating
            ):
                raise InvalidInstanceError(f"must be a number, got {brief(value)}", **where)
            try:
                number = float(value)
            except OverflowError:  # an int beyond float range
                number = math.inf
            if not math.isfinite(number) or number <= 0:
                raise InvalidInstanceError(
                    f"must be a finite positive number, got {brief(value)}", **where
                )
            if not lo <= number <= hi:
                raise InvalidInstanceError(f"must lie in [{lo:g}, {hi:g}], got {number!r}", **where)
            object.__setattr__(self, f.name, number)
        if self.SR > self.DS:  # a step past everything the robot senses (DS) could not be steered
            raise InvalidInstanceError(
                f"must be at most DS = {self.DS:g}, got {self.SR:g}",
                field="params.SR",
                value=self.SR,
            )

    @classmethod
    def from_dict(cls, data: Any) -> Params:
        """Build from a JSON object; missing keys take the defaults, unknown keys are errors."""
        if not isinstance(data, Mapping):
            raise InvalidInstanceError(
                f"must be an object, got {type(data).__name__}", field="params", value=data
            )
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise InvalidInstanceError(
                    f"unknown parameter {brief(key)} (known: {', '.join(sorted(known))})",
                    field="params",
                    value=key,
                )
        return cls(**data)


def _number_rows(value: Any, name: str, width: int, what: str) -> npt.NDArray[np.float64]:
    """Parse rows of ``width`` numbers, naming the first bad row or entry.

    Entries must be real numbers (no bools, strings or nested lists), finite and
    at most :data:`COORD_LIMIT` in magnitude.
    """
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise InvalidInstanceError(
                f"must hold real numbers, got dtype {value.dtype}",
                field=name,
                value=str(value.dtype),
            )
        arr = value.astype(float, copy=True)
    else:
        if not isinstance(value, list | tuple):
            raise InvalidInstanceError(
                f"must be a list of {what}, got {type(value).__name__}", field=name, value=value
            )
        for i, row in enumerate(value):
            if not isinstance(row, list | tuple | np.ndarray) or len(row) != width:
                raise InvalidInstanceError(
                    f"must be {what}, got {brief(row)}", field=name, index=i, value=row
                )
            for k, x in enumerate(row):
                if isinstance(x, bool | np.bool_) or not isinstance(
                    x, int | float | np.integer | np.floating
                ):
                    raise InvalidInstanceError(
                        f"must be a number, got {brief(x)}", field=name, index=(i, k), value=x
                    )
                if isinstance(x, int) and abs(x) > COORD_LIMIT:  # maybe beyond float range
                    raise InvalidInstanceError(
                        f"must be at most {COORD_LIMIT:g} in magnitude, got {brief(x)}",
                        field=name,
                        index=(i, k),
                        value=x,
                    )
        arr = np.array(value, dtype=float).reshape(len(value), width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InvalidInstanceError(
            f"must have shape (m, {width}), got {arr.shape}", field=name, value=arr.shape
        )
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, k = (int(x) for x in bad[0])
        x = arr[i, k]
        raise InvalidInstanceError(
            f"non-finite number {brief(x)}"
            + (
                " (a number past the float range, such as 1e400, reads as inf)"
                if np.isinf(x)
                else ""
            ),
            field=name,
            index=(i, k),
            value=float(x),
        )
    big = np.argwhere(np.abs(arr) > COORD_LIMIT)
    if big.size:
        i, k = (int(x) for x in big[0])
        raise InvalidInstanceError(
            f"must be at most {COORD_LIMIT:g} in magnitude, got {brief(arr[i, k])}",
            field=name,
            index=(i, k),
            value=float(arr[i, k]),
        )
    return arr


def _pose_array(value: Any, name: str) -> npt.NDArray[np.float64]:
    """Parse an (m, 3) array of [x, y, heading] rows, naming the bad row."""
    arr = _number_rows(value, name, 3, "[x, y, heading]")
    if len(arr) == 0:
        raise InvalidInstanceError("needs at least one entry (m >= 1)", field=name, value=0)
    return arr


def _polygon_array(value: Any) -> npt.NDArray[np.float64]:
    if isinstance(value, np.ndarray) and value.ndim != 2:
        return normalize_polygon(value, field="object")  # names the shape
    arr = _number_rows(value, "object", 2, "[x, y]")
    if len(arr) == 0:
        raise InvalidInstanceError(
            "a polygon needs at least 3 distinct vertices, got 0", field="object", value=0
        )
    return normalize_polygon(arr, field="object")


def _check_resolution(
    poly: np.ndarray, robots: np.ndarray, tasks: np.ndarray, params: Params
) -> None:
    """The :data:`RESOLUTION` rule: lengths not lost in the float spacing of the coordinates."""
    reach = max(
        1.0,
        float(np.abs(poly).max()),
        float(np.abs(robots[:, :2]).max()),
        float(np.abs(tasks[:, :2]).max()),
    )
    floor = RESOLUTION * reach
    extent = float(np.ptp(poly, axis=0).max())
    lengths = {f"params.{k}": getattr(params, k) for k in ("DR", "SR", "DS")}
    for name, value in {**lengths, "object": extent}.items():
        if value < floor:
            what = "its extent " if name == "object" else ""
            raise InvalidInstanceError(
                f"{what}{value:g} is below {RESOLUTION:g} x the largest coordinate "
                f"{reach:g}: too small to resolve at that distance from the origin (scale "
                "or translate the instance)",
                field=name,
                value=value,
            )


def _check_clear_of_object(poses: np.ndarray, polygon: shapely.Polygon, dr: float, name: str):
    pts = shapely.points(poses[:, :2])
    inside = np.flatnonzero(shapely.intersects(polygon, pts))
    if inside.size:
        i = int(inside[0])
        raise InvalidInstanceError(
            f"centre {poses[i, :2].tolist()} lies inside the object or on its boundary",
            field=name,
            index=i,
            value=poses[i, :2].tolist(),
        )
    dist = shapely.distance(polygon, pts)
    close = np.flatnonzero(dist < dr * (1 - TOUCH))
    if close.size:
        i = int(close[0])
        raise InvalidInstanceError(
            f"disc of radius DR={dr:g} at {poses[i, :2].tolist()} overlaps the object "
            f"(centre {dist[i]:.6g} from its boundary, less than DR by {_short(dist[i], dr, dr)})",
            field=name,
            index=i,
            value=poses[i, :2].tolist(),
        )


def _closed_off(polygon: shapely.Polygon, dr: float) -> shapely.MultiPolygon | None:
    """The regions a disc of radius ``dr`` cannot reach from outside the object, or None.

    They are the holes of the object grown by ``dr``: the bounded components of
    the plane minus the grown object, closed off where the object's gaps (a
    ring's mouth, a slot) are narrower than 2 ``dr``.  One buffer; None (the
    usual case) when it has no hole.
    """
    grown = shapely.buffer(polygon, dr * (1 - _REACH_TOL), quad_segs=_REACH_QUAD_SEGS)
    holes = [shapely.Polygon(ring) for part in shapely.get_parts(grown) for ring in part.interiors]
    if not holes:
        return None
    region = shapely.MultiPolygon(holes)
    shapely.prepare(region)
    return region


def _check_routable(poly: np.ndarray, robots: np.ndarray, tasks: np.ndarray, dr: float) -> None:
    """Refuse points a disc reaches only through gaps the disc routes cannot resolve.

    The finest router grows the object by 1.00003 DR (:data:`blabench.routes.TIGHT_MARGIN`
    and its chords): past a mouth under 2.00006 DR, or round a bend of a slot that
    narrow, it has no route, and a run could only stall.
    """
    from blabench.routes import TIGHT_GAP, GrownObject  # scipy's graphs: loaded on use

    grown = GrownObject(poly, dr, tight=True)
    why = (
        f"reaches it only through a gap narrower than about {TIGHT_GAP:g} DR, or round a "
        "bend of a slot that narrow, which the disc routes do not resolve (they keep "
        "1.00003 DR off the object)"
    )
    for poses, name in ((robots, "robots"), (tasks, "tasks")):
        _refuse_first(grown.closed_in(poses), poses, name, dr, why)


def _check_reachable(
    poses: np.ndarray, closed: shapely.MultiPolygon | None, dr: float, name: str
) -> None:
    if closed is not None:
        shut = shapely.contains_xy(closed, poses[:, 0], poses[:, 1])
        why = (
            "cannot reach it from outside the object (it lies in a region closed off where "
            "the object's gaps are narrower than 2 DR)"
        )
        _refuse_first(shut, poses, name, dr, why)


def _refuse_first(shut: np.ndarray, poses: np.ndarray, name: str, dr: float, why: str) -> None:
    """Raise for the first pose marked in ``shut``: a disc of radius DR there ``why``."""
    at = np.flatnonzero(shut)
    if at.size:
        i = int(at[0])
        raise InvalidInstanceError(
            f"centre {poses[i, :2].tolist()}: a disc of radius DR={dr:g} {why}",
            field=name,
            index=i,
            value=poses[i, :2].tolist(),
        )


def _check_spacing(poses: np.ndarray, min_dist: float, name: str, what: str) -> None:
    pairs = cKDTree(poses[:, :2]).query_pairs(min_dist * (1 - TOUCH), output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(x) for x in pairs[np.lexsort(pairs.T[::-1])][0])
        d = float(np.hypot(*(poses[i, :2] - poses[j, :2])))
        raise InvalidInstanceError(
            f"{what} {name}[{i}]: centres {d:.6g} apart, less than 2 DR = {min_dist:g} "
            f"by {_short(d, min_dist, min_dist / 2)}",
            field=name,
            index=j,
            value=poses[j, :2].tolist(),
        )


def _short(value: float, need: float, dr: float) -> str:
    """How far ``value`` falls short of ``need``, in DR: readable where both print alike."""
    return f"{(need - value) / dr:.2g} DR"


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Instance:
    """One formation problem: an object, m robots and m task-points.

    Construction validates and normalises the input; every field is read-only.

    Attributes
    ----------
    object : ndarray, shape (n, 2)
        The object polygon, normalised (:func:`blabench.geometry.normalize_polygon`).
    robots : ndarray, shape (m, 3)
        Robot poses ``x, y, heading``; the heading (radians) is the PMDline direction.
    tasks : ndarray, shape (m, 3)
        Task-point poses; the heading is the direction the robot must face on arrival.
    params : Params
    name : str
    meta : dict
        Free-form provenance (generator, seed, options).

    Raises
    ------
    InvalidInstanceError
        On any input listed under "Rules" in ``docs/instance-format.rst``: a bad polygon,
        non-finite numbers, robots or task-points inside the object or with
        discs overlapping it, robots or task-points a disc of radius DR cannot
        reach from outside the object (in a region closed off where its gaps
        are narrower than 2 DR) or the disc routes do not reach (past a gap
        under 2.00006 DR), robots overlapping each other, task-points closer
        than 2 DR, or mismatched counts.
    """

    object: npt.NDArray[np.float64]
    robots: npt.NDArray[np.float64]
    tasks: npt.NDArray[np.float64]
    params: Params = field(default_factory=Params)
    name: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.params, Params):
            set_(self, "params", Params.from_dict(self.params))
        if not isinstance(self.name, str):
            raise InvalidInstanceError(
                f"must be a string, got {self.name!r}", field="name", value=self.name
            )
        if not isinstance(self.meta, Mapping):
            raise InvalidInstanceError(
                f"must be an object, got {type(self.meta).__name__}",
                field="meta",
                value=self.meta,
            )
        try:  # a JSON-clean copy
            set_(self, "meta", json.loads(json.dumps(dict(self.meta))))
        except (TypeError, ValueError, RecursionError) as exc:
            raise InvalidInstanceError(
                f"must be plain JSON (numbers, strings, lists, objects, nested at most "
                f"~{sys.getrecursionlimit() // 2} deep): {type(exc).__name__}: {brief(str(exc))}",
                field="meta",
                value=type(self.meta).__name__,
            ) from None
        poly = _polygon_array(self.object)
        robots = _pose_array(self.robots, "robots")
        tasks = _pose_array(self.tasks, "tasks")
        if len(robots) != len(tasks):
            raise InvalidInstanceError(
                f"{len(robots)} robots but {len(tasks)} task-points: the counts must match",
                field="tasks",
                value=len(tasks),
            )
        _check_resolution(poly, robots, tasks, self.params)
        dr = self.params.DR
        shape = shapely.Polygon(poly)
        shapely.prepare(shape)
        _check_clear_of_object(robots, shape, dr, "robots")
        _check_clear_of_object(tasks, shape, dr, "tasks")
        closed = _closed_off(shape, dr)
        _check_reachable(robots, closed, dr, "robots")
        _check_reachable(tasks, closed, dr, "tasks")
        _check_routable(poly, robots, tasks, dr)
        _check_spacing(robots, 2 * dr, "robots", "disc overlaps robot")
        _check_spacing(tasks, 2 * dr, "tasks", "too close to task-point")
        set_(self, "object", _readonly(poly))
        set_(self, "robots", _readonly(robots))
        set_(self, "tasks", _readonly(tasks))

    @property
    def m(self) -> int:
        """Number of robots (and of task-points)."""
        return len(self.robots)

    @property
    def n_vertices(self) -> int:
        """Number of polygon vertices."""
        return len(self.object)

    @functools.cached_property
    def digest(self) -> str:
        """The SHA-256 of the instance's content: its object, poses and parameters.

        Name and meta are left out (they change no result), so two files of one
        instance share a digest, and an edited file gets a new one.  Results,
        caches and visibility graphs are keyed by it, never by a file name.
        """
        content = {
            "object": self.object.tolist(),
            "robots": self.robots.tolist(),
            "tasks": self.tasks.tolist(),
            "params": asdict(self.params),
        }
        return hashlib.sha256(json.dumps(content).encode()).hexdigest()

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of schema ``blabench.instance/1``."""
        return {
            "schema": SCHEMA,
            "name": self.name,
            "object": self.object.tolist(),
            "robots": self.robots.tolist(),
            "tasks": self.tasks.tolist(),
            "params": asdict(self.params),
            "meta": self.meta,
        }

    def to_json(self) -> str:
        """Serialise to JSON text (deterministic: same instance, same bytes)."""
        d = self.to_dict()
        arrays = ("object", "robots", "tasks")
        rows = {k: ",\n    ".join(json.dumps(r) for r in d[k]) for k in arrays}
        # One vertex or pose per line: readable, diffable, still plain JSON.
        parts = [
            f'  "schema": {json.dumps(d["schema"])}',
            f'  "name": {json.dumps(d["name"])}',
            *(f'  "{k}": [\n    {rows[k]}\n  ]' for k in arrays),
            f'  "params": {json.dumps(d["params"])}',
            f'  "meta": {json.dumps(d["meta"], sort_keys=True)}',
        ]
        return "{\n" + ",\n".join(parts) + "\n}\n"

    @classmethod
    def from_dict(cls, data: Any) -> Instance:
        """Build and validate an instance from a parsed JSON object."""
        if not isinstance(data, Mapping):
            raise InvalidInstanceError(
                f"an instance must be a JSON object, got {type(data).__name__}", value=data
            )
        for key in data:
            if key not in _KEYS:
                raise InvalidInstanceError(
                    f"unknown key {brief(key)} (allowed: {', '.join(_KEYS)})",
                    field=key if isinstance(key, str) else brief(key),
                    value=key,
                )
        for key in _REQUIRED:
            if key not in data:
                raise InvalidInstanceError("missing required key", field=key)
        if not isinstance(data["schema"], str) or data["schema"] != SCHEMA:
            raise InvalidInstanceError(
                f"unsupported schema {brief(data['schema'])}, expected {SCHEMA!r}",
                field="schema",
                value=data["schema"],
            )
        return cls(
            object=data["object"],
            robots=data["robots"],
            tasks=data["tasks"],
            params=Params.from_dict(data.get("params", {})),
            name=data.get("name", ""),
            meta=data.get("meta", {}),
        )


def load_instance(path: str | os.PathLike[str]) -> Instance:
    """Read and validate an instance file.

    Raises
    ------
    InvalidInstanceError
        If the file is not a regular file, cannot be read, is not UTF-8 JSON
        (nested too deep, a number too long), or holds an invalid instance; the
        message starts with the file name.
    """
    path = Path(path)

    def fail(message: str) -> InvalidInstanceError:
        return InvalidInstanceError(message, value=str(path), source=str(path))

    try:
        if path.exists() and not path.is_file():  # a FIFO or a device would block or not end
            raise fail("cannot read: not a regular file (a folder, FIFO or device)")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise fail(f"cannot read: {exc.__class__.__name__}: {exc}") from None
    try:
        # NaN and Infinity parse, so that validation can name their field and index.
        data = json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as exc:
        raise fail(f"key {exc.args[0]!r} is given twice in one object") from None
    except json.JSONDecodeError as exc:
        raise fail(f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        raise fail("not usable JSON: nested too deep") from None
    except ValueError as exc:  # an integer of more than 4300 digits, say
        if "integer string conversion" in str(exc):  # Python's advice is not the user's
            exc = f"an integer of more than {sys.get_int_max_str_digits()} digits"
        raise fail(f"not usable JSON: {exc}") from None
    try:
        return Instance.from_dict(data)
    except InvalidInstanceError as exc:
        raise exc.with_source(str(path)) from None
    except RecursionError:  # pragma: no cover - every nested value is checked before use
        raise fail("not usable JSON: nested too deep") from None


class _DuplicateKey(Exception):
    pass


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object, refusing a key given twice (JSON would keep the last one silently)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def save_instance(instance: Instance, path: str | os.PathLike[str]) -> Path:
    """Write an instance file atomically (a temporary file renamed into place)."""
    return write_atomic(path, instance.to_json())


def _umask() -> int:
    """The process's umask, read without changing it where the system tells it."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but brief)
    os.umask(mask)
    return mask


def check_output(path: str | os.PathLike[str]) -> os.stat_result | None:
    """The status of an existing output target, or None; refuse all but a regular file.

    Raises
    ------
    OutputError
        If ``path`` is a symbolic link, a FIFO, a device, a socket or a folder.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror}", str(path)) from None
    if stat.S_ISLNK(st.st_mode):
        raise OutputError(
            "is a symbolic link: refusing to replace it (write to its target or remove it first)",
            str(path),
        )
    if not stat.S_ISREG(st.st_mode):
        kind = {
            stat.S_IFIFO: "a FIFO",
            stat.S_IFCHR: "a character device",
            stat.S_IFBLK: "a block device",
            stat.S_IFSOCK: "a socket",
            stat.S_IFDIR: "a folder",
        }.get(stat.S_IFMT(st.st_mode), "not a regular file")
        raise OutputError(f"is {kind}, not a regular file: refusing to replace it", str(path))
    return st


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """A unique temporary file next to ``path``, renamed onto it when the block ends.

    If the block raises (KeyboardInterrupt included) the temporary file is removed
    and ``path`` is untouched.  An existing ``path`` must be a regular file, not a
    symbolic link, FIFO, device, socket or folder
    (:class:`~blabench.errors.OutputError`): replacing those with a regular file
    would do harm (``-o /dev/full`` as root).  A new file gets the mode the umask
    gives (0644 under umask 022); a replaced file keeps its mode.

    Parameters
    ----------
    path : path-like
    suffix : str
        The temporary file's suffix, for writers that choose a format by it.
    """
    path = Path(path)
    existing = check_output(path)
    mode = stat.S_IMODE(existing.st_mode) if existing is not None else 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent or ".")
    try:
        os.fchmod(fd, mode)  # mkstemp makes it 0600
        os.close(fd)
        yield Path(tmp)
        check_output(path)  # it may have been made a link or FIFO meanwhile
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike[str], content: str | Callable[[BinaryIO], Any]) -> Path:
    """Write ``path`` through a temporary file, so no partial file is ever left.

    ``content`` is text, or a function that writes the binary file it is given
    (``lambda f: np.save(f, a)``).  The target rules of :func:`atomic_path` apply.

    Raises
    ------
    OutputError
        If ``path`` exists and is not a regular file, or is a symbolic link.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        if isinstance(content, str):
            tmp.write_text(content, encoding="utf-8")
        else:
            with open(tmp, "wb") as fh:
                content(fh)
    return path
