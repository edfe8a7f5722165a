"""Benchmark suites: TOML files naming instances and the solvers to run on them.

A suite file (``instances/<name>.toml``)::

    name = "paper"         # a plain name (the output folder is reports/<name>), no path
    description = "..."
    repeats = 3            # timed repeats per cell (median and spread are kept)
    warmup = 1             # untimed runs before them
    timeout = 120          # seconds; a cell whose median is slower is a "timeout" row,
                           # as is one still running after (warmup + repeats + 1) x
                           # timeout (at least 10 s): it is stopped (its process or
                           # Dask worker restarted)

    [[instances]]          # a stored instance file, relative to the suite file
    file = "paper/hook-m23-s1.json"

    [[instances]]          # or a generated one: the arguments of blabench.generate
    generate = { shape = "random", robots = 500, seed = 1, vertices = 200 }

    [solvers]
    paths = ["two-direction", "visibility-dijkstra", "csgraph-dijkstra"]
    assignment = ["linear", { method = "bottleneck-linear-mip", repeats = 1 }]
    simulate = ["linear", "bottleneck-linear"]   # assignments to drive, on the exact PCM
    reference_paths = "csgraph-dijkstra"         # the PCM the assignments are computed on

Every value is type-checked, every method string looked up in the solver registry
and every instance made once (for its content digest) when the suite is loaded, so
a mistake fails before any work is done; an instance that is well formed but cannot
be made (no room for its robots) stays, and its cells fail saying why.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from blabench.errors import BlabenchError

__all__ = [
    "DIGEST_CHARS",
    "InvalidSuiteError",
    "InstanceSpec",
    "MethodSpec",
    "Suite",
    "load_suite",
    "suite_path",
    "SUITES_DIR",
]

SUITES_DIR = Path(__file__).resolve().parents[1] / "instances"

_TOP = {"name", "description", "repeats", "warmup", "timeout", "instances", "solvers"}
_SOLVER_KEYS = {"paths", "assignment", "simulate", "reference_paths", "controllers"}
_FAMILY = {
    "paths": "paths",
    "assignment": "assignment",
    "simulate": "assignment",
    "controllers": "motion",
    "reference_paths": "paths",
}


class InvalidSuiteError(BlabenchError, ValueError):
    """A suite file is malformed: unknown key, unknown solver, missing instance."""


@dataclass(frozen=True)
class InstanceSpec:
    """One instance of a suite: a stored file or the arguments of ``blabench.generate``.

    ``digest`` is the :attr:`~blabench.instance.Instance.digest` of the instance it
    made when the suite was loaded (None if it could not be made: its cells fail,
    saying why).  Results and cached files are keyed by it, not by a file name.
    """

    file: Path | None = None
    generate: dict[str, Any] | None = None
    digest: str | None = None

    def load(self):
        """The instance (loaded or generated)."""
        from blabench.generator import generate
        from blabench.instance import load_instance

        if self.file is not None:
            return load_instance(self.file)
        args = dict(self.generate or {})
        return generate(
            args.pop("shape"), robots=args.pop("robots"), seed=args.pop("seed", 0), **args
        )

    @property
    def name(self) -> str:
        """A readable name: the file's stem, or the generator's arguments."""
        if self.file is not None:
            return self.file.stem
        g = dict(self.generate or {})
        rest = ",".join(f"{k}={g[k]}" for k in sorted(g) if k not in ("shape", "robots", "seed"))
        return f"{g['shape']}-m{g['robots']}-s{g.get('seed', 0)}" + (f"[{rest}]" if rest else "")

    @property
    def tag(self) -> str:
        """What names the instance's cached files: its digest's first 16 hex digits."""
        return self.digest[:DIGEST_CHARS] if self.digest else "unmade"

    @property
    def key(self) -> str:
        """The instance's identity in the results store: ``name@tag``."""
        return f"{self.name}@{self.tag}"


DIGEST_CHARS = 16  # 64 bits of the SHA-256: no two instances of one folder share them


@dataclass(frozen=True)
class MethodSpec:
    """One solver of a suite, with optional per-method repeats."""

    method: str
    repeats: int | None = None
    warmup: int | None = None


