"""The suite runner end to end: store, exports, reports, resume after SIGKILL, failures, Dask."""

import base64
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import psutil
import pytest

import blabench.visgraph
import solvers
from blabench.cli import main
from blabench.runner import cells_of, prepare, run_cell, run_suite
from blabench.store import LOCK_NAME, Store
from blabench.suite import InvalidSuiteError, load_suite
from solvers import registry
from solvers.assignment.base import AssignmentSolver
from solvers.paths.base import PathSolver

TINY = """
name = "tiny"
repeats = 1
warmup = 0
timeout = 60
[[instances]]
generate = {{ shape = "hook", robots = 5, seed = 1 }}
[[instances]]
generate = {{ shape = "comb", robots = 4, seed = 2, layout = "side" }}
[solvers]
paths = ["two-direction", "csgraph-dijkstra"]
assignment = [{assignment}]
simulate = ["linear", "bottleneck-linear"]
"""


def write_suite(tmp_path, assignment='"linear", "bottleneck-linear"', name="tiny.toml", text=None):
    path = tmp_path / name
    path.write_text(text or TINY.format(assignment=assignment))
    return path


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The tiny suite run serially through the CLI, with its report: (suite file, folder).

    Made once for the tests that read such a run; one that writes copies it (``copied``).
    """
    suite = write_suite(tmp_path_factory.mktemp("tiny-run"))
    out = suite.parent / "out"
    assert main(["run", "--suite", str(suite), "--out", str(out)]) == 0
    return suite, out


def copied(folder, tmp_path):
    return Path(shutil.copytree(folder, tmp_path / folder.name))


def test_end_to_end_through_the_cli(tmp_path, capsys, tiny_run):
    suite, out = tiny_run
    for name in ("results.sqlite", "results.parquet", "results.csv", "report.md", "report.html"):
        assert (out / name).is_file(), name
    cells = len(cells_of(load_suite(suite)))
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == cells == len(pd.read_csv(out / "results.csv"))
    assert set(df["status"]) == {"ok"}
    md = (out / "report.md").read_text()
    assert "The paper's claims, measured" in md and "Scenario hook-m5-s1" in md
    assert "; cells ran serially, one cell at a time" in md  # beside the runtime tables
    html = (out / "report.html").read_text()
    images = re.findall(r'<img src="data:image/png;base64,([^"]+)"', html)
    assert len(images) >= 2  # the GL/BT trajectories of both scenarios
    for img in images:
        assert base64.b64decode(img)[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'src="http' not in html  # self-contained
    out = copied(out, tmp_path)
    assert main(["run", "--suite", str(suite), "--out", str(out)]) == 0  # resumes
    assert f"{cells} already done" in capsys.readouterr().out
    assert main(["report", str(out)]) == 0


@pytest.mark.skipif(
    shutil.which("chromium") is None,
    reason="Debian's chromium is not installed (.ci/run installs it)",
)
def test_report_opens_in_headless_chromium(tmp_path, tiny_run):
    _, out = tiny_run
    shot = tmp_path / "shot.png"
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]
    dom = subprocess.run(
        ["chromium", *flags, "--dump-dom", (out / "report.html").as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    assert dom.count("<img") >= 2 and "The paper's claims" in dom
    subprocess.run(
        [
            "chromium",
            *flags,
            f"--screenshot={shot}",
            "--window-size=1200,1600",
            (out / "report.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
    )
    import matplotlib.image as mpimg

    pixels = mpimg.imread(shot)
    assert pixels.std() > 0.05  # not a blank page


GATED_RUN = """
import pathlib
import sys
import time

import numpy as np

from solvers import registry
from solvers.assignment.base import AssignmentSolver

REACHED, OPEN = pathlib.Path({reached!r}), pathlib.Path({open!r})


@registry.register
class Gate(AssignmentSolver):  # on m = 4: says it is there, waits for the gate to open
    name = "test-gate"

    def solve(self):
        if len(self.cost) == 4:
            REACHED.touch()
            for _ in range(12_000):  # (10 min at most: a test that failed to open it)
                if OPEN.exists():
                    break
                time.sleep(0.05)
        return np.arange(len(self.cost)), "optimal", {{}}


if __name__ == "__main__":
    from blabench.cli import main

    sys.exit(main(sys.argv[1:]))
