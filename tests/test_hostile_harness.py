"""Hostile input to the harness (suites, runner, store, report, CLI): issue #16's examples."""

import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

import blabench
from blabench.cli import main
from blabench.errors import FolderBusyError
from blabench.instance import save_instance
from blabench.report import build_benchmark_report, build_report
from blabench.runner import cells_of, run_suite
from blabench.store import FolderLock, Store
from blabench.suite import InvalidSuiteError, load_suite
from solvers import registry
from solvers.assignment.base import AssignmentSolver

HEAD = """name = "{name}"
repeats = 1
warmup = 0
timeout = 60
"""
SOLVERS = """[solvers]
paths = ["csgraph-dijkstra"]
assignment = [{assignment}]
simulate = [{simulate}]
"""


def suite_file(
    tmp_path,
    instances,
    name="hostile",
    assignment='"linear"',
    simulate="",
    file="suite.toml",
    extra="",
):
    body = (
        HEAD.format(name=name)
        + extra
        + "".join(f'[[instances]]\nfile = "{f}"\n' for f in instances)
    )
    path = tmp_path / file
    path.write_text(body + SOLVERS.format(assignment=assignment, simulate=simulate))
    return path


def instance_file(path, robots=4, seed=1, shape="hook"):
    path.parent.mkdir(parents=True, exist_ok=True)
    save_instance(blabench.generate(shape, robots=robots, seed=seed), path)
    return path


def rows(out):
    with sqlite3.connect(out / "results.sqlite") as con:
        return pd.read_sql_query("SELECT * FROM cells", con)


def one_error_line(capsys, *phrases):
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for p in phrases:
        assert p in err, err
    return err


# ----------------------------------------------------------------------------- instance keys


def test_two_files_of_one_name_are_two_instances(tmp_path, capsys):
    instance_file(tmp_path / "a" / "inst.json", robots=4)
    instance_file(tmp_path / "b" / "inst.json", robots=6, shape="comb")
    suite = suite_file(tmp_path, ["a/inst.json", "b/inst.json"])
    out = tmp_path / "out"
    assert main(["run", "--suite", str(suite), "--out", str(out), "--no-report"]) == 0
    err = capsys.readouterr().err
    assert "4/4" in err and "remaining 0" in err  # the bar counts two instances' cells
    df = rows(out)
    assert len(df) == 4 and set(df["status"]) == {"ok"}
    by_instance = {k: {json.loads(m)["m"] for m in g["metrics"]} for k, g in df.groupby("instance")}
    assert sorted(by_instance.values(), key=min) == [{4}, {6}]
    build_report(out)  # the names clash: the report shows the tags
    html = (out / "report.html").read_text()
    assert all(key in html for key in by_instance)


def test_suites_sharing_an_output_folder_keep_their_instances_apart(tmp_path):
    instance_file(tmp_path / "one" / "inst.json", robots=4)
    instance_file(tmp_path / "two" / "inst.json", robots=5, seed=2)
    out = tmp_path / "out"
    for k, sub in enumerate(("one", "two")):
        suite = load_suite(suite_file(tmp_path / sub, ["inst.json"], name=f"s{k}"))
        run_suite(suite, out)
    df = rows(out)
    m = {s: {json.loads(x)["m"] for x in g["metrics"]} for s, g in df.groupby("suite")}
    assert m == {"s0": {4}, "s1": {5}}


def test_an_edited_instance_file_is_a_new_instance_and_its_old_rows_go(tmp_path):
    path = instance_file(tmp_path / "inst.json", robots=4)
    suite_path = suite_file(tmp_path, ["inst.json"])
    out = tmp_path / "out"
    run_suite(load_suite(suite_path), out)
    old = set(rows(out)["instance"])
    instance_file(path, robots=6)  # edited in place
    for force in (False, True):
        run_suite(load_suite(suite_path), out, force=force)
        df = rows(out)
        assert set(df["instance"]) != old and len(df) == 2
        assert {json.loads(x)["m"] for x in df["metrics"]} == {6}
        saved = blabench.load_instance(out / "instances" / f"{df['instance'][0][-16:]}.json")
        assert saved.m == 6