@dataclass(frozen=True)
class Suite:
    """A parsed, checked suite."""

    name: str
    path: Path
    description: str = ""
    repeats: int = 3
    warmup: int = 1
    timeout: float = 120.0
    instances: tuple[InstanceSpec, ...] = ()
    paths: tuple[MethodSpec, ...] = ()
    assignment: tuple[MethodSpec, ...] = ()
    simulate: tuple[MethodSpec, ...] = ()
    controllers: tuple[MethodSpec, ...] = field(default=(MethodSpec("moment"),))
    reference_paths: str = "csgraph-dijkstra"


def _fail(path: Path, message: str) -> InvalidSuiteError:
    return InvalidSuiteError(f"{path}: {message}")


_MOST_REPEATS = 10_000  # timed repeats or warm-up runs of one cell
_MOST_TIMEOUT = 1e6  # s (11 days): past it, a deadline is no deadline


def _count(path: Path, where: str, value: Any, least: int) -> int:
    """An integer from ``least`` to ``_MOST_REPEATS`` (not a bool, which TOML lets pass)."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or not (least <= value <= _MOST_REPEATS)
    ):
        raise _fail(
            path, f"{where} must be an integer from {least} to {_MOST_REPEATS}, got {value!r}"
        )
    return value


def _settings(ms: MethodSpec) -> str:
    """A method's repeats and warm-up as a suite lists them ("the suite's": not given)."""
    default = "(the suite's)"
    return ", ".join(
        f"{name} {default if v is None else v}"
        for name, v in (("repeats", ms.repeats), ("warmup", ms.warmup))
    )


def _methods(path: Path, key: str, value: Any) -> tuple[MethodSpec, ...]:
    import solvers

    if not isinstance(value, list):
        raise _fail(path, f"solvers.{key} must be a list of method strings, got {value!r}")
    out = []
    for k, item in enumerate(value):
        if isinstance(item, str):
            spec = MethodSpec(item)
        elif (
            isinstance(item, dict)
            and isinstance(item.get("method"), str)
            and set(item) <= {"method", "repeats", "warmup"}
        ):
            where = f"solvers.{key}[{k}]"
            spec = MethodSpec(
                item["method"],
                _count(path, f"{where}.repeats", item["repeats"], 1) if "repeats" in item else None,
                _count(path, f"{where}.warmup", item["warmup"], 0) if "warmup" in item else None,
            )
        else:
            raise _fail(
                path,
                f"solvers.{key}[{k}] must be a method string or "
                f"{{method = ..., repeats = ...}}, got {item!r}",
            )
        try:
            cls = solvers.registry.solver_class(_FAMILY[key], spec.method)
        except BlabenchError as exc:
            raise _fail(path, f"solvers.{key}[{k}]: {exc}") from None
        # one name for one solver: defaults dropped, so "linear[backend=scipy]" is "linear"
        canonical = cls.method_of(solvers.registry.parse_method(spec.method)[1])
        spec = replace(spec, method=canonical)
        same = [s for s in out if s.method == canonical]
        if same and same[0] != spec:  # the same method twice, with other repeats or warm-up
            raise _fail(
                path,
                f"solvers.{key}[{k}]: {item!r} is {canonical!r} again, with "
                f"{_settings(spec)} against {_settings(same[0])} before: list "
                "it once",
            )
        if not same:  # listed twice alike: run once
            out.append(spec)
    return tuple(out)


_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


