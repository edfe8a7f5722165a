"""bench-check against its baseline, an injected slow-down, and the benchmark history report."""

import contextlib
import json

import numpy as np
import pytest

from blabench import benchcheck
from blabench.cli import main
from blabench.report import build_benchmark_report


class Clock:
    """A synthetic clock: work advances it by exactly what the test says, load or not."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now

    def work(self, seconds):
        def run():
            self.now += seconds

        return run


def _pair(clock, name="fake/pair", method_s=0.003, yardstick_s=0.001, parallel=False):
    return benchcheck.Pair(
        name, "a synthetic pair", lambda: (clock.work(method_s), clock.work(yardstick_s)), parallel
    )


def test_the_ratio_is_the_median_of_alternating_batched_rounds():
    clock, order = Clock(), []

    def side(name, seconds):
        def run():
            order.append(name)
            clock.now += seconds

        return run

    m = benchcheck.measure_pair(side("a", 0.004), side("b", 0.001), rounds=4, clock=clock)
    assert m.ratio == pytest.approx(4.0) and len(m.rounds) == 4
    assert m.method_s == pytest.approx(0.004) and m.yardstick_s == pytest.approx(0.001)
    # warm-up a b, one calibrating call each, then samples of >= SAMPLE_S: 13 calls of a,
    # 50 of b, the order of the two sides swapped every round
    calls_a, calls_b = 13, 50
    body = order[4:]
    assert body == (["a"] * calls_a + ["b"] * calls_b + ["b"] * calls_b + ["a"] * calls_a) * 2


def test_stalls_of_a_busy_machine_leave_the_median_ratio_where_it_was():
    # A model of two other busy processes on two cores: the measuring process is
    # descheduled for a 4 ms slice at random moments, a third of the wall time in all,
    # so a short call is either not hit or hit hard.
    rng = np.random.default_rng(0)
    clock = Clock()

    def work(seconds):
        def run():
            clock.now += seconds + 0.004 * rng.poisson(seconds * 0.5 / 0.004)

        return run

    m = benchcheck.measure_pair(work(0.003), work(0.0005), rounds=15, clock=clock)
    assert m.ratio == pytest.approx(6.0, rel=0.1)


@pytest.mark.parametrize(
    ("side", "factor", "phrase"),
    [
        ("method", 2, "the method got slower"),
        ("yardstick", 2, "the yardstick got slower"),
    ],
)
def test_a_2x_slow_down_of_either_side_fails_the_check(monkeypatch, side, factor, phrase):
    clock = Clock()
    monkeypatch.setattr(benchcheck, "CLOCK", clock)
    pairs = [_pair(clock)]
    assert benchcheck.check(benchcheck.measure(rounds=5, pairs=pairs), {"fake/pair": 3.0}) == []
    slowed = benchcheck.measure(rounds=5, pairs=pairs, slow_down={"fake/pair": (side, factor)})
    problems = benchcheck.check(slowed, {"fake/pair": 3.0})
    assert len(problems) == 1 and phrase in problems[0]


def test_a_parallel_pair_is_not_judged_while_other_processes_use_the_cores(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(benchcheck, "CLOCK", clock)
    pairs = [_pair(clock, "fake/parallel", 0.001, 0.002, parallel=True), _pair(clock)]

    @contextlib.contextmanager
    def busy():
        yield [1.5]

    monkeypatch.setattr(benchcheck, "others_busy", busy)
    measured = benchcheck.measure(rounds=3, pairs=pairs)
    assert not measured["fake/parallel"].judged and measured["fake/pair"].judged
    base = {"fake/parallel": 0.1, "fake/pair": 3.0}  # far from the parallel pair's 0.5
    assert benchcheck.check(measured, base) == []
    monkeypatch.setattr(benchcheck, "others_busy", lambda: contextlib.nullcontext([None]))
    assert len(benchcheck.check(benchcheck.measure(rounds=3, pairs=pairs), base)) == 1


def test_others_busy_counts_other_processes_not_this_one():
    with benchcheck.others_busy() as busy:
        sum(range(3_000_000))  # this process's own work
    assert busy[0] is None or busy[0] >= 0.0


def test_every_real_pair_builds_and_is_measured():
    # Whether this machine is as fast as the baseline's is not for pytest to say (#17):
    # here every pair runs once and gets a ratio, without a judgement on its size.
    measured = benchcheck.measure(rounds=1)
    base, recorded = benchcheck.load_baseline()
    assert set(measured) == set(base) == {p.name for p in benchcheck.PAIRS}
    assert {"cpu", "cores", "numpy", "numba"} <= set(recorded)
    for m in measured.values():
        assert m.ratio > 0 and len(m.rounds) == 1 and m.ratio == pytest.approx(m.rounds[0])


def test_cli_exits_1_on_an_injected_slow_down_and_0_without(monkeypatch, capsys, tmp_path):
    clock = Clock()
    monkeypatch.setattr(benchcheck, "CLOCK", clock)
    monkeypatch.setattr(benchcheck, "PAIRS", [_pair(clock)])
    path = tmp_path / "base.json"
    assert main(["bench-check", "--update", "--rounds", "3", "--baseline", str(path)]) == 0
    assert json.loads(path.read_text())["ratios"] == {"fake/pair": 3.0}
    assert main(["bench-check", "--rounds", "3", "--baseline", str(path)]) == 0
    assert "no regression" in capsys.readouterr().out
    for side in ("method", "yardstick"):
        assert (
            main(
                [
                    "bench-check",
                    "--rounds",
                    "3",
                    "--baseline",
                    str(path),
                    "--slow-down",
                    f"fake/pair:{side}:2",
                ]
            )
            == 1
        )
        assert "regression: fake/pair" in capsys.readouterr().err


@pytest.mark.parametrize(
    "spec",
    [
        "nope:method:2",
        "fake/pair:both:2",
        "fake/pair:method:0",
        "fake/pair:method:1",
        "fake/pair:method:1.5",
        "fake/pair:method:101",
        "fake/pair",
    ],
)
def test_a_bad_slow_down_exits_2(monkeypatch, capsys, tmp_path, spec):
    clock = Clock()
    monkeypatch.setattr(benchcheck, "PAIRS", [_pair(clock)])
    path = tmp_path / "base.json"
    path.write_text(json.dumps({"ratios": {"fake/pair": 3.0}}))
    assert main(["bench-check", "--baseline", str(path), "--slow-down", spec]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --slow-down") and err.count("\n") == 1


def test_update_keeps_the_old_ratio_of_a_pair_measured_on_busy_cores(tmp_path):
    busy = benchcheck.Measured(1.0, 0.1, 0.1, [1.0], others_cores=1.5, judged=False)
    quiet = benchcheck.Measured(2.0, 0.2, 0.1, [2.0], others_cores=0.0)
    path = tmp_path / "base.json"
    assert benchcheck.save_baseline({"p/par": busy, "p/one": quiet}, path, old={"p/par": 0.5}) == [
        "p/par"
    ]
    assert benchcheck.load_baseline(path)[0] == {"p/par": 0.5, "p/one": 2.0}
    # a new baseline records no ratio for it (null): measured, never judged, until one is
    benchcheck.save_baseline({"p/par": busy, "p/one": quiet}, path)
    base = benchcheck.load_baseline(path)[0]
    assert base == {"p/par": None, "p/one": 2.0}
    quick = benchcheck.Measured(9.0, 0.9, 0.1, [9.0], others_cores=0.0)
    assert benchcheck.check({"p/par": quick, "p/one": quiet}, base) == []


def test_update_and_slow_down_do_not_mix(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(benchcheck, "PAIRS", [_pair(Clock())])
    monkeypatch.setattr(benchcheck, "measure", _no_timing)
    assert (
        main(
            [
                "bench-check",
                "--update",
                "--baseline",
                str(tmp_path / "b.json"),
                "--slow-down",
                "fake/pair:method:2",
            ]
        )
        == 2
    )
    assert "--update with --slow-down" in capsys.readouterr().err


def _no_timing(**kwargs):
    raise AssertionError("measured before the options were checked")


@pytest.mark.parametrize("target", ["link", "fifo", "folder", "missing/base.json"])
def test_update_refuses_a_target_it_must_not_write_before_timing(
    monkeypatch, capsys, tmp_path, target
):
    import os

    (tmp_path / "real.json").write_text("{}")
    os.symlink(tmp_path / "real.json", tmp_path / "link")
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "folder").mkdir()
    monkeypatch.setattr(benchcheck, "measure", _no_timing)
    assert main(["bench-check", "--update", "--baseline", str(tmp_path / target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert (tmp_path / "real.json").read_text() == "{}"


def test_a_baseline_without_a_pair_exits_2_before_timing_and_an_extra_one_is_named(
    monkeypatch, capsys, tmp_path
):
    monkeypatch.setattr(benchcheck, "PAIRS", [_pair(Clock()), _pair(Clock(), "fake/two")])
    monkeypatch.setattr(benchcheck, "measure", _no_timing)
    path = tmp_path / "base.json"
    path.write_text(json.dumps({"ratios": {"fake/pair": 3.0, "old/pair": 1.0}}))
    assert main(["bench-check", "--baseline", str(path)]) == 2
    assert "has no ratio for fake/two" in capsys.readouterr().err
    clock = Clock()
    monkeypatch.undo()
    monkeypatch.setattr(benchcheck, "CLOCK", clock)
    monkeypatch.setattr(benchcheck, "PAIRS", [_pair(clock)])
    assert main(["bench-check", "--rounds", "3", "--baseline", str(path)]) == 0
    assert "old/pair is no pair of this blabench" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("text", "phrase"),
    [
        (None, "no baseline file"),
        ("{", "not a baseline of ratios"),
        ("[1.5]", "a JSON object, got list"),
        ('{"a/b": 1.0}', "no 'ratios' object"),
        ('{"ratios": {"a/b": "x"}}', "a/b: a ratio must be"),
        ('{"ratios": {"a/b": 0}}', "a/b: a ratio must be"),
        ('{"ratios": {"a/b": Infinity}}', "a/b: a ratio must be a positive finite"),
        ('{"ratios": {}, "machine": "x"}', "'machine' must be an object"),
        ("[" * 100_000 + "]" * 100_000, "not a baseline of ratios"),
    ],
)
def test_a_missing_or_bad_baseline_exits_2_before_timing(
    tmp_path, monkeypatch, capsys, text, phrase
):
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
    return {
        "datetime": stats["dt"],
        "benchmarks": [
            {
                "fullname": f"tests/benchmarks/test_x.py::{n}",
                "group": "g",
                "name": n,
                "stats": {"median": m},
            }
            for n, m in stats["medians"].items()
        ],
    }


def test_history_report_from_two_saved_runs(tmp_path, capsys):
    folder = tmp_path / ".benchmarks" / "Linux-CPython-3.11-64bit"
    folder.mkdir(parents=True)
    (folder / "0001_a.json").write_text(
        json.dumps(
            _saved_run({"dt": "2026-12-01T00:00:00", "medians": {"test_a": 1.0, "test_b": 2.0}})
        )
    )
    (folder / "0002_b.json").write_text(
        json.dumps(
            _saved_run({"dt": "2026-12-02T00:00:00", "medians": {"test_a": 1.5, "test_b": 1.0}})
        )
    )
    md, html = build_benchmark_report(tmp_path / ".benchmarks")
    text = md.read_text()
    assert "+50.0 %" in text and "-50.0 %" in text
    assert "data:image/png;base64," in html.read_text()
    assert main(["report", "--benchmarks", str(tmp_path / ".benchmarks")]) == 0
    assert main(["report", "--benchmarks", str(tmp_path / "nothing")]) == 2
