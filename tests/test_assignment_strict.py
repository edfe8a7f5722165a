"""Strict certificates, matrix types and method parameters (issue #16), library and CLI."""

import json

import numpy as np
import pytest

import solvers
from blabench.assignment import Assignment, Certificate
from blabench.cli import main
from blabench.errors import InvalidMatrixError, UnknownMethodError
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