def suite_path(name_or_path: str | Path) -> Path:
    """The file of a suite given by name (``paper``) or by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():  # a folder "paper" (an --out) is no suite
        return p
    return SUITES_DIR / f"{name_or_path}.toml"


def _read(path: Path, name_or_path: str | Path) -> dict[str, Any]:
    if not path.is_file():
        known = sorted(p.stem for p in SUITES_DIR.glob("*.toml"))
        raise InvalidSuiteError(f"no suite {str(name_or_path)!r} (suites: {', '.join(known)})")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise _fail(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML: {exc}") from None
    except OSError as exc:
        raise _fail(path, f"cannot read: {exc.strerror or exc}") from None


def _instance(path: Path, k: int, item: Any) -> InstanceSpec:
    """instances[k] of a suite file, made once to take its digest.

    An instance whose data is wrong (a bad file, a bad generator argument) fails the
    suite; one that is well formed but cannot be made (no room for its robots) stays,
    and its cells fail saying why.
    """
    from blabench.errors import InfeasibleError

    if isinstance(item, dict) and set(item) - {"file", "generate"}:
        raise _fail(
            path,
            f"instances[{k}]: unknown key "
            f"{sorted(set(item) - {'file', 'generate'})[0]!r} (allowed: file, "
            "generate)",
        )
    if not isinstance(item, dict) or set(item) not in ({"file"}, {"generate"}):
        raise _fail(path, f"instances[{k}] must have exactly one of 'file' or 'generate'")
    if "file" in item:
        if not isinstance(item["file"], str) or not item["file"]:
            raise _fail(path, f"instances[{k}].file must be a file name, got {item['file']!r}")
        f = (path.parent / item["file"]).resolve()
        if not f.is_file():
            raise _fail(path, f"instances[{k}].file: no such instance file {item['file']!r}")
        spec = InstanceSpec(file=f)
    else:
        g = item["generate"]
        if not isinstance(g, dict) or not {"shape", "robots"} <= set(g):
            raise _fail(path, f"instances[{k}].generate needs at least shape and robots")
        spec = InstanceSpec(generate=dict(g))
    try:
        return replace(spec, digest=spec.load().digest)
    except InfeasibleError:
        return spec
    except BlabenchError as exc:
        raise _fail(path, f"instances[{k}]: {exc}") from None
    except TypeError as exc:  # an argument the generator does not take
        raise _fail(path, f"instances[{k}].generate: {exc}") from None


def load_suite(name_or_path: str | Path) -> Suite:
    """Read and check a suite file.

    Every instance is made once (for its digest) and every method string is
    looked up, so a mistake fails here, before any work is done.

    Raises
    ------
    InvalidSuiteError
        Naming the file and the key: unknown keys, values of the wrong type or
        range, a name that is not a plain name, unknown solvers, missing or
        invalid instances.
    """
    path = suite_path(name_or_path)
    data = _read(path, name_or_path)
    for key in data:
        if key not in _TOP:
            raise _fail(path, f"unknown key {key!r} (allowed: {', '.join(sorted(_TOP))})")
    name = data.get("name", path.stem)
    # The name names the output folder (reports/<name>): a path would write elsewhere.
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name:
        raise _fail(
            path,
            f"name must be a plain name (letters, digits, '_', '.', '+', '-'; "
            f"no '/' or '..'), got {name!r}",
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(path, f"description must be a string, got {description!r}")
    solvers_table = data.get("solvers", {})
    if not isinstance(solvers_table, dict):
        raise _fail(path, f"solvers must be a table, got {solvers_table!r}")
    for key in solvers_table:
        if key not in _SOLVER_KEYS:
            raise _fail(
                path, f"unknown key solvers.{key} (allowed: {', '.join(sorted(_SOLVER_KEYS))})"
            )
    repeats = _count(path, "repeats", data.get("repeats", 3), 1)
    warmup = _count(path, "warmup", data.get("warmup", 1), 0)
    timeout = data.get("timeout", 120.0)
    if (
        isinstance(timeout, bool)
        or not isinstance(timeout, int | float)
        or not (0 < timeout <= _MOST_TIMEOUT)
    ):
        raise _fail(
            path,
            f"timeout must be a finite number of seconds > 0 and at most "
            f"{_MOST_TIMEOUT:g}, got {timeout!r}",
        )
    ref = solvers_table.get("reference_paths", "csgraph-dijkstra")
    if not isinstance(ref, str):
        raise _fail(path, f"solvers.reference_paths must be a method string, got {ref!r}")
    _methods(path, "reference_paths", [ref])
    methods = {
        key: _methods(path, key, solvers_table.get(key, default))
        for key, default in (
            ("paths", []),
            ("assignment", []),
            ("simulate", []),
            ("controllers", ["moment"]),
        )
    }
    items = data.get("instances", [])
    if not isinstance(items, list):
        raise _fail(path, f"instances must be an array of tables, got {items!r}")
    made = (_instance(path, k, item) for k, item in enumerate(items))
    specs = tuple({spec.key: spec for spec in made}.values())  # one instance listed twice
    if not specs:
        raise _fail(path, "the suite has no instances")
    return Suite(
        name=name,
        path=path,
        description=description,
        repeats=repeats,
        warmup=warmup,
        timeout=float(timeout),
        instances=specs,
        reference_paths=ref,
        **methods,
    )
