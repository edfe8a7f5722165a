"""Conformance of every registered path solver, and the registry's contract."""

import json
from importlib.metadata import EntryPoint

import numpy as np
import pytest

import blabench
import solvers
from blabench.cli import main
from blabench.errors import SolverUnavailableError, UnknownMethodError
from solvers import registry
from solvers.paths.base import PathSolver

PATH_METHODS = [r.name for r in solvers.available("paths")]
VARIANTS = ["two-direction[variant=literal]", "two-direction[variant=paper-order]"]


def _solver_or_skip(method):
    name, _ = solvers.parse_method(method)
    info = {r.name: r for r in solvers.available("paths")}[name]
    if not info.available:
        pytest.skip(f"{name} cannot run here: {info.reason}")


@pytest.fixture(scope="module")
def small():
    return blabench.generate("hook", robots=6, seed=4, layout="side")


@pytest.mark.parametrize("method", PATH_METHODS + VARIANTS)
def test_contract(method, small):
    _solver_or_skip(method)
    pc = solvers.path_costs(small, method)
    assert pc.method == method
    assert pc.lengths.dtype == np.float64 and pc.lengths.shape == (6, 6)
    assert np.isfinite(pc.lengths).all()
    assert not pc.lengths.flags.writeable
    euclid = np.linalg.norm(small.robots[:, None, :2] - small.tasks[None, :, :2], axis=-1)
    assert (pc.lengths >= euclid - 1e-9).all()
    for t in (pc.visibility_s, pc.prepare_s, pc.search_s):
        assert t >= 0
    p = pc.path(2, 3)
    assert p.ndim == 2 and p.shape[1] == 2
    np.testing.assert_array_equal(p[0], small.robots[2, :2])
    np.testing.assert_array_equal(p[-1], small.tasks[3, :2])
    with pytest.raises(IndexError):
        pc.path(6, 0)


@pytest.mark.parametrize("method", PATH_METHODS + VARIANTS)
def test_deterministic(method, small):
    _solver_or_skip(method)
    a = solvers.path_costs(small, method)
    b = solvers.path_costs(small, method)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    for i, j in [(0, 0), (5, 1), (3, 4)]:
        np.testing.assert_array_equal(a.path(i, j), b.path(i, j))


@pytest.mark.parametrize("method", PATH_METHODS + VARIANTS)
def test_single_robot(method):
    _solver_or_skip(method)
    inst = blabench.generate("spiral", robots=1, seed=0)
    pc = solvers.path_costs(inst, method)
    ref = solvers.path_costs(inst, "csgraph-dijkstra")
    assert pc.lengths.shape == (1, 1)
    np.testing.assert_allclose(pc.lengths, ref.lengths, atol=1e-6)


def test_every_registered_solver_is_a_path_solver():
    for name in PATH_METHODS:
        assert issubclass(registry._REGISTRY["paths"][name], PathSolver)


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("two-direction", ("two-direction", {})),
        ("two-direction[variant=literal]", ("two-direction", {"variant": "literal"})),
        (" lap[backend=lapjv, k=3, tol=0.5] ", ("lap", {"backend": "lapjv", "k": 3, "tol": 0.5})),
    ],
)
def test_parse_method(text, expect):
    assert solvers.parse_method(text) == expect


@pytest.mark.parametrize("bad", ["", "two direction", "x[variant]", "x[=1]", "[a=1]"])
def test_parse_method_rejects(bad):
    with pytest.raises(UnknownMethodError, match="method"):
        solvers.parse_method(bad)


def test_unknown_method_and_parameter():
    with pytest.raises(UnknownMethodError, match="unknown paths method 'dijkstra'.*known:"):
        solvers.get("paths", "dijkstra")
    with pytest.raises(UnknownMethodError, match="no parameter 'k'"):
        solvers.get("paths", "two-direction[k=1]")
    with pytest.raises(UnknownMethodError, match="must be one of exact, literal, paper-order"):
        solvers.get("paths", "two-direction[variant=clever]")


class _NeedsMissing(PathSolver):
    name = "needs-missing"
    requirements = ("no_such_package_blabench",)
    install = "pip install no_such_package_blabench"

    def prepare(self, instance, graph):  # pragma: no cover - never runs
        raise AssertionError

    solve = prepare


class _Plugin(PathSolver):
    """A third-party solver: straight segments, ignoring the object."""

    name = "straight-plugin"
    exact = False
    uses_visibility_graph = False

    def prepare(self, instance, graph):
        self._inst = instance

    def solve(self):
        r, t = self._inst.robots[:, :2], self._inst.tasks[:, :2]
        lines = tuple(tuple(np.vstack([a, b]) for b in t) for a in r)
        return np.linalg.norm(r[:, None] - t[None], axis=-1), lines