"""


class _Gated:
    """A tiny run that cannot end before the test opens its gate: its command and files.

    One cell (the assignment of the second instance, m = 4) waits at the gate, so the run
    is caught mid-suite with the cells before it stored, however fast or busy the machine
    is (slow cells instead would race the test's polling).
    """

    def __init__(self, tmp_path, out, *flags):
        suite = write_suite(tmp_path, assignment='"linear", "test-gate"')
        self.reached, self.open = tmp_path / "gate-reached", tmp_path / "gate-open"
        script = tmp_path / "gated_run.py"
        script.write_text(GATED_RUN.format(reached=str(self.reached), open=str(self.open)))
        self.cmd = [
            sys.executable,
            str(script),
            "run",
            "--suite",
            str(suite),
            "--out",
            str(out),
            "--no-report",
            *flags,
        ]
        # its cells' count, from the same suite with a solver registered here
        self.total = len(cells_of(load_suite(write_suite(tmp_path, name="ungated.toml"))))


def _stored(db) -> list[tuple]:
    try:
        with sqlite3.connect(db) as con:
            return con.execute("SELECT instance, kind, method, finished_at FROM cells").fetchall()
    except sqlite3.OperationalError:  # not created yet
        return []


def _start_and_wait_at_the_gate(run: _Gated, db, rows: int) -> tuple[subprocess.Popen, list[tuple]]:
    """Start a gated run; return it once a cell waits at the gate and ``rows`` are stored."""
    # Python only turns SIGINT into KeyboardInterrupt if it is not ignored (as it is for
    # the background jobs of a non-interactive shell, and so maybe for this test run).
    proc = subprocess.Popen(
        run.cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    give_up = time.monotonic() + 600  # (bounds a failing test only: the run waits at the gate)
    before = []
    while (
        time.monotonic() < give_up
        and proc.poll() is None
        and not (run.reached.exists() and len(before) >= rows)
    ):
        time.sleep(0.05)
        before = _stored(db) if db.exists() else []
    return proc, before


def test_sigkill_then_resume_loses_and_duplicates_nothing(tmp_path):
    out = tmp_path / "out"
    run = _Gated(tmp_path, out)
    proc, before = _start_and_wait_at_the_gate(run, out / "results.sqlite", 3)
    children = psutil.Process(proc.pid).children()  # the cells' process among them
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    total = run.total
    assert 3 <= len(before) < total, "the run was not killed mid-suite"
    # (the bound only ends a failing test: a killed run's processes end at once)
    assert children and not psutil.wait_procs(children, timeout=60)[1], "left running"
    run.open.touch()
    subprocess.run(run.cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = _stored(out / "results.sqlite")
    keys = [r[:3] for r in after]
    assert len(keys) == len(set(keys)) == total
    assert set(before) <= set(after)  # finished cells kept, not redone


@pytest.mark.parametrize("jobs", [[], ["--jobs", "2"]], ids=["serial", "dask"])
def test_ctrl_c_says_what_is_kept_and_the_rerun_resumes(tmp_path, jobs):
    out = tmp_path / "out"
    run = _Gated(tmp_path, out, *jobs)
    proc, _ = _start_and_wait_at_the_gate(run, out / "results.sqlite", 3)
    children = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(signal.SIGINT)
    # (the bounds only end a failing test: Ctrl-C stops the run and its processes at once)
    err = proc.communicate(timeout=300)[1]
    assert children and not psutil.wait_procs(children, timeout=60)[1], "left running"
    total = run.total
    kept = _stored(out / "results.sqlite")
    assert proc.returncode == 130, err
    assert 3 <= len(kept) < total, "the run was not interrupted mid-suite"
    assert err.splitlines()[-1] == (
        f"error: interrupted: {len(kept)} of {total} cells are "
        f"stored in {out}; the same command resumes the run"
    )
    assert not re.search(r'File "[^"]*/blabench/', err)  # no traceback through blabench
    if not jobs:  # (a Dask worker may still log its own at shutdown, rarely)
        assert "Traceback" not in err
    run.open.touch()
    rerun = subprocess.run(run.cmd, check=True, capture_output=True, text=True)
    assert f"{len(kept)} already done" in rerun.stdout.replace("\n", " ")
    assert len({r[:3] for r in _stored(out / "results.sqlite")}) == total


def _rows_by_run(db) -> list[int]:
    with sqlite3.connect(db) as con:
        return [r for (r,) in con.execute("SELECT run FROM cells ORDER BY run").fetchall()]


def test_a_force_run_stopped_half_way_keeps_the_rows_it_had_not_redone(tmp_path, tiny_run):
    suite, first = tiny_run
    out = copied(first, tmp_path)
    db = out / "results.sqlite"
    old = _rows_by_run(db)
    total = len(old)
    with sqlite3.connect(db) as con, con:  # a cell no longer in the suite (a dropped method)
        con.execute(
            "INSERT INTO cells SELECT suite, instance, kind, 'gone', status, message, repeats,"
            " median_s, spread_s, metrics, finished_at, run, times FROM cells LIMIT 1"
        )
    redone = []

    def stop_after_three(row):
        redone.append(row)
        if len(redone) == 3:
            raise KeyboardInterrupt  # as Ctrl-C

    with pytest.raises(KeyboardInterrupt):
        run_suite(load_suite(suite), out, force=True, on_row=stop_after_three)
    rows = _rows_by_run(db)
    assert len(rows) == total + 1  # none lost: 3 new rows, the others the old ones
    assert rows.count(max(rows)) == 3 and max(rows) > max(old)
    counts = run_suite(load_suite(suite), out, force=True)
    rows = _rows_by_run(db)
    assert counts["ok"] == total and len(rows) == total and len(set(rows)) == 1
    assert rows[0] > max(old)  # every cell redone; the dropped method's row is gone


class _Crash(AssignmentSolver):
    """Dies, as by the OOM killer, on m = 5."""

    name = "test-crash"

    def solve(self):
        if len(self.cost) == 5:
            os.kill(os.getpid(), signal.SIGKILL)
        return np.arange(len(self.cost)), "optimal", {}


# s: what a solver that hangs on purpose sleeps: far beyond its deadline, so a run that
# waited for it, not stopped it, takes at least this long (time.sleep never returns early)
_HANG_S = 300


class _Hang(AssignmentSolver):
    name = "test-hang"

    def solve(self):
        if len(self.cost) == 5:
            time.sleep(_HANG_S)  # as a solver caught in an endless loop
        return np.arange(len(self.cost)), "optimal", {}


def _only_this_deadline(monkeypatch, job_key):
    """Give every set-up and cell but one a deadline far beyond what it needs.

    The job under test keeps the deadline the runner's rule gives it (which it cannot
    meet: it hangs on purpose); the others, real set-ups and cells of tiny instances,
    could not overrun theirs on a busy machine either (10 s by the rule, for a cold
    worker's first cell too).
    """
    from blabench import runner

    rule = runner._deadline
    monkeypatch.setattr(
        runner,
        "_deadline",
        lambda job, suite: (
            rule(job, suite) if getattr(job, "key", None) == job_key else 3 * _HANG_S
        ),
    )


def _not_ok(out) -> list[tuple]:
    with sqlite3.connect(out / "results.sqlite") as con:
        return con.execute(
            "SELECT instance, status, message FROM cells WHERE status != 'ok'"
        ).fetchall()


_DIED = {
    None: "its process died (killed by SIGKILL: a crash, or the out-of-memory killer); "
    "not tried again (--force tries every cell again)",
    2: "the worker died 2 times while running this (a crash, or out of memory); "
    "not tried again (--force tries every cell again)",
}
_STOPPED = {None: "", 2: "; its worker was restarted"}


@pytest.mark.parametrize("jobs", [None, 2], ids=["serial", "dask"])
def test_a_cell_that_kills_its_process_fails_alone(tmp_path, own_registry, jobs):
    import dask
    import dask.distributed  # its defaults into dask.config first: else leaving the

    # config.set below would drop the whole "distributed" section it did not see
    registry.register(_Crash)  # here only: the run gives its child or workers this registry
    suite = load_suite(write_suite(tmp_path, assignment='"linear", "test-crash"'))
    # Dask tries a task on allowed-failures + 1 workers (3 + 1 by default, each death a
    # worker's restart, ~5 s); here 1 + 1, which the message counts all the same
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        counts = run_suite(suite, tmp_path / "out", jobs=jobs)
    assert counts["failed"] == 1 and counts["ok"] == counts["total"] - 1
    ((instance, _, message),) = _not_ok(tmp_path / "out")
    assert instance.startswith("hook-m5") and message == _DIED[jobs]


@pytest.mark.parametrize("jobs", [None, 2], ids=["serial", "dask"])
def test_a_cell_past_its_deadline_is_stopped_and_the_suite_completes(
    tmp_path, own_registry, monkeypatch, jobs
):
    registry.register(_Hang)
    # the hanging cell's deadline: 10 s (the least deadline, for cold imports); the real
    # cells' medians stay far below the timeout of 5 s
    text = TINY.format(assignment='"linear", "test-hang"').replace("timeout = 60", "timeout = 5")
    suite = load_suite(write_suite(tmp_path, text=text))
    (hanging,) = [
        c
        for c in cells_of(suite)
        if c.method == "test-hang" and c.instance.key.startswith("hook-m5")
    ]
    _only_this_deadline(monkeypatch, hanging.key)
    t = time.monotonic()
    counts = run_suite(suite, tmp_path / "out", jobs=jobs)
    assert time.monotonic() - t < _HANG_S, "the hanging cell was waited for, not stopped"
    assert counts["timeout"] == 1 and counts["ok"] == counts["total"] - 1
    ((instance, status, message),) = _not_ok(tmp_path / "out")
    assert instance.startswith("hook-m5") and status == "timeout"
    assert message == (
        "still running after 10 s (the deadline is (warmup + repeats + 1) x "
        f"the suite's timeout, at least 10 s): stopped{_STOPPED[jobs]}"
    )


def test_a_child_that_cannot_set_up_fails_each_cell_and_the_suite_completes(tmp_path, monkeypatch):
    from blabench import runner

    def broken():
        raise LookupError("no registry here")

    monkeypatch.setattr(runner, "_solvers_here", lambda: broken)
    suite = load_suite(write_suite(tmp_path, assignment='"linear"'))
    counts = run_suite(suite, tmp_path / "out")
    rows = _not_ok(tmp_path / "out")
    assert counts["failed"] == counts["total"] == len(rows) == len(cells_of(suite))
    assert all(
        "the child's set-up failed: LookupError('no registry here')" in m for _, _, m in rows
    ), rows


class _PathsDie(PathSolver):
    """Its set-up dies on m = 5, or hangs with ``hang=1``."""

    name = "test-paths-die"
    parameters = {"hang": (0, 1)}

    def prepare(self, instance, graph):
        if instance.m == 5 and self.params["hang"]:
            time.sleep(_HANG_S)
        elif instance.m == 5:
            os.kill(os.getpid(), signal.SIGKILL)
        self.costs = solvers.path_costs(instance, "csgraph-dijkstra", graph)

    def solve(self):
        return self.costs.lengths, self.costs.tree


@pytest.mark.parametrize(
    ("method", "why"),
    [
        ("test-paths-die", "set-up: its process died (killed by SIGKILL"),
        (
            "test-paths-die[hang=1]",
            "set-up: still running after 10 s (the deadline is 2 x the "
            "suite's timeout, for a set-up, at least 10 s): stopped",
        ),
    ],
)
def test_a_serial_set_up_that_dies_or_hangs_fails_its_instance_only(
    tmp_path, own_registry, monkeypatch, method, why
):
    registry.register(_PathsDie)
    text = (
        TINY.format(assignment='"linear"')
        .replace("timeout = 60", "timeout = 5")
        .replace("[solvers]", f'[solvers]\nreference_paths = "{method}"')
    )
    suite = load_suite(write_suite(tmp_path, text=text))
    (hanging,) = [s for s in suite.instances if s.key.startswith("hook-m5")]
    _only_this_deadline(monkeypatch, hanging.key)  # (10 s by the rule, 2 x the timeout)
    counts = run_suite(suite, tmp_path / "out")
    rows = _not_ok(tmp_path / "out")
    assert len(rows) == counts["failed"] == counts["total"] // 2 == counts["total"] - counts["ok"]
    assert all(i.startswith("hook-m5") and m.startswith(why) for i, _, m in rows), rows


@pytest.mark.parametrize("jobs", [None, 2], ids=["serial", "dask"])
def test_a_solver_registered_at_run_time_runs_where_the_cells_run(tmp_path, own_registry, jobs):
    @registry.register
    class Reversed(AssignmentSolver):  # not importable by name: it travels by value
        name = "test-reversed"

        def solve(self):
            return np.arange(len(self.cost))[::-1].copy(), "feasible", {"pid": os.getpid()}

    suite = load_suite(write_suite(tmp_path, assignment='"test-reversed"'))
    counts = run_suite(suite, tmp_path / "out", jobs=jobs)
    assert counts["ok"] == counts["total"], _not_ok(tmp_path / "out")
    with sqlite3.connect(tmp_path / "out" / "results.sqlite") as con:
        metrics = [
            json.loads(m)
            for (m,) in con.execute(
                "SELECT metrics FROM cells WHERE method = 'test-reversed' AND kind = 'assign'"
            )
        ]
    assert len(metrics) == 2
    assert all(
        m["task_of"] == list(range(m["m"]))[::-1] and m["info"]["pid"] != os.getpid()
        for m in metrics
    )


class _Raises(AssignmentSolver):
    name = "test-raises"

    def solve(self):
        raise RuntimeError("boom")


def _clock_on(seconds: float) -> None:
    """Move this process's ``time.perf_counter`` on by ``seconds`` (a synthetic clock).

    What is timed across the call seems to take ``seconds`` longer; intervals before
    and after it are as measured (the clock only gains a constant).
    """
    real = getattr(time.perf_counter, "real", time.perf_counter)
    gained = getattr(time.perf_counter, "gained", 0.0) + seconds

    def perf_counter():
        return real() + gained

    perf_counter.real, perf_counter.gained = real, gained
    time.perf_counter = perf_counter


class _Slow(AssignmentSolver):
    """Takes an hour by the clock of the process it runs in, and no time at all."""

    name = "test-slow"

    def solve(self):
        if os.getpid() == int(os.environ.get("BLABENCH_TEST_PID", "0")):
            raise RuntimeError("test-slow runs only where cells run, not in the test")
        _clock_on(3600)
        return np.arange(len(self.cost)), "optimal", {}


class _PathsRaise(PathSolver):
    name = "test-paths-raise"

    def prepare(self, instance, graph):
        raise RuntimeError("no paths today")


class _Graphless(PathSolver):
    """Like a public peer: builds its own structures, wants no visibility graph."""

    name = "test-graphless"
    uses_visibility_graph = False

    def prepare(self, instance, graph):
        assert graph is None
        self.costs = solvers.path_costs(instance, "csgraph-dijkstra")

    def solve(self):
        return self.costs.lengths, self.costs.tree


@pytest.fixture
def extra_solvers(own_registry):
    registry.register(_Raises)
    registry.register(_Slow)
    registry.register(_PathsRaise)
    registry.register(_Graphless)


def test_a_failed_set_up_fails_only_the_cells_that_need_it(tmp_path, extra_solvers):
    text = TINY.format(assignment='"linear"').replace(
        "[solvers]", '[solvers]\nreference_paths = "test-paths-raise"'
    )
    suite = load_suite(write_suite(tmp_path, text=text))
    assert "no paths today" in prepare(suite.instances[0], tmp_path / "alone", "test-paths-raise")
    counts = run_suite(suite, tmp_path / "out")
    df = pd.read_sql_query(
        "SELECT * FROM cells", sqlite3.connect(tmp_path / "out" / "results.sqlite")
    )
    assert len(df) == counts["total"] == len(cells_of(suite))
    assert set(df["status"]) == {"failed"}  # every cell needs the reference paths here
    assert df["message"].str.contains("no paths today").all()
    assert len(list((tmp_path / "out" / "instances").glob("*.json"))) == 2


def test_cells_reuse_the_visibility_graph_saved_by_prepare(tmp_path, monkeypatch):
    suite = load_suite(write_suite(tmp_path))
    spec = suite.instances[0]
    assert prepare(spec, tmp_path, suite.reference_paths) == ""
    assert (tmp_path / "visgraph" / f"{spec.tag}.npz").is_file()

    def built_again(instance):
        raise AssertionError("the visibility graph was built again")

    monkeypatch.setattr(blabench.visgraph, "visibility_graph", built_again)
    cells = [
        c
        for c in cells_of(suite, tmp_path)
        if c.instance.key == spec.key and c.kind in ("paths", "simulate")
    ]
    assert len(cells) == 4
    for cell in cells:
        row = run_cell(cell)
        assert row["status"] == "ok", row["message"]


def test_a_path_method_without_a_visibility_graph_runs_as_a_cell(tmp_path, extra_solvers):
    text = TINY.format(assignment='"linear"').replace('"csgraph-dijkstra"', '"test-graphless"')
    suite = load_suite(write_suite(tmp_path, text=text))
    run_suite(suite, tmp_path / "out")
    df = pd.read_sql_query(
        "SELECT * FROM cells WHERE method = 'test-graphless'",
        sqlite3.connect(tmp_path / "out" / "results.sqlite"),
    )
    assert len(df) == 2 and set(df["status"]) == {"ok"}, df["message"].tolist()
    metrics = df["metrics"].map(json.loads)
    assert all(m["visibility_s"] == 0 and m["wrong_entries"] == 0 for m in metrics)


def test_failing_and_slow_cells_are_recorded_and_the_suite_completes(
    tmp_path, extra_solvers, monkeypatch
):
    # The suite's timeout stays 60 s, which no real tiny cell approaches on a busy machine;
    # test-slow's median is an hour by construction (a synthetic clock), and its deadline
    # (120 s) is never in play: it returns at once.
    monkeypatch.setenv("BLABENCH_TEST_PID", str(os.getpid()))
    text = TINY.format(assignment='"test-raises", "test-slow", "linear"')
    suite = load_suite(write_suite(tmp_path, text=text))
    counts = run_suite(suite, tmp_path / "out")
    df = pd.read_sql_query(
        "SELECT * FROM cells", sqlite3.connect(tmp_path / "out" / "results.sqlite")
    )
    assert len(df) == counts["total"] == len(cells_of(suite))
    raised = df[df["method"] == "test-raises"]
    assert set(raised["status"]) == {"failed"} and raised["message"].str.contains("boom").all()
    slow = df[df["method"] == "test-slow"]
    assert set(slow["status"]) == {"timeout"}
    assert slow["message"].str.startswith("median 3.6e+03 s exceeds the suite's timeout").all()
    assert counts["failed"] == 2 and counts["timeout"] == 2


def test_an_instance_that_cannot_be_made_fails_only_its_cells(tmp_path):
    text = TINY.format(assignment='"linear"').replace(
        "[solvers]",
        (
            '[[instances]]\ngenerate = { shape = "cross", robots = 80, seed = 3, layout = "side", '
            "band = [0.5, 1.0] }\n[solvers]"
        ),
    )
    suite = load_suite(write_suite(tmp_path, text=text))
    assert (
        main(["run", "--suite", str(tmp_path / "tiny.toml"), "--out", str(tmp_path / "out")]) == 0
    )
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(df) == len(cells_of(suite))
    bad = df["instance"].str.startswith("cross-m80")
    assert (
        set(df[bad]["status"]) == {"failed"}
        and df[bad]["message"].str.contains("no room for m=80 robots").all()
    )
    assert set(df[~bad]["status"]) == {"ok"}
    assert (tmp_path / "out" / "report.html").is_file()


def _comparable(folder):
    df = pd.read_parquet(folder / "results.parquet")
    df["metrics"] = df["metrics"].map(
        lambda s: {k: v for k, v in json.loads(s).items() if not k.endswith(("_s", "_mb"))}
    )  # timings,
    # memory
    return df.sort_values(["instance", "kind", "method"])[
        ["instance", "kind", "method", "status", "metrics"]
    ].reset_index(drop=True)


def test_dask_jobs_give_the_same_results_as_serial(tmp_path, tiny_run):
    suite, a = tiny_run
    a, b = copied(a, tmp_path), tmp_path / "dask"
    assert main(["run", "--suite", str(suite), "--out", str(b), "--no-report", "--jobs", "2"]) == 0
    pd.testing.assert_frame_equal(_comparable(a), _comparable(b))
    for folder, execution in (
        (a, "serially, one cell at a time"),
        (b, "on a local Dask cluster of 2 single-threaded workers"),
    ):
        with Store(folder) as store:
            assert store.environment()["execution"] == execution


def test_more_jobs_than_cpus_are_warned_of(tmp_path, capsys, monkeypatch, tiny_run):
    from blabench import cli

    suite, out = tiny_run
    out = copied(out, tmp_path)
    monkeypatch.setattr(cli, "_cpus", lambda: 2)
    capsys.readouterr()
    # every cell is stored, so these runs start no cluster
    assert (
        main(["run", "--suite", str(suite), "--out", str(out), "--no-report", "--jobs", "2"]) == 0
    )
    assert "warning" not in capsys.readouterr().err
    assert (
        main(["run", "--suite", str(suite), "--out", str(out), "--no-report", "--jobs", "3"]) == 0
    )
    err = capsys.readouterr().err
    assert err.startswith(
        "warning: --jobs 3 exceeds the 2 CPUs here: cells will share cores, "
        "so their times will be longer than on their own\n"
    )


def test_dask_gets_one_task_per_worker_thread_set_ups_first(tmp_path, monkeypatch):
    # Dask queues tasks on its workers ahead of time by its own guess of their durations;
    # the runner sends the next task only when a thread is free, in its own order.
    from dask.distributed import Client, LocalCluster

    from blabench import runner
    from blabench.suite import InstanceSpec

    suite = load_suite(write_suite(tmp_path))
    todo = cells_of(suite, str(tmp_path))
    sent, jobs, rows = [], [], []
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        submit = client.submit

        def counting_submit(fn, job, *args, **kwargs):
            assert sum(not f.done() for f in sent) < 2, "a task sent to no free thread"
            sent.append(submit(fn, job, *args, **kwargs))
            jobs.append(job)
            return sent[-1]

        monkeypatch.setattr(client, "submit", counting_submit)
        runner._dispatch(client, suite, todo, str(tmp_path), rows.append)
    assert sorted(r["method"] for r in rows) == sorted(c.label for c in todo)
    assert all(r["status"] == "ok" for r in rows)
    n = len(suite.instances)
    assert all(isinstance(j, InstanceSpec) for j in jobs[:n]) and len(jobs) == n + len(todo)
    order = sorted(todo, key=runner._schedule_order)
    for spec in suite.instances:  # each instance's cells go in the schedule's order
        assert [j for j in jobs[n:] if j.instance == spec] == [
            c for c in order if c.instance == spec
        ]


def _callback_ms(server) -> dict[str, float]:
    return {name: pc.callback_time for name, pc in server.periodic_callbacks.items()}


def test_local_workers_are_set_up_not_to_disturb_the_cells_they_time(monkeypatch):
    # Dask's default MALLOC_TRIM_THRESHOLD_ makes every large temporary a fresh mapping.
    from dask.distributed import Client

    from blabench.runner import _local_cluster

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # set by an earlier cluster
    names = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "NUMBA_NUM_THREADS")
    with _local_cluster(1) as cluster, Client(cluster) as client:
        (env,) = client.run(lambda: {k: os.environ.get(k) for k in names}).values()
        client.submit(time.sleep, 1.2).result()  # a profiler would sample it (~20 times)
        (profiled,) = client.run(lambda dask_worker: dask_worker.profile_recent["count"]).values()
        (worker,) = client.run(lambda dask_worker: _callback_ms(dask_worker)).values()
        scheduler = client.run_on_scheduler(lambda dask_scheduler: _callback_ms(dask_scheduler))
        (nanny,) = [_callback_ms(n) for n in cluster.workers.values()]
    assert env == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    assert profiled == 0  # Dask's sampling profiler interrupts no timed code
    # nor does its housekeeping wake more than once a second (20 ms ticks by default),
    # but for heartbeats (0.5-1 s, the scheduler's choice) and two cheap checks of the
    # scheduler's that have no setting
    assert {k for k, ms in worker.items() if ms < 1000} <= {"heartbeat"}, worker
    assert min(nanny.values()) >= 1000, nanny
    assert {k for k, ms in scheduler.items() if ms < 1000} <= {
        "idle-timeout",
        "no-workers-timeout",
    }, scheduler
    assert "stealing" not in scheduler  # _dispatch sends a task only to a free thread


@pytest.mark.parametrize(
    ("change", "phrase"),
    [
        (lambda t: t.replace('"two-direction"', '"two-directions"'), "unknown paths method"),
        (lambda t: t.replace("repeats = 1", "repeat = 1"), "unknown key 'repeat'"),
        (lambda t: t.replace("timeout = 60", "timeout = -1"), "timeout must be a finite number"),
        (lambda t: t.replace("paths = [", "pathz = ["), "unknown key solvers.pathz"),
        (lambda t: t + '[[instances]]\nfile = "missing.json"\n', "no such instance file"),
        (lambda t: t.replace("[solvers]", "[solvers"), "not valid TOML"),
        (
            lambda t: t.replace(
                '"linear", "bottleneck-linear"]\nsimulate', '"linear[backend=foo]"]\nsimulate'
            ),
            "must be one of",
        ),
    ],
)
def test_bad_suite_file_exits_2(tmp_path, capsys, change, phrase):
    text = change(TINY.format(assignment='"linear", "bottleneck-linear"'))
    if "missing.json" in text:  # an instance table must come before [solvers]
        head, _, tail = text.partition("[solvers]")
        text = (
            head
            + '[[instances]]\nfile = "missing.json"\n[solvers]'
            + tail.replace('[[instances]]\nfile = "missing.json"\n', "")
        )
    suite = write_suite(tmp_path, text=text)
    with pytest.raises(InvalidSuiteError, match=re.escape(phrase) if "[" in phrase else phrase):
        load_suite(suite)
    out = tmp_path / "out"
    assert main(["run", "--suite", str(suite), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and phrase.split()[0] in err
    assert not out.exists()


@pytest.mark.parametrize("kind", ["not sqlite", "foreign table"])
def test_a_folder_with_an_unusable_store_exits_2_and_keeps_the_file(tmp_path, capsys, kind):
    out = tmp_path / "out"
    out.mkdir()
    store = out / "results.sqlite"
    if kind == "not sqlite":
        store.write_text("a lab notebook, not a database")
    else:
        with sqlite3.connect(store) as con:
            con.execute("CREATE TABLE cells (run, value)")
    before = store.read_bytes()
    for argv in (
        ["run", "--suite", str(write_suite(tmp_path)), "--out", str(out)],
        ["report", str(out)],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {store}: ") and err.count("\n") == 1, err
        assert ("not a results store" if kind == "not sqlite" else "('run', 'value')") in err
    assert store.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME, "results.sqlite"]


def test_an_older_store_is_used_and_its_serial_run_marks_dropped(tmp_path):
    (tmp_path / "out").mkdir()
    with sqlite3.connect(tmp_path / "out" / "results.sqlite") as con:
        con.execute("CREATE TABLE started (suite, instance, kind, method, attempts)")
    with Store(tmp_path / "out") as store:
        assert store.done("tiny") == {}
    with sqlite3.connect(tmp_path / "out" / "results.sqlite") as con:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
    assert {"cells", "runs"} <= tables and "started" not in tables


def test_an_older_store_keeps_its_rows_and_environment_as_run_0(tmp_path):
    (tmp_path / "out").mkdir()
    columns = (
        "suite, instance, kind, method, status, message, repeats, median_s, spread_s, "
        "metrics, finished_at"
    )
    with sqlite3.connect(tmp_path / "out" / "results.sqlite") as con:
        con.execute(f"CREATE TABLE cells ({columns}, PRIMARY KEY (suite, instance, kind, method))")
        con.execute("CREATE TABLE environment (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        con.execute(
            "INSERT INTO cells VALUES ('tiny', 'hook', 'assign', 'linear', 'ok', '', 1, "
            "0.1, 0.0, '{}', '2026-01-01')"
        )
        con.execute("INSERT INTO environment VALUES ('python', '3.11.7')")
    with Store(tmp_path / "out") as store:
        assert store.done("tiny") == {("hook", "assign", "linear"): "ok"}
        assert store.runs() == {0: {"python": "3.11.7"}}
        run = store.begin_run([("python", "3.12")])
        assert run == 1 and store.environment() == {"python": "3.12"}
        assert list(store.frame()["run"]) == [0]


def test_unknown_suite_name(capsys):
    assert main(["run", "--suite", "no-such-suite"]) == 2
    assert "no suite 'no-such-suite'" in capsys.readouterr().err


def test_a_folder_named_like_a_suite_does_not_hide_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "stress").mkdir()  # e.g. the output of "--out stress"
    assert load_suite("stress").name == "stress"


def test_shipped_suites_load():
    for name in ("paper", "scale", "stress", "peers"):
        suite = load_suite(name)
        assert suite.instances and cells_of(suite)
        for spec in suite.instances:  # every instance can be made as specified
            assert spec.load().m > 0
    paper = load_suite("paper")
    assert len(paper.instances) == 9
    assert {s.method for s in paper.simulate} == {"linear", "bottleneck-linear"}
    assert solvers  # the registry is importable beside the suites


def test_existing_dask_scheduler(tmp_path):
    from dask.distributed import LocalCluster

    suite = load_suite(write_suite(tmp_path))
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        counts = run_suite(suite, tmp_path / "out", scheduler=cluster.scheduler_address)
    assert counts["ok"] == counts["total"] == len(cells_of(suite))


def test_a_malformed_scheduler_address_exits_2_before_writing(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "run",
                "--suite",
                str(write_suite(tmp_path)),
                "--out",
                str(out),
                "--scheduler",
                "nonsense",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("error: scheduler address 'nonsense': ") and err.count("\n") == 1
    assert not out.exists()


def test_a_scheduler_that_does_not_answer_exits_2(tmp_path, capsys):
    import socket

    import dask

    with socket.socket() as sock:  # a port nobody listens on once it is closed
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert (
            main(
                [
                    "run",
                    "--suite",
                    str(write_suite(tmp_path)),
                    "--out",
                    str(tmp_path / "out"),
                    "--scheduler",
                    address,
                ]
            )
            == 2
        )
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith(f"error: no Dask scheduler answers at {address}: ")
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()  # found before anything is written


def _report_table(md: str, title: str) -> dict[str, list[str]]:
    """The rows of a Markdown table of the report, by their first cell."""
    block = md.split(f"## {title}\n", 1)[1].strip().split("\n\n")[0]
    cells = [line.strip("|").split(" | ") for line in block.splitlines()[2:]]
    return {c[0].strip(): [x.strip() for x in c[1:]] for c in cells}


def test_report_fits_each_size_with_the_other_held(tmp_path):
    # Known laws: paths search ~ m^2 n^1.5, assignment ~ m^3.  At m = 10 there are three
    # object sizes, which a fit in m must not mix.
    from blabench.report import build_report

    sizes = [(m, 50) for m in (10, 20, 40, 80)] + [(10, n) for n in (100, 200)]
    with Store(tmp_path) as store:
        for m, n in sizes:
            base = {
                "suite": "laws",
                "instance": f"i-m{m}-n{n}",
                "repeats": 3,
                "spread_s": 0.0,
                "status": "ok",
                "message": "",
                "finished_at": "2026-12-15T00:00:00",
            }
            store.write(
                base
                | {
                    "kind": "paths",
                    "method": "p",
                    "median_s": 1.0,
                    "metrics": {
                        "m": m,
                        "n": n,
                        "search_s": 1e-6 * m**2 * n**1.5,
                        "visibility_s": 0.0,
                        "prepare_s": 0.0,
                        "max_abs_error": 0.0,
                        "wrong_entries": 0,
                        "entries": m * m,
                    },
                }
            )
            store.write(
                base
                | {
                    "kind": "assign",
                    "method": "a",
                    "median_s": 1e-7 * m**3,
                    "metrics": {"m": m, "n": n, "max_cost": 1.0, "sum_cost": m, "certified": False},
                }
            )
        for m in (20, 30, 40):  # spans 2x only: too short a series to fit
            store.write(
                base
                | {
                    "kind": "paths",
                    "method": "q",
                    "instance": f"i-m{m}-n50",
                    "median_s": 1.0,
                    "metrics": {
                        "m": m,
                        "n": 50,
                        "search_s": 1e-3 * m,
                        "visibility_s": 0.0,
                        "prepare_s": 0.0,
                        "max_abs_error": 0.0,
                        "wrong_entries": 0,
                        "entries": m * m,
                    },
                }
            )
    md = build_report(tmp_path)[0].read_text()
    fit = "Fitted exponents ({}): time ~ {}^k"
    assert "q" not in _report_table(md, fit.format("paths", "m"))
    assert _report_table(md, fit.format("paths", "m"))["p"] == ["n = 50", "2.00", "4"]
    assert _report_table(md, fit.format("paths", "n"))["p"] == ["m = 10", "1.50", "3"]
    assert _report_table(md, fit.format("assign", "m"))["a"] == ["n = 50", "3.00", "4"]
    assert "(assign): time ~ n^k" not in md  # an assignment never sees the object
    assert {"scaling-paths-m.png", "scaling-paths-n.png", "scaling-assign-m.png"} <= {
        p.name for p in (tmp_path / "figures").iterdir()
    }
