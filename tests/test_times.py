"""Every timed repeat is kept: the runner's ``times``, the store and its exports, the report.

No test here depends on how fast the machine is: the samples are compared with each
other (a median with the samples it is the median of), never with a number of seconds.
"""

import json
import sqlite3

import numba
import numpy as np
import pandas as pd
import pytest

import solvers
from blabench.errors import UnknownMethodError
from blabench.report import build_report
from blabench.runner import Cell, run_cell
from blabench.store import Store
from blabench.suite import InstanceSpec
from solvers import registry
from solvers.paths.base import PathSolver


def _cell(kind, method, repeats=4, folder=""):
    spec = InstanceSpec(generate={"shape": "hook", "robots": 5, "seed": 1})
    return Cell(
        "times", spec, kind, method, repeats, 0, 60.0, "csgraph-dijkstra", folder=str(folder)
    )


@pytest.mark.parametrize(
    ("kind", "method", "phases"),
    [
        ("paths", "two-direction", {"visibility", "prepare", "search"}),
        ("paths", "csgraph-dijkstra[threads=1]", {"visibility", "prepare", "search"}),
        ("assign", "bottleneck-linear", {"prepare", "solve", "certificate"}),
    ],
)
def test_a_cell_keeps_every_repeat_of_every_phase(tmp_path, kind, method, phases):
    row = run_cell(_cell(kind, method, folder=tmp_path))
    assert row["status"] == "ok", row["message"]
    times = row["times"]
    assert set(times) == {"total"} | phases
    assert all(len(v) == 4 for v in times.values())
    # the total of a repeat is the sum of its phases: the method's work
    np.testing.assert_allclose(times["total"], np.sum([times[p] for p in phases], axis=0))
    assert row["median_s"] == pytest.approx(np.median(times["total"]))
    q1, q3 = np.percentile(times["total"], [25, 75])
    assert row["spread_s"] == pytest.approx(q3 - q1)
    for p in phases:  # the metrics' phase times are the medians of the samples
        assert row["metrics"][f"{p}_s"] == pytest.approx(np.median(times[p]))


def test_a_simulate_cell_keeps_its_wall_times(tmp_path):
    row = run_cell(_cell("simulate", "linear", repeats=2, folder=tmp_path))
    assert row["status"] == "ok", row["message"]
    assert set(row["times"]) == {"total"} and len(row["times"]["total"]) == 2
    assert row["median_s"] == pytest.approx(np.median(row["times"]["total"]))


def test_a_failed_cell_has_no_samples():
    row = run_cell(_cell("paths", "no-such-method"))
    assert row["status"] == "failed" and row["times"] == {} and row["median_s"] is None


ROW = {
    "suite": "s",
    "instance": "i@0",
    "kind": "paths",
    "method": "two-direction",
    "status": "ok",
    "message": "",
    "repeats": 3,
    "median_s": 0.002,
    "spread_s": 0.001,
    "metrics": {
        "m": 2,
        "n": 8,
        "max_abs_error": 0.0,
        "wrong_entries": 0,
        "entries": 4,
        "pcm_max": 1.0,
        "reference": "csgraph-dijkstra",
    },
    "finished_at": "2026-12-17T00:00:00",
    "times": {"total": [0.001, 0.002, 0.003], "search": [0.0005, 0.001, 0.0015]},
}


def test_the_store_and_its_exports_keep_the_samples(tmp_path):
    with Store(tmp_path) as store:
        store.write(ROW)
        assert store.frame()["times"].tolist() == [ROW["times"]]
        parquet, csv = store.export()
    for df in (pd.read_parquet(parquet), pd.read_csv(csv)):
        assert json.loads(df["times"][0]) == ROW["times"]