@pytest.fixture
def isolated_registry(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", {f: dict(v) for f, v in registry._REGISTRY.items()})
    monkeypatch.setattr(registry, "_BROKEN", [])
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    return monkeypatch


def test_missing_dependency_is_listed_unavailable(isolated_registry):
    registry.register(_NeedsMissing)
    row = {r.name: r for r in solvers.available("paths")}["needs-missing"]
    assert not row.available
    assert "no_such_package_blabench" in row.reason and "pip install" in row.reason
    with pytest.raises(SolverUnavailableError, match="cannot run here"):
        solvers.get("paths", "needs-missing")


def test_entry_point_plugins(isolated_registry, small):
    eps = [
        EntryPoint("straight", f"{__name__}:_Plugin", registry.ENTRY_POINT_GROUP),
        EntryPoint("broken", "no_such_module_blabench:Thing", registry.ENTRY_POINT_GROUP),
    ]
    isolated_registry.setattr(registry, "entry_points", lambda group: eps)
    rows = {r.name: r for r in solvers.available()}
    assert rows["straight-plugin"].available
    assert not rows["broken"].available and "failed to load" in rows["broken"].reason
    pc = solvers.path_costs(small, "straight-plugin")
    assert pc.lengths.shape == (6, 6)
    np.testing.assert_array_equal(pc.path(1, 2)[-1], small.tasks[2, :2])


def test_peer_skips_large_instances():
    big = blabench.generate("convex", robots=101, seed=0)
    info = {r.name: r for r in solvers.available("paths")}["pyvisgraph"]
    if not info.available:
        pytest.skip(info.reason)
    with pytest.raises(SolverUnavailableError, match="exceed"):
        solvers.path_costs(big, "pyvisgraph")


# ------------------------------------------------------------------ CLI


def test_cli_solve_json(tmp_path, capsys, small):
    path = blabench.save_instance(small, tmp_path / "s.json")
    assert main(["solve", str(path), "--paths", "two-direction", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"pcm", "task_of", "max_cost", "sum_cost", "paths_s", "assign_s"}
    ref = solvers.path_costs(small, "csgraph-dijkstra").lengths
    np.testing.assert_allclose(out["pcm"], ref, atol=1e-9)
    assert main(["solve", str(path)]) == 0
    assert "two-direction" in capsys.readouterr().out


@pytest.mark.parametrize("method", ["nope", "two-direction[variant=x]", "a b"])
def test_cli_solve_bad_method(tmp_path, capsys, small, method):
    path = blabench.save_instance(small, tmp_path / "s.json")
    assert main(["solve", str(path), "--paths", method]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: method") and err.count("\n") == 1


def test_cli_solvers(capsys):
    assert main(["solvers", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = {r["name"] for r in rows}
    assert {"two-direction", "visibility-dijkstra", "csgraph-dijkstra"} <= names
    assert main(["solvers"]) == 0
    assert "two-direction" in capsys.readouterr().out


# ------------------------------------------------------------------ assignment family

ASSIGN_METHODS = [r.name for r in solvers.available("assignment")]


def _assign_or_skip(method):
    info = {r.name: r for r in solvers.available("assignment")}[solvers.parse_method(method)[0]]
    if not info.available:
        pytest.skip(f"{method} cannot run here: {info.reason}")


@pytest.fixture(scope="module")
def pcm(small):
    return solvers.path_costs(small, "csgraph-dijkstra").lengths


@pytest.mark.parametrize("method", ASSIGN_METHODS)
def test_assignment_contract(method, pcm):
    from blabench.assignment import Assignment
    from blabench.validate import assignment_cost, is_valid_assignment

    _assign_or_skip(method)
    a = solvers.assign(pcm, method)
    assert isinstance(a, Assignment) and a.method == method
    assert a.task_of.dtype == np.intp and is_valid_assignment(pcm, a.task_of)
    assert (a.max_cost, a.sum_cost) == assignment_cost(pcm, a.task_of)[:2]
    assert list(a.sorted_costs) == sorted(a.costs, reverse=True)
    assert a.status in ("optimal", "feasible")
    np.testing.assert_array_equal(a.robot_of[a.task_of], np.arange(len(pcm)))
    assert not a.task_of.flags.writeable
    b = solvers.assign(pcm, method)
    np.testing.assert_array_equal(a.task_of, b.task_of)  # deterministic
    one = solvers.assign([[1.5]], method)
    assert one.task_of.tolist() == [0]


BOTTLENECK_OBJECTIVES = ("max", "max-then-sum", "lexicographic")


def _objective(method):
    return type(solvers.get("assignment", method)).objective


def test_every_assignment_method_declares_its_objective():
    for method in ASSIGN_METHODS:
        assert _objective(method) in ("sum", *BOTTLENECK_OBJECTIVES), method


def test_bottleneck_family_shares_z_on_a_pcm(pcm):
    # chosen by declared objective: a third-party method is held to its own kind only;
    # an exact one must reach z*, a heuristic (exact = False) may only stay above it
    family = [m for m in ASSIGN_METHODS if _objective(m) in BOTTLENECK_OBJECTIVES]
    z = {m: solvers.assign(pcm, m).max_cost for m in family}
    exact = {m: v for m, v in z.items() if type(solvers.get("assignment", m)).exact}
    assert len(exact) >= 4, exact
    z_star = min(exact.values())
    wrong = {m: v for m, v in exact.items() if v != z_star}
    assert not wrong, f"exact methods off z* = {z_star}: {wrong}"
    below = {m: v for m, v in z.items() if v < z_star}
    assert not below, f"below the exact methods' z* = {z_star}: {below}"
