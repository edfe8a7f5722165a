"""Strict certificates, matrix types and method parameters (issue #16), library and CLI."""

import dataclasses
import json

import numpy as np
import pytest

import blabench
import solvers
from blabench import validate
from blabench.assignment import Assignment, Certificate, all_finite, as_cost_matrix
from blabench.cli import main
from blabench.errors import InvalidInstanceError, InvalidMatrixError, UnknownMethodError, plain
from blabench.validate import certificate_problems, check_certificate

FORGED = np.array([[0, 500, 1e12], [500, 0, 1e12], [1e12, 1e12, 0]])


def test_forged_duals_do_not_prove_a_worse_sum():
    # sum 1000 where the optimum is 0: zero duals are feasible, but not tight
    worse = Assignment.from_task_of(
        FORGED, [1, 0, 2], method="x", certificate=Certificate(u=np.zeros(3), v=np.zeros(3))
    )
    assert any("not tight" in p for p in certificate_problems(FORGED, worse))
    good = solvers.assign(FORGED, "linear")
    assert good.sum_cost == 0 and check_certificate(FORGED, good)


def test_forged_cover_does_not_prove_a_bottleneck():
    cost = np.array([[1.0, 5.0], [6.0, 9.0]])
    a = solvers.assign(cost, "bottleneck")
    assert check_certificate(cost, a)
    worse = Assignment.from_task_of(cost, [0, 1], method="x", certificate=a.certificate)
    assert any("not the claimed bottleneck" in p for p in certificate_problems(cost, worse))
    cheat = Certificate(
        bottleneck=9.0, cover_rows=np.array([True, False]), cover_cols=np.array([False, False])
    )
    lie = Assignment.from_task_of(cost, [0, 1], method="x", certificate=cheat)
    assert any("is not covered" in p for p in certificate_problems(cost, lie))
    full = Certificate(
        bottleneck=9.0, cover_rows=np.array([True, True]), cover_cols=np.array([False, False])
    )
    lie = Assignment.from_task_of(cost, [0, 1], method="x", certificate=full)
    assert any("not fewer than 2" in p for p in certificate_problems(cost, lie))


def test_a_forged_scale_cannot_round_the_matrix_away():
    cert = Certificate(u=np.zeros(3), v=np.zeros(3), scale=3000)  # all entries -> 0
    worse = Assignment.from_task_of(FORGED, [1, 0, 2], method="x", certificate=cert)
    assert any("does not divide" in p for p in certificate_problems(FORGED, worse))


def test_overflowing_duals_fail():
    cost = np.array([[1.0, 2.0], [3.0, 4.0]])
    cert = Certificate(u=np.array([np.inf, 0.0]), v=np.zeros(2))
    a = Assignment.from_task_of(cost, [0, 1], method="x", certificate=cert)
    assert any("finite" in p for p in certificate_problems(cost, a))


def test_certificates_of_huge_entries_hold():
    cost = np.array([[1e308, 1.7e308], [1.7976931348623157e308, 1e308]])
    for method in ("linear", "bottleneck-linear"):
        a = solvers.assign(cost, method)
        assert a.task_of.tolist() == [0, 1] and check_certificate(cost, a)
        assert a.certificate.scale > 0 and "scaled_by" in a.info


@pytest.mark.parametrize(
    ("cost", "match"),
    [
        (np.array([[1 + 2j, 0], [0, 1]]), "dtype complex128"),
        (np.array([["2020-01-01"]], dtype="datetime64[D]"), "dtype datetime64"),
        (np.array([[1]], dtype="timedelta64[s]"), "dtype timedelta64"),
        ([[True, False], [False, True]], "dtype bool"),
        (np.array([["1", "2"], ["3", "4"]]), "numeric.*dtype <U1"),
        ([[None, 1], [1, 2]], r"cost\[0\]\[0\].*object with NoneType"),
        ([[10**400, 1], [1, 2]], r"cost\[0\]\[0\].*beyond the float range"),
        (np.array([[np.longdouble("1e400")]]), r"cost\[0\]\[0\].*beyond the float range"),
    ],
)
def test_matrices_that_are_not_costs(cost, match):
    with pytest.raises(InvalidMatrixError, match=match):
        solvers.assign(cost, "linear")


