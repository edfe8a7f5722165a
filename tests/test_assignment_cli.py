"""The assign command and solve --assign."""

import json

import numpy as np
import pytest

import blabench
import solvers
from blabench.cli import main


def one_error_line(err):
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err


@pytest.mark.parametrize("suffix", [".npy", ".csv"])
def test_assign_matrix_file(tmp_path, capsys, suffix):
    cost = np.array([[8, 2, 3, 3], [2, 7, 5, 8], [0, 9, 8, 4], [2, 5, 6, 3]], float)
    path = tmp_path / f"c{suffix}"
    np.save(path, cost) if suffix == ".npy" else np.savetxt(path, cost, delimiter=",")
    assert main(["assign", str(path), "--method", "bottleneck-linear", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["max_cost"], out["sum_cost"], out["certified"]) == (5.0, 10.0, True)
    assert sorted(out["task_of"]) == [0, 1, 2, 3]
    assert main(["assign", str(path), "--method", "linear"]) == 0
    assert "sum 10" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("content", "suffix", "phrase"),
    [
        ("1,2,3\n4,5,6\n", ".csv", "square"),
        ("1,nan\n2,3\n", ".csv", "NaN"),
        ("1,-inf\n2,3\n", ".csv", "-inf"),
        ("inf,inf\n1,2\n", ".csv", "forbidden"),
        ("a,b\nc,d\n", ".csv", "cannot read"),
        ("1,2\n3,4\n", ".txt", ".npy or .csv"),
    ],
)
def test_assign_bad_matrix_exits_2(tmp_path, capsys, content, suffix, phrase):
    path = tmp_path / f"bad{suffix}"
    path.write_text(content)
    assert main(["assign", str(path)]) == 2
    err = capsys.readouterr().err
    assert one_error_line(err) and phrase in err


def test_assign_unknown_method_exits_2(tmp_path, capsys):
    path = tmp_path / "c.npy"
    np.save(path, np.eye(3))
    assert main(["assign", str(path), "--method", "hungarian"]) == 2
    assert one_error_line(capsys.readouterr().err)


def test_solve_with_assignment(tmp_path, capsys):
    inst = blabench.generate("cross", robots=12, seed=3, layout="side")
    path = blabench.save_instance(inst, tmp_path / "x.json")
    assert (
        main(
            [
                "solve",
                str(path),
                "--paths",
                "two-direction",
                "--assign",
                "bottleneck-linear",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    pcm = np.array(out["pcm"])
    a = solvers.assign(pcm, "bottleneck-linear")
    assert out["task_of"] == a.task_of.tolist()
    assert out["max_cost"] == a.max_cost and out["sum_cost"] == pytest.approx(a.sum_cost)
    assert out["paths_s"] > 0 and out["assign_s"] >= 0


@pytest.mark.parametrize(
    "method",
    ["bottleneck-linear-lp", "bottleneck-linear-mip", "bottleneck-linear-mip[backend=scip]"],
)
def test_json_stdout_stays_clean_of_solver_banners(tmp_path, capfd, method):
    path = tmp_path / "c.npy"
    np.save(path, np.array([[1.0, 5.0], [6.0, 9.0]]))
    assert main(["assign", str(path), "--method", method, "--json"]) == 0
    out = json.loads(capfd.readouterr().out)  # the whole of stdout is one JSON object
    assert (out["max_cost"], out["sum_cost"]) == (6.0, 11.0)