def test_a_store_of_before_the_samples_is_upgraded_and_its_rows_have_none(tmp_path):
    db = sqlite3.connect(tmp_path / "results.sqlite")
    db.executescript("""
        CREATE TABLE cells (
            suite TEXT NOT NULL, instance TEXT NOT NULL, kind TEXT NOT NULL,
            method TEXT NOT NULL, status TEXT NOT NULL, message TEXT NOT NULL DEFAULT '',
            repeats INTEGER NOT NULL, median_s REAL, spread_s REAL,
            metrics TEXT NOT NULL DEFAULT '{}', finished_at TEXT NOT NULL,
            run INTEGER NOT NULL DEFAULT 0, PRIMARY KEY (suite, instance, kind, method));
        CREATE TABLE runs (id INTEGER PRIMARY KEY, environment TEXT NOT NULL);
        INSERT INTO cells VALUES ('s', 'old@0', 'paths', 'two-direction', 'ok', '', 1, 0.5,
                                  0.0, '{}', '2026-12-01T00:00:00', 0);
    """)
    db.close()
    with Store(tmp_path) as store:
        store.write(ROW)
        df = store.frame().set_index("instance")
    assert df.loc["old@0", "times"] == {} and df.loc["i@0", "times"] == ROW["times"]


def _timing_table(md):
    block = md.split("## Path methods: time of the whole PCM and its parts (ms)\n", 1)[1]
    lines = block.strip().split("\n\n")[0].splitlines()[2:]
    return {
        r[1].replace("\\", ""): r
        for r in ([c.strip() for c in line.strip("|").split(" | ")] for line in lines)
    }


def test_the_report_prints_the_median_and_iqr_of_the_samples_in_ms(tmp_path):
    total = [0.001, 0.002, 0.003, 0.004, 0.100]  # one slow repeat: the median is 3 ms
    rows = [
        ROW | {"times": {"total": total, "visibility": total, "search": [0.0] * 5}, "repeats": 5},
        ROW
        | {
            "method": "csgraph-dijkstra",
            "repeats": 1,
            "times": {"total": [0.007], "visibility": [0.006], "search": [0.001]},
        },
    ]
    with Store(tmp_path) as store:
        for r in rows:
            store.write(r)
    table = _timing_table(build_report(tmp_path)[0].read_text())
    assert table["two-direction"][2:4] == ["5", "3 (2–4)"]  # median (25th–75th percentile)
    # one repeat: no range; no set-up recorded: a dash
    assert table["csgraph-dijkstra"][2:7] == ["1", "7", "6", "–", "1"]


class _Counts(PathSolver):
    """A path solver that records how many numba threads its search may use."""

    name = "thread-counter"
    seen: list[int] = []

    def prepare(self, instance, graph):
        self._m = instance.m

    def solve(self):
        _Counts.seen.append(numba.get_num_threads())
        return np.zeros((self._m, self._m)), [[np.zeros((2, 2))] * self._m] * self._m


def test_threads_1_runs_a_solver_on_one_thread_and_restores_the_count(own_registry):
    registry.register(_Counts)
    import blabench

    inst = blabench.generate("convex", robots=3, seed=0)
    before = numba.get_num_threads()
    _Counts.seen.clear()
    solvers.get("paths", "thread-counter[threads=1]").run(inst)
    solvers.get("paths", "thread-counter").run(inst)
    assert _Counts.seen == [1, before] and numba.get_num_threads() == before
    assert solvers.get("paths", "thread-counter[threads=1]").method == "thread-counter[threads=1]"
    assert solvers.get("paths", "thread-counter[threads=all]").method == "thread-counter"
    with pytest.raises(UnknownMethodError, match=r"threads\] must be one of all, 1, got 2"):
        solvers.get("paths", "thread-counter[threads=2]")


def test_a_method_listed_twice_with_other_repeats_is_refused(tmp_path):
    from blabench.suite import InvalidSuiteError, load_suite

    path = tmp_path / "twice.toml"
    path.write_text(
        'name = "twice"\n[[instances]]\n'
        'generate = { shape = "hook", robots = 5, seed = 1 }\n[solvers]\n'
        'paths = ["two-direction", { method = "two-direction", repeats = 7 }]\n'
    )
    with pytest.raises(InvalidSuiteError, match=r"is 'two-direction' again, with repeats 7"):
        load_suite(path)
    path.write_text(
        path.read_text().replace(
            '{ method = "two-direction", repeats = 7 }', '"two-direction[threads=all]"'
        )
    )
    assert [m.method for m in load_suite(path).paths] == ["two-direction"]  # alike: once