def test_integers_beyond_int64_are_costs():
    a = solvers.assign([[2**70, 1], [1, 2**70]], "linear")
    assert a.task_of.tolist() == [1, 0]


@pytest.mark.parametrize(
    ("method", "match"),
    [
        ("linear[backend=lap,backend=scipy]", "'backend' is given twice"),
        ("bottleneck-linear-mip[time_limit=nan]", "finite positive number, got nan"),
        ("bottleneck-linear-mip[time_limit=inf]", "finite positive number, got inf"),
        ("bottleneck-linear-mip[time_limit=-1]", "finite positive number, got -1"),
    ],
)
def test_bad_method_parameters(method, match):
    with pytest.raises(UnknownMethodError, match=match):
        solvers.get("assignment", method)


def _one_error_line(err):
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err


ANSWERS = [  # matrix, method, max, sum (a sum beyond the float range prints as null)
    ([[1e6, 2e6], [3e6, 1e6]], "bottleneck-linear", 1e6, 2e6),
    ([[2e6, 1.0], [1.0, 2e6]], "linear[backend=lap]", 1.0, 2.0),
    ([[3e-300, 1e-300], [1e-300, 3e-300]], "linear[backend=ortools]", 1e-300, 2e-300),
    ([[1e308, 1.7e308], [1.7976931348623157e308, 1e308]], "linear", 1e308, None),
    (
        [[1e308, 1.7e308], [1.7976931348623157e308, 1e308]],
        "bottleneck-linear-mip[backend=scip]",
        1e308,
        None,
    ),
    ([[1e308, 1.7e308], [1.7976931348623157e308, 1e308]], "bottleneck-linear-lp", 1e308, None),
]


