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
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree

from blabench.errors import InvalidInstanceError
from blabench.geometry import normalize_polygon

__all__ = ["SCHEMA", "Params", "Instance", "load_instance", "save_instance"]

SCHEMA = "blabench.instance/1"
_KEYS = ("schema", "name", "object", "robots", "tasks", "params", "meta")
_REQUIRED = ("schema", "object", "robots", "tasks")
# Discs may touch to within this fraction of DR: coordinates are stored rounded.
_TOUCH = 1e-9


@dataclass(frozen=True)
class Params:
    """Robot and controller parameters; the defaults are the paper's.

    Attributes
    ----------
    DR : float
        Robot radius.
    SR : float
        Longest step (length of a robot's PMDline; a task-point's is 2 SR).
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
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InvalidInstanceError(
                    f"must be a number, got {value!r}", field=f"params.{f.name}", value=value
                )
            if not math.isfinite(value) or value <= 0:
                raise InvalidInstanceError(
                    f"must be a finite positive number, got {value!r}",
                    field=f"params.{f.name}", value=value,
                )
            object.__setattr__(self, f.name, float(value))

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
                    f"unknown parameter {key!r} (known: {', '.join(sorted(known))})",
                    field="params", value=key,
                )
        return cls(**data)


def _pose_array(value: Any, name: str) -> npt.NDArray[np.float64]:
    """Parse an (m, 3) array of [x, y, heading] rows, naming the bad row."""
    if isinstance(value, np.ndarray):
        arr = value.astype(float, copy=True)
    else:
        if not isinstance(value, list | tuple):
            raise InvalidInstanceError(
                f"must be a list of [x, y, heading], got {type(value).__name__}",
                field=name, value=value,
            )
        for i, row in enumerate(value):
            if not isinstance(row, list | tuple | np.ndarray) or len(row) != 3:
                raise InvalidInstanceError(
                    f"must be [x, y, heading], got {row!r}", field=name, index=i, value=row
                )
            for k, x in enumerate(row):
                if isinstance(x, bool) or not isinstance(x, int | float | np.number):
                    raise InvalidInstanceError(
                        f"must be a number, got {x!r}", field=name, index=(i, k), value=x
                    )
        arr = np.array(value, dtype=float).reshape(len(value), 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidInstanceError(
            f"must have shape (m, 3), got {arr.shape}", field=name, value=arr.shape
        )
    if len(arr) == 0:
        raise InvalidInstanceError("needs at least one entry (m >= 1)", field=name, value=0)
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, k = (int(x) for x in bad[0])
        raise InvalidInstanceError(
            f"non-finite number {arr[i, k]!r}", field=name, index=(i, k), value=float(arr[i, k])
        )
    return arr


def _polygon_array(value: Any) -> npt.NDArray[np.float64]:
    if not isinstance(value, list | tuple | np.ndarray):
        raise InvalidInstanceError(
            f"must be a list of [x, y] vertices, got {type(value).__name__}",
            field="object", value=value,
        )
    if not isinstance(value, np.ndarray):
        for i, row in enumerate(value):
            if not isinstance(row, list | tuple) or len(row) != 2:
                raise InvalidInstanceError(
                    f"must be [x, y], got {row!r}", field="object", index=i, value=row
                )
            for k, x in enumerate(row):
                if isinstance(x, bool) or not isinstance(x, int | float):
                    raise InvalidInstanceError(
                        f"must be a number, got {x!r}", field="object", index=(i, k), value=x
                    )
    if len(value) == 0:
        raise InvalidInstanceError(
            "a polygon needs at least 3 distinct vertices, got 0", field="object", value=0
        )
    return normalize_polygon(value, field="object")


def _check_clear_of_object(poses: np.ndarray, polygon: shapely.Polygon, dr: float, name: str):
    pts = shapely.points(poses[:, :2])
    inside = np.flatnonzero(shapely.intersects(polygon, pts))
    if inside.size:
        i = int(inside[0])
        raise InvalidInstanceError(
            f"centre {poses[i, :2].tolist()} lies inside the object or on its boundary",
            field=name, index=i, value=poses[i, :2].tolist(),
        )
    dist = shapely.distance(polygon, pts)
    close = np.flatnonzero(dist < dr * (1 - _TOUCH))
    if close.size:
        i = int(close[0])
        raise InvalidInstanceError(
            f"disc of radius DR={dr:g} at {poses[i, :2].tolist()} overlaps the object "
            f"(centre {dist[i]:.6g} from its boundary)", field=name, index=i,
            value=poses[i, :2].tolist(),
        )


def _check_spacing(poses: np.ndarray, min_dist: float, name: str, what: str) -> None:
    pairs = cKDTree(poses[:, :2]).query_pairs(min_dist * (1 - _TOUCH), output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(x) for x in pairs[np.lexsort(pairs.T[::-1])][0])
        d = float(np.hypot(*(poses[i, :2] - poses[j, :2])))
        raise InvalidInstanceError(
            f"{what} {name}[{i}]: centres {d:.6g} apart, less than 2 DR = {min_dist:g}",
            field=name, index=j, value=poses[j, :2].tolist(),
        )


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
        On any input listed under "Bad input" in ``DESIGN.md``: a bad polygon,
        non-finite numbers, robots or task-points inside the object or with
        discs overlapping it, robots overlapping each other, task-points closer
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
                f"must be an object, got {type(self.meta).__name__}", field="meta",
                value=self.meta,
            )
        set_(self, "meta", json.loads(json.dumps(dict(self.meta))))  # a JSON-clean copy
        poly = _polygon_array(self.object)
        robots = _pose_array(self.robots, "robots")
        tasks = _pose_array(self.tasks, "tasks")
        if len(robots) != len(tasks):
            raise InvalidInstanceError(
                f"{len(robots)} robots but {len(tasks)} task-points: the counts must match",
                field="tasks", value=len(tasks),
            )
        dr = self.params.DR
        shape = shapely.Polygon(poly)
        shapely.prepare(shape)
        _check_clear_of_object(robots, shape, dr, "robots")
        _check_clear_of_object(tasks, shape, dr, "tasks")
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
        content = {"object": self.object.tolist(), "robots": self.robots.tolist(),
                   "tasks": self.tasks.tolist(), "params": asdict(self.params)}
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
                    f"unknown key {key!r} (allowed: {', '.join(_KEYS)})", field=str(key),
                    value=key,
                )
        for key in _REQUIRED:
            if key not in data:
                raise InvalidInstanceError("missing required key", field=key)
        if data["schema"] != SCHEMA:
            raise InvalidInstanceError(
                f"unsupported schema {data['schema']!r}, expected {SCHEMA!r}", field="schema",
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
        If the file cannot be read, is not JSON, or holds an invalid instance;
        the message starts with the file name.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInstanceError(
            f"cannot read: {exc.__class__.__name__}: {exc}", value=str(path), source=str(path)
        ) from None
    try:
        # NaN and Infinity parse, so that validation can name their field and index.
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInstanceError(
            f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})",
            value=str(path), source=str(path),
        ) from None
    try:
        return Instance.from_dict(data)
    except InvalidInstanceError as exc:
        raise exc.with_source(str(path)) from None


def save_instance(instance: Instance, path: str | os.PathLike[str]) -> Path:
    """Write an instance file atomically (a temporary file renamed into place)."""
    return write_atomic(path, instance.to_json())


def write_atomic(path: str | os.PathLike[str], content: str | Callable[[BinaryIO], Any]) -> Path:
    """Write ``path`` through a temporary file, so no partial file is ever left.

    ``content`` is text, or a function that writes the binary file it is given
    (``lambda f: np.save(f, a)``).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent or ".")
    try:
        if isinstance(content, str):
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(content)
        else:
            with os.fdopen(fd, "wb") as fh:
                content(fh)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