def test_an_instance_edited_during_the_run_fails_its_cells_not_mixes_them(tmp_path):
    path = instance_file(tmp_path / "inst.json", robots=4)
    suite = load_suite(suite_file(tmp_path, ["inst.json"]))
    instance_file(path, robots=5)  # after the suite was loaded, before the set-up
    counts = run_suite(suite, tmp_path / "out")
    df = rows(tmp_path / "out")
    assert counts["failed"] == 2 and df["message"].str.contains("changed after the suite").all()


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """A run whose caches the next test damages ("out"), and another instance's ("other").

    Made once: each damage works on a copy.
    """
    base = tmp_path_factory.mktemp("two-runs")
    instance_file(base / "inst.json", robots=4)
    suite = load_suite(
        suite_file(
            base,
            ["inst.json"],
            simulate='"linear", "bottleneck-linear"',
            assignment='"linear", "bottleneck-linear"',
        )
    )
    assert run_suite(suite, base / "out")["ok"] == 5
    instance_file(base / "o" / "inst.json", robots=4, seed=3, shape="comb")
    run_suite(load_suite(suite_file(base / "o", ["inst.json"])), base / "other")
    return base


@pytest.mark.parametrize("damage", ["truncate", "garbage", "other instance"])
def test_damaged_or_foreign_caches_are_made_again(tmp_path, damage, two_runs):
    shutil.copytree(two_runs, tmp_path, dirs_exist_ok=True)
    suite = load_suite(tmp_path / "suite.toml")
    out, other = tmp_path / "out", tmp_path / "other"
    cached = [p for sub in ("instances", "visgraph", "pcm") for p in (out / sub).iterdir()]
    assert len(cached) == 3
    for p in cached:
        if damage == "truncate":
            p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
        elif damage == "garbage":
            p.write_bytes(b"\x00not what it was\xff" * 5)
        else:  # the same kind of file, of another instance
            p.write_bytes(next((other / p.parent.name).iterdir()).read_bytes())
    counts = run_suite(suite, out, force=True)
    assert counts["ok"] == counts["total"] == 5, rows(out)["message"].tolist()
    first = rows(out)
    err = [
        json.loads(m)["max_abs_error"]
        for m, k in zip(first["metrics"], first["kind"], strict=True)
        if k == "paths"
    ]
    assert err == [0.0]
    traj = next((out / "trajectories").iterdir())
    traj.write_bytes(b"PK\x03\x04 broken")
    md, html = build_report(out)  # one bad trajectory loses its figure, not the report
    assert "cannot be read" in html.read_text()


# ----------------------------------------------------------------------------- escaping

HOSTILE = "<script>alert(1)</script><img src=x onerror=alert(2)>|`x`[l](javascript:y)"


class _Shouts(AssignmentSolver):
    name = "test-shouts"

    def solve(self):
        raise RuntimeError(HOSTILE)


def _no_raw_html(text):
    assert "<script>" not in text and "<img src=x" not in text, text[:2000]


def test_every_field_that_reaches_a_report_is_escaped(tmp_path, own_registry):
    registry.register(_Shouts)
    stem = "<b onclick=x>bold&amp;"  # a file name a user may give
    instance_file(tmp_path / f"{stem}.json", robots=4)
    suite = load_suite(
        suite_file(
            tmp_path,
            [f"{stem}.json"],
            assignment='"test-shouts"',
            extra=f'description = "{HOSTILE}"\n',
        )
    )
    run_suite(suite, tmp_path / "out")
    md, html = build_report(tmp_path / "out")
    for text in (md.read_text(), html.read_text()):
        _no_raw_html(text)
        assert "<b onclick" not in text
    assert "&lt;script&gt;" in html.read_text() and "&lt;b onclick=x&gt;bold" in html.read_text()
    table_rows = [line for line in md.read_text().splitlines() if "RuntimeError" in line]
    assert table_rows and all(line.count(" | ") == 4 for line in table_rows)  # no cell broke


def test_benchmark_names_are_escaped(tmp_path):
    run = {
        "datetime": "2026-01-01T00:00:00",
        "benchmarks": [
            {"fullname": f"tests/x.py::test[{HOSTILE}]", "group": HOSTILE, "stats": {"median": 0.1}}
        ],
    }
    (tmp_path / "0001_x.json").write_text(json.dumps(run))
    md, html = build_benchmark_report(tmp_path)
    for text in (md.read_text(), html.read_text()):
        _no_raw_html(text)


# ----------------------------------------------------------------------------- paths and files


