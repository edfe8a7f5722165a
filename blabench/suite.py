"""Benchmark suites: TOML files naming instances and the solvers to run on them.

A suite file (``instances/<name>.toml``)::

    name = "paper"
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

Every method string is checked against the solver registry when the suite is
loaded, so a typo fails before any work is done.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blabench.errors import BlabenchError

__all__ = ["InvalidSuiteError", "InstanceSpec", "MethodSpec", "Suite", "load_suite",
           "suite_path", "SUITES_DIR"]

SUITES_DIR = Path(__file__).resolve().parents[1] / "instances"

_TOP = {"name", "description", "repeats", "warmup", "timeout", "instances", "solvers"}
_SOLVER_KEYS = {"paths", "assignment", "simulate", "reference_paths", "controllers"}
_FAMILY = {"paths": "paths", "assignment": "assignment", "simulate": "assignment",
           "controllers": "motion"}


class InvalidSuiteError(BlabenchError, ValueError):
    """A suite file is malformed: unknown key, unknown solver, missing instance."""


@dataclass(frozen=True)
class InstanceSpec:
    """One instance of a suite: a stored file or the arguments of ``blabench.generate``."""

    file: Path | None = None
    generate: dict[str, Any] | None = None

    def load(self):
        """The instance (loaded or generated)."""
        from blabench.generator import generate
        from blabench.instance import load_instance

        if self.file is not None:
            return load_instance(self.file)
        args = dict(self.generate or {})
        return generate(args.pop("shape"), robots=args.pop("robots"), seed=args.pop("seed", 0),
                        **args)

    @property
    def key(self) -> str:
        """A stable identifier of the instance within its suite."""
        if self.file is not None:
            return self.file.stem
        g = dict(self.generate or {})
        rest = ",".join(f"{k}={g[k]}" for k in sorted(g) if k not in ("shape", "robots", "seed"))
        return f"{g['shape']}-m{g['robots']}-s{g.get('seed', 0)}" + (f"[{rest}]" if rest else "")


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


def _methods(path: Path, key: str, value: Any) -> tuple[MethodSpec, ...]:
    import solvers

    if not isinstance(value, list):
        raise _fail(path, f"solvers.{key} must be a list of method strings")
    out = []
    for k, item in enumerate(value):
        if isinstance(item, str):
            spec = MethodSpec(item)
        elif isinstance(item, dict) and isinstance(item.get("method"), str) and set(item) <= {
                "method", "repeats", "warmup"}:
            spec = MethodSpec(item["method"], item.get("repeats"), item.get("warmup"))
        else:
            raise _fail(path, f"solvers.{key}[{k}] must be a method string or "
                              f"{{method = ..., repeats = ...}}, got {item!r}")
        try:
            solvers.registry.solver_class(_FAMILY[key], spec.method)
        except BlabenchError as exc:
            raise _fail(path, f"solvers.{key}[{k}]: {exc}") from None
        out.append(spec)
    return tuple(out)


def suite_path(name_or_path: str | Path) -> Path:
    """The file of a suite given by name (``paper``) or by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():  # a folder "paper" (an --out) is no suite
        return p
    return SUITES_DIR / f"{name_or_path}.toml"


def load_suite(name_or_path: str | Path) -> Suite:
    """Read and check a suite file.

    Raises
    ------
    InvalidSuiteError
        Naming the file and the key: unknown keys, unknown solvers, missing
        instance files, bad values.
    """
    path = suite_path(name_or_path)
    if not path.is_file():
        known = sorted(p.stem for p in SUITES_DIR.glob("*.toml"))
        raise InvalidSuiteError(f"no suite {str(name_or_path)!r} (suites: {', '.join(known)})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML: {exc}") from None
    for key in data:
        if key not in _TOP:
            raise _fail(path, f"unknown key {key!r} (allowed: {', '.join(sorted(_TOP))})")
    solvers_table = data.get("solvers", {})
    for key in solvers_table:
        if key not in _SOLVER_KEYS:
            raise _fail(path, f"unknown key solvers.{key} "
                              f"(allowed: {', '.join(sorted(_SOLVER_KEYS))})")
    specs = []
    for k, item in enumerate(data.get("instances", [])):
        if not isinstance(item, dict) or set(item) not in ({"file"}, {"generate"}):
            raise _fail(path, f"instances[{k}] must have exactly one of 'file' or 'generate'")
        if "file" in item:
            f = (path.parent / item["file"]).resolve()
            if not f.is_file():
                raise _fail(path, f"instances[{k}].file: no such instance file {item['file']!r}")
            specs.append(InstanceSpec(file=f))
        else:
            g = item["generate"]
            if not isinstance(g, dict) or not {"shape", "robots"} <= set(g):
                raise _fail(path, f"instances[{k}].generate needs at least shape and robots")
            specs.append(InstanceSpec(generate=dict(g)))
    if not specs:
        raise _fail(path, "the suite has no instances")
    for key in ("repeats", "warmup"):
        v = data.get(key, 3 if key == "repeats" else 1)
        if not isinstance(v, int) or v < (1 if key == "repeats" else 0):
            raise _fail(path, f"{key} must be an integer >= {1 if key == 'repeats' else 0}")
    timeout = data.get("timeout", 120.0)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not timeout > 0:
        raise _fail(path, f"timeout must be a number of seconds > 0, got {timeout!r}")
    ref = solvers_table.get("reference_paths", "csgraph-dijkstra")
    _methods(path, "paths", [ref])
    return Suite(
        name=str(data.get("name", path.stem)),
        path=path,
        description=str(data.get("description", "")),
        repeats=data.get("repeats", 3),
        warmup=data.get("warmup", 1),
        timeout=float(timeout),
        instances=tuple(specs),
        paths=_methods(path, "paths", solvers_table.get("paths", [])),
        assignment=_methods(path, "assignment", solvers_table.get("assignment", [])),
        simulate=_methods(path, "simulate", solvers_table.get("simulate", [])),
        controllers=_methods(path, "controllers", solvers_table.get("controllers", ["moment"])),
        reference_paths=ref,
    )