@pytest.mark.parametrize(("cost", "method", "mx", "total"), ANSWERS)
def test_cli_answers_the_extremes(tmp_path, capsys, cost, method, mx, total):
    path = tmp_path / "c.npy"
    np.save(path, np.array(cost))
    assert main(["assign", str(path), "--method", method, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["max_cost"], out["sum_cost"]) == (mx, total)


@pytest.mark.parametrize(
    ("cost", "method", "phrase"),
    [
        (np.array([[1 + 2j, 0], [0, 1]]), "linear", "complex"),
        (np.array([["2020-01-01"]], dtype="datetime64[D]"), "linear", "datetime64"),
        (np.eye(2), "linear[backend=lap,backend=scipy]", "given twice"),
        (np.eye(2), "bottleneck-linear-mip[time_limit=nan]", "got nan"),
        (np.array([[np.finfo(float).max, 5e-324], [5e-324, 1.0]]), "linear", "span more"),
    ],
)
def test_cli_refuses_with_one_error_line(tmp_path, capsys, cost, method, phrase):
    path = tmp_path / "c.npy"
    np.save(path, cost)
    assert main(["assign", str(path), "--method", method]) == 2
    err = capsys.readouterr().err
    assert _one_error_line(err) and phrase in err


# ----------------------------------------------------------------------------- scale (#18)


def test_a_float64_matrix_is_checked_in_place_not_copied():
    cost = np.arange(16.0).reshape(4, 4)
    a = as_cost_matrix(cost)
    assert np.shares_memory(a, cost) and not a.flags.writeable and cost.flags.writeable
    for other in (np.asfortranarray(cost), cost.astype(np.float32), cost.astype(int)):
        b = as_cost_matrix(other)
        assert not np.shares_memory(b, other) and b.flags.c_contiguous
        np.testing.assert_array_equal(b, cost)


def test_the_first_nan_is_named_before_any_minus_inf():
    cost = np.ones((3, 3))
    cost[0, 0], cost[2, 1], cost[1, 2] = -np.inf, np.nan, np.nan
    with pytest.raises(InvalidMatrixError, match=r"cost\[1\]\[2\]: entries must not be NaN"):
        as_cost_matrix(cost)
    cost[1, 2] = cost[2, 1] = 1.0
    with pytest.raises(InvalidMatrixError, match=r"cost\[0\]\[0\]: entries must not be -inf"):
        as_cost_matrix(cost)
    cost[0, 0] = np.inf
    assert not all_finite(as_cost_matrix(cost)) and all_finite(np.ones((2, 2)))


@pytest.mark.parametrize(
    ("cost", "shown"),
    [
        (np.array([[1.0, np.nan], [0, 1]]), "got nan"),
        (np.array([[1.0, -np.inf], [0, 1]]), "got -inf"),
        (np.array([[2**53 + 1, 1], [1, 2]], dtype=np.int64), "9007199254740993 has no exact"),
        (np.array([[np.longdouble("1e400")]]), "(largest 1.7976931348623157e+308)"),
        (np.array([[np.float64(1.5), np.complex128(1j)], [1, 2]], dtype=object), "got dtype"),
    ],
)
def test_messages_print_plain_numbers(cost, shown):
    with pytest.raises(InvalidMatrixError) as err:
        as_cost_matrix(cost)
    assert shown in str(err.value) and "np." not in str(err.value)


def test_plain_shows_numpy_scalars_as_python_numbers():
    shown = [plain(x) for x in (np.float64("nan"), np.float64(1.5), np.int64(3), np.inf)]
    assert shown == ["nan", "1.5", "3", "inf"]
    assert plain(np.bool_(True)) == "True" and plain("a") == "'a'"
    assert "np." not in plain(np.longdouble(2) ** 1100)


def test_certificate_problems_print_plain_numbers():
    cost = np.array([[1.0, 2.0], [3.0, 1.0]])
    good = solvers.assign(cost, "bottleneck-linear")
    lie = Assignment.from_task_of(
        cost, [0, 1], method="x", certificate=Certificate(bottleneck=np.float64(0.5))
    )
    problems = certificate_problems(cost, lie)
    assert "the maximum 1.0 is not the claimed bottleneck 0.5" in problems
    assert not any("np." in p for p in problems) and check_certificate(cost, good)


def test_an_empty_problem_has_an_empty_proved_assignment():
    a = solvers.assign(np.zeros((0, 0)), "bottleneck-linear")
    assert a.task_of.shape == a.costs.shape == (0,) and a.status == "optimal"
    assert a.max_cost == a.sum_cost == 0.0 and a.sorted_costs.size == 0
    assert check_certificate(np.zeros((0, 0)), a)
    with pytest.raises(InvalidMatrixError, match=r"square, got shape \(0, 3\)"):
        solvers.assign(np.zeros((0, 3)))


@pytest.mark.parametrize("method", ["bottleneck-linear", "linear", "bottleneck"])
def test_certificates_are_checked_the_same_a_row_at_a_time(monkeypatch, method):
    rng = np.random.default_rng(5)
    cost = rng.uniform(0, 10, (40, 40))
    cost[rng.random((40, 40)) < 0.2] = np.inf
    cost[np.arange(40), rng.permutation(40)] = 1.0
    a = solvers.assign(cost, method)
    cert = a.certificate
    forged = [
        a,
        Assignment.from_task_of(cost, np.roll(a.task_of, 1), method="x", certificate=cert),
        Assignment.from_task_of(cost, a.task_of, method="x", certificate=replace_cert(cert)),
    ]
    whole = [certificate_problems(cost, f) for f in forged]
    monkeypatch.setattr(validate, "_BLOCK_ENTRIES", 1)  # one row a block
    assert [certificate_problems(cost, f) for f in forged] == whole
    assert whole[0] == [] and whole[2]


def replace_cert(cert):
    """The certificate with every dual raised (infeasible) and its cover emptied."""
    changes = {}
    if cert.u is not None:
        changes.update(u=cert.u + 1.0)
    if cert.cover_rows is not None:
        changes.update(cover_rows=np.zeros_like(cert.cover_rows))
    return dataclasses.replace(cert, **changes)


def test_path_costs_names_an_argument_of_the_wrong_type():
    with pytest.raises(
        InvalidInstanceError, match=r"instance: must be a blabench Instance, got dict"
    ):
        solvers.path_costs({})
    inst = blabench.generate("convex", robots=3, seed=1)
    with pytest.raises(InvalidInstanceError, match=r"graph: .*VisibilityGraph, got list"):
        solvers.path_costs(inst, graph=[])