@pytest.mark.parametrize("name", ["../../x", "/tmp/abs", "a/b", "..", "", "x\ny", 5])
def test_a_suite_name_is_a_name_not_a_path(tmp_path, capsys, name):
    instance_file(tmp_path / "inst.json")
    path = suite_file(tmp_path, ["inst.json"], name="placeholder")
    path.write_text(path.read_text().replace('"placeholder"', json.dumps(name)))
    with pytest.raises(InvalidSuiteError, match="name must be a plain name"):
        load_suite(path)
    assert main(["run", "--suite", str(path)]) == 2
    one_error_line(capsys, "plain name")


def test_outputs_are_never_written_over_what_is_not_a_regular_file(tmp_path, capsys):
    inst = instance_file(tmp_path / "inst.json")
    fifo = tmp_path / "fifo.png"
    os.mkfifo(fifo)
    link = tmp_path / "link.png"
    link.symlink_to(tmp_path / "target.png")
    (tmp_path / "dir.png").mkdir()
    for target in (fifo, link, tmp_path / "dir.png"):
        assert main(["show", str(inst), "-o", str(target)]) == 2
        one_error_line(capsys, "refusing to replace it")
    assert fifo.is_fifo() and link.is_symlink() and not (tmp_path / "target.png").exists()
    png = tmp_path / "x.png"
    png.write_bytes(b"not an instance")
    assert main(["show", str(png), "-o", str(png)]) == 2
    one_error_line(capsys, "is the input file")
    assert (
        main(
            [
                "simulate",
                str(inst),
                "--plot",
                str(tmp_path / "a.png"),
                "--gif",
                str(tmp_path / "a.png"),
            ]
        )
        == 2
    )
    one_error_line(capsys)
    assert main(["generate", "--shape", "hook", "--robots", "3", "-o", str(fifo)]) == 2
    one_error_line(capsys, "is a FIFO, not a regular file")


@pytest.mark.parametrize("name", ["figures", "trajectories", "pcm", "report.md", "results.csv"])
def test_nothing_is_written_through_a_link_out_of_the_results_folder(tmp_path, capsys, name):
    instance_file(tmp_path / "inst.json")
    suite = suite_file(tmp_path, ["inst.json"])
    out = tmp_path / "out"
    assert main(["run", "--suite", str(suite), "--out", str(out), "--no-report"]) == 0
    capsys.readouterr()
    outside = tmp_path / "outside"
    outside.mkdir()
    if (out / name).is_dir():
        shutil.rmtree(out / name)
    (out / name).unlink(missing_ok=True)
    (out / name).symlink_to(outside if "." not in name else outside / name)
    argv = (
        ["report", str(out)]
        if name == "figures"
        else ["run", "--suite", str(suite), "--out", str(out), "--force"]
    )
    assert main(argv) == 2  # before any work: one line, no progress bar
    one_error_line(capsys, "a link or not a folder" if "." not in name else "symbolic link")
    assert not list(outside.iterdir())


def test_simulate_max_steps_must_be_positive(tmp_path, capsys):
    inst = instance_file(tmp_path / "inst.json")
    assert main(["simulate", str(inst), "--max-steps", "-5"]) == 2
    one_error_line(capsys, "--max-steps")


# ----------------------------------------------------------------------------- one run a folder


def test_a_second_run_on_a_folder_exits_2_naming_the_first(tmp_path, capsys):
    instance_file(tmp_path / "inst.json")
    suite = suite_file(tmp_path, ["inst.json"])
    out = tmp_path / "out"
    # the holder keeps the folder until it is killed (a timed hold would race a busy machine)
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from blabench.store import FolderLock\n"
            f"with FolderLock({str(out)!r}):\n    print('held', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "held\n"
        assert main(["run", "--suite", str(suite), "--out", str(out)]) == 2
        one_error_line(capsys, "in use by another run", f"pid {holder.pid}")
        with pytest.raises(FolderBusyError):
            run_suite(load_suite(suite), out)
        assert not (out / "results.sqlite").exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(["run", "--suite", str(suite), "--out", str(out), "--no-report"]) == 0
    with FolderLock(out), FolderLock(out):  # re-entrant in one process
        pass


def test_exports_and_reports_leave_no_temporary_files_and_honour_the_umask(tmp_path):
    instance_file(tmp_path / "inst.json")
    out = tmp_path / "out"
    old = os.umask(0o022)
    try:
        run_suite(load_suite(suite_file(tmp_path, ["inst.json"])), out)
        with Store(out) as store:
            store.export()
        build_report(out)
    finally:
        os.umask(old)
    assert not [p for p in out.iterdir() if ".tmp" in p.name or p.name.startswith(".results")]
    assert (out / "results.csv").stat().st_mode & 0o777 == 0o644


