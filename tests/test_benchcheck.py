"""bench-check against its baseline, an injected slow-down, and the benchmark history report."""

import json
import time

import pytest

from blabench import benchcheck
from blabench.cli import main
from blabench.report import build_benchmark_report


@pytest.fixture(scope="module")
def measured():
    return benchcheck.measure(repeats=5)


def test_measures_every_pair_of_the_committed_baseline(measured):
    # Whether this machine is as fast as the baseline's is not for pytest to say: with
    # other work on both cores the ratios drift past it (#17).  `blabench bench-check`
    # says it; here, every pair is measured and a ratio is judged against its baseline.
    base = benchcheck.load_baseline()
    assert set(base) == set(measured) == {p.name for p in benchcheck.PAIRS}
    for m in measured.values():
        assert m["ratio"] == pytest.approx(m["slow_s"] / m["fast_s"]) and m["fast_s"] > 0
    same = {name: m["ratio"] for name, m in measured.items()}
    assert benchcheck.check(measured, same) == []
    halved = {name: r / 2.01 for name, r in same.items()}
    assert len(benchcheck.check(measured, halved)) == len(same)


def test_fails_on_an_injected_slow_down(monkeypatch):
    import solvers.paths.two_direction as td

    real = td.TwoDirection.solve

    def slow(self):
        time.sleep(0.05)  # far beyond what the baseline ratio allows
        return real(self)

    monkeypatch.setattr(td.TwoDirection, "solve", slow)
    pair = [p for p in benchcheck.PAIRS if p.name == "two-direction/networkx"]
    problems = benchcheck.check(benchcheck.measure(repeats=3, pairs=pair),
                                benchcheck.load_baseline())
    assert len(problems) == 1 and problems[0].startswith("two-direction/networkx")


def test_cli_exits_1_on_a_regression(monkeypatch, capsys, tmp_path):
    import solvers.assignment.bottleneck_linear as bl

    real = bl.BottleneckLinear.solve

    def slow(self):
        time.sleep(1.0)
        return real(self)

    monkeypatch.setattr(bl.BottleneckLinear, "solve", slow)
    monkeypatch.setattr(benchcheck, "PAIRS", [p for p in benchcheck.PAIRS
                                               if p.name == "bottleneck-linear/dense-lsap"])
    assert main(["bench-check", "--repeats", "2"]) == 1
    assert "regression: bottleneck-linear/dense-lsap" in capsys.readouterr().err


def test_update_writes_a_baseline(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(benchcheck, "PAIRS", [p for p in benchcheck.PAIRS
                                               if p.name == "elimination/bottleneck-linear"])
    path = tmp_path / "base.json"
    assert main(["bench-check", "--update", "--repeats", "1", "--baseline", str(path)]) == 0
    assert set(json.loads(path.read_text())) == {"elimination/bottleneck-linear"}
    assert main(["bench-check", "--repeats", "1", "--baseline", str(path)]) == 0


@pytest.mark.parametrize(("text", "phrase"), [
    (None, "no baseline file"), ("{", "not a baseline of ratios"),
    ("[1.5]", "a JSON object of ratios, got list"), ('{"a/b": "x"}', "a/b: a ratio must be"),
])
def test_a_missing_or_bad_baseline_exits_2_before_timing(tmp_path, monkeypatch, capsys, text,
                                                         phrase):
    def no_timing(**kwargs):
        raise AssertionError("measured before the baseline was checked")

    monkeypatch.setattr(benchcheck, "measure", no_timing)
    path = tmp_path / "base.json"
    if text is not None:
        path.write_text(text)
    assert main(["bench-check", "--baseline", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and phrase in err and err.count("\n") == 1


def _saved_run(stats):
    return {"datetime": stats["dt"], "benchmarks": [
        {"fullname": f"tests/benchmarks/test_x.py::{n}", "group": "g", "name": n,
         "stats": {"median": m}} for n, m in stats["medians"].items()]}


def test_history_report_from_two_saved_runs(tmp_path, capsys):
    folder = tmp_path / ".benchmarks" / "Linux-CPython-3.11-64bit"
    folder.mkdir(parents=True)
    (folder / "0001_a.json").write_text(json.dumps(_saved_run(
        {"dt": "2026-12-01T00:00:00", "medians": {"test_a": 1.0, "test_b": 2.0}})))
    (folder / "0002_b.json").write_text(json.dumps(_saved_run(
        {"dt": "2026-12-02T00:00:00", "medians": {"test_a": 1.5, "test_b": 1.0}})))
    md, html = build_benchmark_report(tmp_path / ".benchmarks")
    text = md.read_text()
    assert "+50.0 %" in text and "-50.0 %" in text
    assert "data:image/png;base64," in html.read_text()
    assert main(["report", "--benchmarks", str(tmp_path / ".benchmarks")]) == 0
    assert main(["report", "--benchmarks", str(tmp_path / "nothing")]) == 2
