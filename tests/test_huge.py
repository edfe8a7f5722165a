"""The huge suite and what it needs: per-cell memory, streamed PCM checks, exponents.

The suite itself (m up to 40000, ~14 GB) is not run here: a copy of it shrunk to
m = 20..80 runs end to end, which checks its format and the report it makes.
"""

import json
import sqlite3
import tomllib
import zipfile

import numpy as np
import pandas as pd
import pytest

import blabench
from blabench import runner
from blabench.memory import PeakMemory
from blabench.runner import _compare, _saved_rows, run_suite
from blabench.suite import SUITES_DIR, load_suite

HUGE = SUITES_DIR / "huge.toml"


def test_the_huge_suite_spans_m_10000_to_40000_round_one_object():
    suite = tomllib.loads(HUGE.read_text())
    gens = [i["generate"] for i in suite["instances"]]
    ms = sorted(g["robots"] for g in gens)
    assert {10_000, 40_000} <= set(ms) and len(ms) >= 4  # sizes between, to fit exponents
    assert all(g == {**gens[0], "robots": g["robots"]} for g in gens)  # one object kind
    assert gens[0]["shape"] == "random" and gens[0]["vertices"] == 1000
    assert suite["solvers"]["paths"] == ["two-direction"]
    assert suite["solvers"]["reference_paths"] == "two-direction"
    assert suite["repeats"] == 1 and suite["warmup"] == 0  # one 12.8 GB PCM at a time
    assert "huge" not in (SUITES_DIR / "paper.toml").read_text()


def test_peak_memory_nests():
    outer = PeakMemory().start()
    big = np.ones(100_000_000)  # 763 MiB
    del big
    inner = PeakMemory().start()
    small = np.ones(30_000_000)  # 229 MiB
    inner_mark = inner.stop()
    del small
    outer_mark = outer.stop()
    if outer_mark["peak_mb"] is None:
        pytest.skip("the kernel's high-water mark cannot be reset here (not Linux)")
    assert inner_mark["peak_mb"] - inner_mark["start_mb"] < 700  # not the big array
    assert inner_mark["peak_mb"] >= inner_mark["start_mb"]
    assert outer_mark["peak_mb"] - outer_mark["start_mb"] > 700  # the inner reset lost nothing


def test_a_saved_pcm_is_compared_a_block_of_rows_at_a_time(tmp_path, monkeypatch):
    inst = blabench.generate("comb", robots=37, seed=2)
    rng = np.random.default_rng(0)
    ref = rng.uniform(1, 9, (37, 37))
    ref[3, 4] = np.inf
    mine = ref.copy()
    mine[5, 6] += 1e-6
    mine[30, 1] += 0.5
    path = tmp_path / "p.npz"
    np.savez(path, pcm=ref, instance=np.str_(inst.digest))
    monkeypatch.setattr(runner, "_ROWS_BYTES", 8 * 37 * 5)  # blocks of 5 rows
    got = _compare(mine, _saved_rows(path, inst))
    # the pair unreachable in both PCMs (inf and inf) is right: no inf - inf, no NaN
    assert got["max_abs_error"] == pytest.approx(0.5)
    assert got["wrong_entries"] == 2 and got["entries"] == 37 * 37
    mine[3, 4] = 1.0  # reachable in one PCM only: infinitely wrong
    got = _compare(mine, _saved_rows(path, inst))
    assert got["max_abs_error"] == np.inf and got["wrong_entries"] == 3
    # another instance's, or a damaged file, is refused
    other = blabench.generate("comb", robots=37, seed=3)
    with pytest.raises(ValueError, match="not the PCM of this instance"):
        _compare(mine, _saved_rows(path, other))
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises((zipfile.BadZipFile, ValueError, EOFError)):
        _compare(mine, _saved_rows(path, inst))


def shrunk_huge_suite(tmp_path):
    """The huge suite with its sizes cut to m = 20, 40, 80 and a 60-vertex object."""
    text = HUGE.read_text()
    for big, small in (
        ("robots = 2500,", "robots = 20,"),
        ("robots = 5000,", "robots = 30,"),
        ("robots = 10000,", "robots = 40,"),
        ("robots = 20000,", "robots = 60,"),
        ("robots = 40000,", "robots = 80,"),
        ("vertices = 1000", "vertices = 60"),
    ):
        assert big in text
        text = text.replace(big, small)
    path = tmp_path / "huge.toml"
    path.write_text(text.replace('name = "huge"', 'name = "huge-shrunk"'))
    return load_suite(path)


def test_the_huge_suite_runs_and_reports_memory_and_exponents(tmp_path):
    from blabench.report import build_report

    suite = shrunk_huge_suite(tmp_path)
    out = tmp_path / "out"
    counts = run_suite(suite, out)
    assert counts["ok"] == counts["total"] == 10
    df = pd.read_sql_query("SELECT * FROM cells", sqlite3.connect(out / "results.sqlite"))
    for kind, metrics in zip(df["kind"], df["metrics"].map(json.loads), strict=True):
        assert metrics["peak_rss_mb"] >= metrics["rss_start_mb"] > 0
        if kind == "paths":
            assert metrics["wrong_entries"] == 0
            for phase in ("visibility", "prepare", "search"):
                assert metrics[f"{phase}_peak_mb"] >= metrics[f"{phase}_added_mb"] >= 0
    md = build_report(out)[0].read_text()
    assert "## Peak memory per cell (MiB)" in md
    assert "## Fitted exponents per phase (paths): time and memory ~ m^k" in md
    table = md.split("## Fitted exponents per phase (paths)")[1].split("\n\n")[1]
    assert "| two-direction | n = 60 | time | whole PCM |" in table