# ----------------------------------------------------------------------------- serial = Dask


@pytest.mark.parametrize("jobs", [None, 1], ids=["serial", "dask"])
def test_a_failed_set_up_fails_its_cells_alike_serial_and_on_dask(tmp_path, jobs):
    text = (
        HEAD.format(name="crowded") + '[[instances]]\ngenerate = { shape = "cross", '
        'robots = 80, seed = 3, layout = "side", band = [0.5, 1.0] }\n'
        '[[instances]]\ngenerate = { shape = "hook", robots = 4, seed = 1 }\n'
        + SOLVERS.format(assignment='"linear"', simulate='"linear"')
    )
    (tmp_path / "s.toml").write_text(text)
    suite = load_suite(tmp_path / "s.toml")
    counts = run_suite(suite, tmp_path / "out", jobs=jobs)
    df = rows(tmp_path / "out")
    bad = df[df["instance"].str.startswith("cross")]
    assert counts["failed"] == len(bad) == 3 and counts["ok"] == 3
    assert bad["message"].str.startswith("set-up: InfeasibleError: ").all()
    assert bad["message"].str.contains("no room for m=80 robots").all()


def test_each_run_records_its_environment_and_rows_keep_theirs(tmp_path):
    instance_file(tmp_path / "inst.json")
    path = suite_file(tmp_path, ["inst.json"])
    out = tmp_path / "out"
    run_suite(load_suite(path), out)
    path.write_text(path.read_text().replace('"linear"', '"linear", "bottleneck"'))
    run_suite(load_suite(path), out, jobs=1)
    with Store(out) as store:
        runs = store.runs()
        df = store.frame()
    assert [r["execution"] for r in runs.values()] == [
        "serially, one cell at a time",
        "on a local Dask cluster of 1 single-threaded worker",
    ]
    first, second = runs
    assert dict(zip(df["method"], df["run"], strict=True)) == {
        "csgraph-dijkstra": first,
        "linear": first,
        "bottleneck": second,
    }
    build_report(out)
    assert (
        "cells ran on a local Dask cluster of 1 single-threaded worker or serially, one "
        "cell at a time"
    ) in (out / "report.md").read_text()


class _FailsOnce(AssignmentSolver):
    name = "test-fails-once"

    def solve(self):  # (in the run's child process, which has this process's environment)
        if not os.path.exists(os.environ["BLABENCH_TEST_FLAG"]):
            raise RuntimeError("not yet")
        return np.arange(len(self.cost)), "optimal", {}


def test_retry_failed_runs_only_the_failed_cells(tmp_path, own_registry, monkeypatch):
    flag = tmp_path / "flag"
    monkeypatch.setenv("BLABENCH_TEST_FLAG", str(flag))
    registry.register(_FailsOnce)
    instance_file(tmp_path / "inst.json")
    suite = load_suite(
        suite_file(tmp_path, ["inst.json"], assignment='"linear", "test-fails-once"')
    )
    out = tmp_path / "out"
    assert run_suite(suite, out)["failed"] == 1
    before = rows(out).set_index("method")
    flag.touch()
    assert run_suite(suite, out)["skipped"] == 3  # a resume does not retry
    counts = run_suite(suite, out, retry_failed=True)
    assert counts["skipped"] == 2 and counts["ok"] == 1
    after = rows(out).set_index("method")
    assert set(after["status"]) == {"ok"}
    assert (
        after.loc[["linear", "csgraph-dijkstra"], "run"]
        == before.loc[["linear", "csgraph-dijkstra"], "run"]
    ).all()


@pytest.mark.parametrize("jobs", [None, 1], ids=["serial", "dask"])
def test_a_script_without_a_main_guard_gets_an_error_that_says_so(tmp_path, jobs):
    instance_file(tmp_path / "inst.json")
    suite = suite_file(tmp_path, ["inst.json"])
    script = tmp_path / "unguarded.py"
    script.write_text(
        textwrap.dedent(f"""
        from blabench.runner import run_suite
        from blabench.suite import load_suite
        run_suite(load_suite({str(suite)!r}), {str(tmp_path / "out")!r}, jobs={jobs})
        print("finished")
    """)
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert done.returncode != 0 and "finished" not in done.stdout
    assert 'if __name__ == "__main__":' in done.stderr.splitlines()[-1], done.stderr[-2000:]
    assert not len(rows(tmp_path / "out"))  # nothing stored as a failed cell


# ----------------------------------------------------------------------------- odd but valid


def test_robots_already_on_their_task_points_are_reported(tmp_path):
    inst = blabench.generate("hook", robots=4, seed=1)
    standing = blabench.Instance(inst.object, inst.tasks, inst.tasks, inst.params)
    save_instance(standing, tmp_path / "there.json")
    suite = load_suite(
        suite_file(
            tmp_path,
            ["there.json"],
            assignment='"linear", "bottleneck-linear"',
            simulate='"linear", "bottleneck-linear"',
        )
    )
    counts = run_suite(suite, tmp_path / "out")
    assert counts["ok"] == counts["total"], rows(tmp_path / "out")["message"].tolist()
    md, _ = build_report(tmp_path / "out")
    assert "| +0.0 % |" in md.read_text()


# ----------------------------------------------------------------------------- suite fields


@pytest.mark.parametrize(
    ("change", "phrase"),
    [
        (lambda t: t.replace('file = "inst.json"', "file = 5"), "instances[0].file must be"),
        (
            lambda t: t.replace('name = "hostile"', 'name = "hostile"\nsolvers = 5').split(
                "[solvers]"
            )[0],
            "solvers must be a table",
        ),
        (lambda t: t.replace("repeats = 1", "repeats = true"), "repeats must be an integer"),
        (
            lambda t: t.replace(
                'assignment = ["linear"]', 'assignment = [{ method = "linear", repeats = 0 }]'
            ),
            "solvers.assignment[0].repeats must be an integer from 1",
        ),
        (
            lambda t: t.replace(
                'assignment = ["linear"]', 'assignment = [{ method = "linear", warmup = -1 }]'
            ),
            "solvers.assignment[0].warmup must be an integer from 0",
        ),
        (lambda t: t.replace("timeout = 60", "timeout = inf"), "timeout must be a finite"),
        (lambda t: t.replace("timeout = 60", "timeout = nan"), "timeout must be a finite"),
        (lambda t: t.replace('name = "hostile"', "description = 5"), "description must be"),
        (
            lambda t: t.replace(
                'file = "inst.json"',
                'generate = { shape = "random", robots = 5, vertices = "abc" }',
            ),
            "instances[0]",
        ),
        (
            lambda t: t.replace('paths = ["csgraph-dijkstra"]', 'paths = "csgraph-dijkstra"'),
            "solvers.paths must be a list",
        ),
        (
            lambda t: t.replace("[solvers]", "[solvers]\nreference_paths = 5"),
            "reference_paths must be a method string",
        ),
    ],
)
def test_suite_fields_of_the_wrong_type_exit_2(tmp_path, capsys, change, phrase):
    instance_file(tmp_path / "inst.json")
    path = suite_file(tmp_path, ["inst.json"])
    path.write_text(change(path.read_text()))
    with pytest.raises(InvalidSuiteError, match=re.escape(phrase)):
        load_suite(path)
    assert main(["run", "--suite", str(path), "--out", str(tmp_path / "out")]) == 2
    one_error_line(capsys, phrase.split()[0])


def test_a_suite_that_is_not_utf8_exits_2(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    assert main(["run", "--suite", str(path)]) == 2
    one_error_line(capsys, "not UTF-8")


def test_cells_of_a_suite_count_each_instance_once(tmp_path):
    instance_file(tmp_path / "inst.json")
    path = suite_file(tmp_path, ["inst.json", "inst.json"])  # the same file twice
    suite = load_suite(path)
    assert len(suite.instances) == 1
    assert len(cells_of(suite)) == len({c.key for c in cells_of(suite)}) == 2


def test_a_csv_value_beyond_the_float_range_is_not_read_as_forbidden(tmp_path, capsys):
    path = tmp_path / "c.csv"
    path.write_text("1,1e400\n2, inf\n")
    assert main(["assign", str(path)]) == 2
    one_error_line(capsys, "cost[0][1]", "'1e400' is beyond the float range")
    path.write_text("1,2\n2, +INF\n")
    assert main(["assign", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["task_of"] == [1, 0]  # the one finite choice


def test_submodules_load_on_first_use_as_attributes():
    code = "import blabench; print(blabench.generator.DECIMALS, blabench.store.STORE_NAME)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["9", "results.sqlite"]


def test_generate_options_that_are_arguments_say_which_flag(capsys):
    assert main(["generate", "--shape", "hook", "--robots", "3", "--option", "robots=5"]) == 2
    one_error_line(capsys, "give it as --robots")


# ----------------------------------------------------------------------------- an outside pass


def test_a_store_that_is_a_link_or_a_folder_is_refused(tmp_path, capsys):
    instance_file(tmp_path / "inst.json")
    suite = suite_file(tmp_path, ["inst.json"])
    other = tmp_path / "other"
    assert main(["run", "--suite", str(suite), "--out", str(other), "--no-report"]) == 0
    before = (other / "results.sqlite").read_bytes()
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "results.sqlite").symlink_to(other / "results.sqlite")
    folder = tmp_path / "folder"
    (folder / "results.sqlite").mkdir(parents=True)
    capsys.readouterr()
    for out in (linked, folder):
        for argv in (
            ["run", "--suite", str(suite), "--out", str(out), "--force"],
            ["report", str(out)],
        ):
            assert main(argv) == 2
            one_error_line(capsys, "a link or not a regular file")
    assert (other / "results.sqlite").read_bytes() == before


def test_two_files_of_one_name_resume_as_done(tmp_path):
    instance_file(tmp_path / "x" / "inst.json", robots=4)
    instance_file(tmp_path / "y" / "inst.json", robots=5, shape="comb")
    suite = load_suite(suite_file(tmp_path, ["x/inst.json", "y/inst.json"]))
    run_suite(suite, tmp_path / "out")
    again = run_suite(suite, tmp_path / "out")
    assert again["skipped"] == again["total"] == 4


def test_equivalent_method_strings_are_one_method(tmp_path):
    instance_file(tmp_path / "inst.json")
    path = suite_file(
        tmp_path,
        ["inst.json"],
        assignment='"linear", "linear", "linear[backend=scipy]", "linear[ backend = lap ]"',
    )
    path.write_text(
        path.read_text().replace(
            'paths = ["csgraph-dijkstra"]',
            'paths = ["two-direction", "two-direction[variant=exact]", "two-direction"]',
        )
    )
    suite = load_suite(path)
    assert [m.method for m in suite.assignment] == ["linear", "linear[backend=lap]"]
    assert [m.method for m in suite.paths] == ["two-direction"]
    counts = run_suite(suite, tmp_path / "out")
    assert counts["total"] == counts["ok"] == len(rows(tmp_path / "out")) == 3


@pytest.mark.parametrize("value", ["1000000000000", "10001"])
def test_absurd_repeats_are_refused_when_the_suite_loads(tmp_path, capsys, value):
    instance_file(tmp_path / "inst.json")
    path = suite_file(tmp_path, ["inst.json"])
    path.write_text(path.read_text().replace("repeats = 1", f"repeats = {value}"))
    assert main(["run", "--suite", str(path), "--out", str(tmp_path / "out")]) == 2
    one_error_line(capsys, "repeats must be an integer from 1 to 10000")
    path.write_text(
        path.read_text()
        .replace(f"repeats = {value}", "repeats = 1")
        .replace("timeout = 60", "timeout = 1e300")
    )
    assert main(["run", "--suite", str(path), "--out", str(tmp_path / "out")]) == 2
    one_error_line(capsys, "timeout must be")


def test_an_empty_out_is_not_the_current_folder(tmp_path, capsys, monkeypatch):
    instance_file(tmp_path / "inst.json")
    suite = suite_file(tmp_path, ["inst.json"])
    monkeypatch.chdir(tmp_path)
    for out in ("", "  "):
        assert main(["run", "--suite", str(suite), "--out", out]) == 2
        one_error_line(capsys, "--out must name a folder")
    assert not (tmp_path / "results.sqlite").exists()


def test_matrix_files_that_are_not_matrices_exit_2(tmp_path, capsys):
    (tmp_path / "empty.npy").write_bytes(b"")
    assert main(["assign", str(tmp_path / "empty.npy")]) == 2  # not 130, "aborted"
    one_error_line(capsys, "cannot read the matrix")
    (tmp_path / "d.npy").mkdir()
    assert main(["assign", str(tmp_path / "d.npy")]) == 2
    one_error_line(capsys, "not a regular file")
    (tmp_path / "u.csv").write_text("1_000,2\n3,4\n")
    assert main(["assign", str(tmp_path / "u.csv")]) == 2
    one_error_line(capsys, "'1_000' is not a number")


def test_json_output_is_standard_json(tmp_path, capsys):
    np.save(tmp_path / "big.npy", np.array([[1e308, 1e308], [1e308, 1.7e308]]))
    assert main(["assign", str(tmp_path / "big.npy"), "--json"]) == 0
    got = json.loads(capsys.readouterr().out, parse_constant=pytest.fail)
    assert got["sum_cost"] is None and got["max_cost"] == 1e308


def test_an_instance_file_with_a_key_given_twice_is_refused(tmp_path, capsys):
    inst = instance_file(tmp_path / "inst.json")
    text = inst.read_text().replace('"name":', '"name": "a", "name":', 1)
    inst.write_text(text)
    assert main(["validate", str(inst)]) == 2
    one_error_line(capsys, "key 'name' is given twice")


def test_markdown_emphasis_in_names_is_plain(tmp_path):
    instance_file(tmp_path / "a*b*_c_.json")
    run_suite(load_suite(suite_file(tmp_path, ["a*b*_c_.json"])), tmp_path / "out")
    md, _ = build_report(tmp_path / "out")
    assert r"a\*b\*\_c\_" in md.read_text()


def test_a_lost_trajectory_is_made_again_and_a_linked_one_fails_its_cell(tmp_path):
    instance_file(tmp_path / "inst.json")
    suite = load_suite(
        suite_file(
            tmp_path,
            ["inst.json"],
            simulate='"linear", "bottleneck-linear"',
            assignment='"linear", "bottleneck-linear"',
        )
    )
    out = tmp_path / "out"
    run_suite(suite, out)
    gl, bt = sorted((out / "trajectories").iterdir())
    gl.write_bytes(gl.read_bytes()[:40])
    md, _ = build_report(out)
    assert "Scenario" not in md.read_text() and "cannot be read" in md.read_text()
    again = run_suite(suite, out)
    assert again["ok"] == 1 and again["skipped"] == again["total"] - 1
    md, _ = build_report(out)
    assert "Scenario" in md.read_text()
    bt.unlink()
    bt.symlink_to(tmp_path / "elsewhere.npz")
    counts = run_suite(suite, out, force=True)
    assert counts["failed"] == 1 and counts["ok"] == counts["total"] - 1
    failed = rows(out).query("status == 'failed'")
    assert failed["message"].str.contains("trajectory cannot be saved").all()
    assert not (tmp_path / "elsewhere.npz").exists()


def test_peers_are_not_listed_exact_and_fail_with_a_message(capsys, shared_data):
    assert main(["solvers", "--json"]) == 0
    listed = {r["name"]: r["exact"] for r in json.loads(capsys.readouterr().out)}
    assert listed["pyvisgraph"] is listed["extremitypathfinder"] is False
    assert listed["two-direction"] is True
    code = main(["solve", str(shared_data / "hostile" / "notch_1e6.json"), "--paths", "pyvisgraph"])
    if code == 2:  # pyvisgraph rounds the points it is given, then cannot find them
        one_error_line(capsys, "pyvisgraph failed on robot")
    else:
        assert code == 0


def test_rounding_at_1e14_is_no_safety_violation(shared_data):
    import solvers
    from blabench.validate import motion_problems

    inst = blabench.load_instance(shared_data / "hostile" / "fork_1e14.json")
    pc = solvers.path_costs(inst, "csgraph-dijkstra")
    for method in ("linear", "bottleneck-linear"):
        sim = blabench.simulate(inst, solvers.assign(pc.lengths, method), pc)
        assert sim.status == "formed" and motion_problems(inst, sim) == []


def test_a_foreign_or_fifo_trajectory_neither_breaks_the_report_nor_hangs(tmp_path, capsys):
    for sub, robots in (("a", 4), ("b", 6)):
        instance_file(tmp_path / sub / "inst.json", robots=robots)
    paths = {
        sub: suite_file(tmp_path / sub, ["inst.json"], simulate='"linear", "bottleneck-linear"')
        for sub in ("a", "b")
    }
    for sub in ("a", "b"):
        assert (
            main(
                [
                    "run",
                    "--suite",
                    str(paths[sub]),
                    "--out",
                    str(tmp_path / sub / "out"),
                    "--no-report",
                ]
            )
            == 0
        )
    mine = sorted((tmp_path / "a" / "out" / "trajectories").iterdir())
    theirs = sorted((tmp_path / "b" / "out" / "trajectories").iterdir())
    mine[0].write_bytes(theirs[0].read_bytes())  # another instance's, m = 6
    out = str(tmp_path / "a" / "out")
    assert main(["report", out]) == 0
    capsys.readouterr()
    assert main(["run", "--suite", str(paths["a"]), "--out", out, "--no-report"]) == 0
    err = capsys.readouterr().err
    assert "4/4" in err and "remaining 0" in err  # the bar counts the cell run again once
    mine[1].unlink()
    os.mkfifo(mine[1])
    assert main(["report", out]) == 0  # would block reading the FIFO
    assert main(["run", "--suite", str(paths["a"]), "--out", out, "--no-report"]) == 0
    failed = rows(tmp_path / "a" / "out").query("status == 'failed'")
    assert len(failed) == 1 and "trajectory cannot be saved" in failed["message"].iloc[0]


# ----------------------------------------------------------------------------- a second pass


def test_integers_without_an_exact_float_are_refused(tmp_path, capsys):
    np.save(tmp_path / "i.npy", np.array([[2**62, 2**62 + 1], [2**62 + 1, 2**62]]))
    assert main(["assign", str(tmp_path / "i.npy"), "--json"]) == 2
    one_error_line(capsys, "has no exact float")
    np.save(tmp_path / "j.npy", np.array([[2**53, 1], [1, 2**53]]))
    assert main(["assign", str(tmp_path / "j.npy"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["task_of"] == [1, 0]


def test_the_store_and_the_lock_honour_the_umask_and_a_fifo_lock_is_named(tmp_path, capsys):
    instance_file(tmp_path / "inst.json")
    suite = suite_file(tmp_path, ["inst.json"])
    old = os.umask(0o002)
    try:
        assert (
            main(["run", "--suite", str(suite), "--out", str(tmp_path / "o"), "--no-report"]) == 0
        )
    finally:
        os.umask(old)
    for name in ("results.sqlite", ".blabench-run.lock"):
        assert (tmp_path / "o" / name).stat().st_mode & 0o777 == 0o664, name
    (tmp_path / "f").mkdir()
    os.mkfifo(tmp_path / "f" / ".blabench-run.lock")
    capsys.readouterr()
    assert main(["run", "--suite", str(suite), "--out", str(tmp_path / "f")]) == 2
    one_error_line(capsys, ".blabench-run.lock: a link or not a regular file")


@pytest.mark.parametrize("jobs", [0, -1, True, 2.5, "2"])
def test_run_suite_refuses_a_job_count_that_is_not_one(tmp_path, jobs):
    from blabench.errors import RunnerError

    instance_file(tmp_path / "inst.json")
    with pytest.raises(RunnerError, match="jobs must be a whole number"):
        run_suite(load_suite(suite_file(tmp_path, ["inst.json"])), tmp_path / "o", jobs=jobs)
    assert not (tmp_path / "o").exists()


def test_suite_errors_name_the_key_at_fault(tmp_path):
    instance_file(tmp_path / "inst.json")
    path = suite_file(tmp_path, ["inst.json"])
    text = path.read_text()
    path.write_text(text.replace('file = "inst.json"', 'file = "inst.json"\nbar = 2'))
    with pytest.raises(InvalidSuiteError, match=r"instances\[0\]: unknown key 'bar'"):
        load_suite(path)
    path.write_text(text.replace("[solvers]", '[solvers]\nreference_paths = "foo"'))
    with pytest.raises(InvalidSuiteError, match=r"solvers.reference_paths\[0\]: .*'foo'"):
        load_suite(path)


def test_a_malformed_benchmark_file_is_passed_over(tmp_path):
    good = {
        "datetime": "2026-01-01T00:00:00",
        "benchmarks": [{"fullname": "t.py::a", "group": "g", "stats": {"median": 0.1}}],
    }
    (tmp_path / "0001_good.json").write_text(json.dumps(good))
    (tmp_path / "0002_bad.json").write_text('{"benchmarks": [{"name": 5}], "datetime": 7}')
    md, _ = build_benchmark_report(tmp_path)
    assert "1 saved runs: 0001\\_good." in md.read_text()  # (escaped for Markdown)


def test_control_characters_in_names_are_not_sent_to_the_terminal(tmp_path, capsys):
    inst = blabench.generate("hook", robots=3, seed=1)
    named = blabench.Instance(
        inst.object, inst.robots, inst.tasks, inst.params, name="\x1b[2J\x1b]0;PWNED\x07[red]x"
    )
    save_instance(named, tmp_path / "n.json")
    assert main(["validate", str(tmp_path / "n.json")]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out and "\\x1b[2J" in out and "[red]x" in out
