"""The report for a reader, and generic over solvers.

A summary first (every claim's verdict and numbers before any other table), detail
tables folded in HTML and cut short in Markdown with the whole table as a CSV,
sizes in natural order; a third-party assignment method judged by the objective it
declares; the GIF's current headings; the runner's PCM comparison without inf - inf.
"""

import csv
import re
import warnings

import numpy as np
import pytest
from report_markdown import claims as _claims
from report_markdown import table as _table
from scipy.optimize import linear_sum_assignment

import blabench
import blabench.plotting
from blabench.records import AssignRecord, SimulationRecord, record_of, split_label
from blabench.report import build_report
from blabench.runner import _compare, run_suite
from blabench.store import Store
from blabench.suite import load_suite
from solvers import registry
from solvers.assignment.base import AssignmentSolver

BASE = {
    "suite": "reader",
    "repeats": 1,
    "median_s": 0.5,
    "spread_s": 0.0,
    "status": "ok",
    "message": "",
    "finished_at": "2026-12-17T00:00:00",
}


def _sim(steps=50, **extra):
    m = {
        "m": 2,
        "n": 8,
        "status": "formed",
        "steps": steps,
        "stalled": 0,
        "violations": 0,
        "min_clearance": 0.01,
        "travelled_sum": 31.0,
        "planned_sum": 30.0,
        "travelled_max": 21.0,
        "planned_max": 20.0,
        "free_motion_bound": 40,
        "holds": 0,
        "detours": [1.0, 1.05],
        "arrival_heading_errors": [0.0, 0.01],
    }
    return m | extra


def _paths(m, error=0.0):
    return {
        "m": m,
        "n": 8,
        "max_abs_error": error,
        "wrong_entries": 0,
        "entries": m * m,
        "reference": "csgraph-dijkstra",
    }


def _write(folder, rows):
    with Store(folder) as store:
        for instance, kind, method, metrics in rows:
            store.write(
                BASE | {"instance": instance, "kind": kind, "method": method, "metrics": metrics}
            )


def _a_full_store(folder, sizes=(100, 200, 1000)):
    """Rows of every claim's kind over instances whose names sort wrong as text."""
    rows = []
    for m in sizes:
        key = f"hook-m{m}-s1@{m:016x}"
        rows += [
            (key, "simulate", "linear+moment", _sim(60)),
            (key, "simulate", "bottleneck-linear+moment", _sim(50)),
            (key, "paths", "two-direction", _paths(m)),
            (key, "paths", "csgraph-dijkstra", _paths(m)),
        ]
    _write(folder, rows)


def test_the_summary_comes_first_and_holds_every_verdict_with_its_numbers(tmp_path):
    _a_full_store(tmp_path)
    md_path, html_path = build_report(tmp_path)
    html = html_path.read_text()
    claims = _claims(md_path.read_text())
    assert len(claims) >= 5
    summary = re.search(r'<table id="summary">(.*?)</table>', html, re.S)
    assert summary is not None, "no summary table"
    assert html.index('<table id="summary">') == html.index("<table"), "a table comes before it"
    rows = re.findall(r"<tr><td>(.*?)</td><td[^>]*>(.*?)</td><td>(.*?)</td></tr>", summary[1])
    shown = {claim: (verdict, figure) for claim, verdict, figure in rows}
    for claim, (verdict, _) in claims.items():
        html_claim = claim.replace("\\", "").replace("'", "&#39;")
        assert html_claim in shown, claim
        assert shown[html_claim][0] == verdict
        figure = shown[html_claim][1]
        # its numbers; or, not measured, why not
        assert re.search(r"\d", figure) or (verdict == "not measured" and figure), claim


def test_detail_tables_fold_in_html_and_link_a_whole_csv_in_markdown(tmp_path):
    rows = [(f"comb-m{m}-s1@{m:016x}", "paths", "two-direction", _paths(m)) for m in range(2, 30)]
    _write(tmp_path, rows)
    md_path, html_path = build_report(tmp_path)
    md, html = md_path.read_text(), html_path.read_text()
    title = "Path cost matrices against the reference"
    assert f"<summary>{title} (28 rows)</summary>" in html
    shown = _table(md, title)
    assert len(shown) == 12
    # m2, m3, ... m29: as numbers, not m10 before m2
    assert [r[0] for r in shown[:3]] == ["comb-m2-s1", "comb-m3-s1", "comb-m4-s1"]
    link = re.search(r"12 of 28 rows shown; the whole table: \[(.+?)\]\((.+?)\)", md)
    assert link is not None and link[2] == "tables/path-cost-matrices-against-the-reference.csv"
    with open(tmp_path / link[2], newline="") as f:
        whole = list(csv.reader(f))
    assert whole[0][:2] == ["instance", "method"] and len(whole) == 29
    assert [r[0] for r in whole[1:]] == [f"comb-m{m}-s1" for m in range(2, 30)]


@pytest.mark.parametrize("sizes, fitted", [((100, 200, 300), False), ((100, 200, 1000), True)])
def test_no_column_is_named_by_a_verdict_and_the_exponent_note_needs_an_exponent(
    tmp_path, sizes, fitted
):
    _a_full_store(tmp_path, sizes)
    md = build_report(tmp_path)[0].read_text()
    verdicts = {"holds", "does not hold", "partly holds", "not measured"}
    for header in re.findall(r"^\| (.*) \|$\n^\|(?:---\|)+$", md, re.M):
        columns = {c.strip().lower() for c in header.split(" | ")}
        assert not columns & verdicts, header
    # an exponent is fitted over 3 sizes spanning 4x: the note says so only beside one
    assert ("## Fitted exponents" in md) == fitted
    assert ("exponents (below) are fitted" in md) == fitted
    table = _table(md, "Path methods: time of the whole PCM and its parts (ms)")
    assert [r[0] for r in table[::2]] == [f"hook-m{m}-s1" for m in sizes]  # as numbers


def test_records_read_old_rows_and_split_labels_at_the_last_plus():
    assert split_label("bottleneck-linear[backend=lap]+orca") == (
        "bottleneck-linear[backend=lap]",
        "orca",
    )
    assert split_label("linear") == ("linear", "moment")  # before controllers were named
    old = record_of(
        BASE | {"instance": "k@1", "kind": "simulate", "method": "linear", "metrics": {"steps": 3}}
    )
    assert isinstance(old, SimulationRecord)
    assert (old.steps, old.exchanges, old.outcome, old.stall_reasons) == (3, None, None, [])
    failed = record_of(
        BASE | {"instance": "k@1", "kind": "assign", "method": "x", "status": "failed"}
    )
    assert isinstance(failed, AssignRecord) and not failed.ok and failed.objective is None


# ----------------------------------------------------------------------------- a plugin


class WidestWithinZ(AssignmentSolver):
    """Least max, and among those the *largest* total: max-optimal, never sum-optimal."""

    name = "test-widest-within-z"
    objective = "max"

    def solve(self):
        cost = self.cost
        values = np.unique(cost[np.isfinite(cost)])
        lo, hi = 0, len(values) - 1
        while lo < hi:  # the least threshold with a perfect matching below it
            mid = (lo + hi) // 2
            blocked = np.where(cost <= values[mid], 0.0, 1.0)
            rows, cols = linear_sum_assignment(blocked)
            lo, hi = (lo, mid) if blocked[rows, cols].sum() == 0 else (mid + 1, hi)
        allowed = np.where(cost <= values[lo], cost, -1e9)
        return linear_sum_assignment(allowed, maximize=True)[1], "optimal", {}


PLUGIN_SUITE = """
name = "plugin"
repeats = 1
warmup = 0
timeout = 60
[[instances]]
generate = { shape = "hook", robots = 7, seed = 3 }
[solvers]
assignment = ["linear", "bottleneck-linear", "test-widest-within-z"]
"""


def test_a_third_party_method_is_named_and_judged_by_its_declared_objective(tmp_path, own_registry):
    registry.register(WidestWithinZ)  # as docs/guides/writing-a-solver.rst does
    (tmp_path / "plugin.toml").write_text(PLUGIN_SUITE)
    counts = run_suite(load_suite(tmp_path / "plugin.toml"), tmp_path / "out")
    assert counts["ok"] == counts["total"] == 3, counts
    del registry._REGISTRY["assignment"][WidestWithinZ.name]  # the report reads the row's word
    md = build_report(tmp_path / "out")[0].read_text()
    rows = {
        r[1]: r
        for r in _table(
            md, "Optimality: every assignment method against the certified optimum of its objective"
        )
    }
    plugin, bt = rows["test-widest-within-z"], rows["bottleneck-linear"]
    assert plugin[2] == "max" and bt[2] == "max-then-sum" and rows["linear"][2] == "sum"
    assert plugin[3] == bt[3]  # the same longest path, z*
    assert float(plugin[4]) > float(bt[4])  # a larger total: judged on a sum, it would be off
    assert plugin[5] == "z\\*" and plugin[6] == "optimal", plugin
    summary = {
        r[0]: r for r in _table(md, "Assignment methods: optimal for their declared objective")
    }
    assert summary["test-widest-within-z"][1:4] == ["max", "1", "1"]
    # notes only where they apply: every method declares one, and no gap is negative
    assert "none declared" not in md and "a negative gap" not in md


# ----------------------------------------------------------------------------- the GIF


def test_each_gif_frame_draws_the_robots_current_heading(tmp_path, monkeypatch):
    inst = blabench.generate("convex", robots=2, seed=0)
    steps = 4
    poses = np.repeat(inst.robots[None], steps + 1, axis=0).astype(float)
    poses[:, :, 2] = np.linspace(0.25, np.pi / 2, steps + 1)[:, None]  # turning in place

    class Sim:
        m, stalled, status = 2, {}, "formed"

    sim = Sim()
    sim.poses, sim.steps = poses, steps
    drawn = []
    real = blabench.plotting._pmd_segments
    monkeypatch.setattr(
        blabench.plotting,
        "_pmd_segments",
        lambda p, length: drawn.append(np.array(p[:, 2])) or real(p, length),
    )
    blabench.plotting.save_simulation_gif(inst, sim, tmp_path / "run.gif", max_frames=5)
    seen = {round(float(h[0]), 6) for h in drawn}  # the first robot's, in each drawing
    assert {round(float(x), 6) for x in poses[:, 0, 2]} <= seen, seen  # every step's heading


# ----------------------------------------------------------------------------- runner


def test_unreachable_entries_in_both_pcms_are_equal_without_inf_minus_inf():
    lengths = np.array([[1.0, np.inf], [2.0, 3.0]])
    ref = np.array([[1.0, np.inf], [2.5, np.inf]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # inf - inf is numpy's invalid-value warning
        same = _compare(lengths, [(0, lengths.copy())])
        other = _compare(lengths, [(0, ref)])
    assert same == {"max_abs_error": 0.0, "wrong_entries": 0, "entries": 4}
    assert other == {"max_abs_error": np.inf, "wrong_entries": 2, "entries": 4}


@pytest.mark.parametrize("label", ["linear+moment", "bottleneck-linear[backend=scipy]+orca"])
def test_a_simulate_label_is_split_once(label):
    rec = record_of(BASE | {"instance": "k@1", "kind": "simulate", "method": label, "metrics": {}})
    assert f"{rec.assignment}+{rec.controller}" == label


SCENARIO_SUITE = """
name = "scenario"
repeats = 1
warmup = 0
timeout = 60
[[instances]]
generate = { shape = "hook", robots = 4, seed = 1 }
[solvers]
simulate = ["linear", "bottleneck-linear"]
"""


def test_a_scenarios_per_robot_table_is_folded_in_html_and_a_csv_in_markdown(tmp_path):
    (tmp_path / "scenario.toml").write_text(SCENARIO_SUITE)
    counts = run_suite(load_suite(tmp_path / "scenario.toml"), tmp_path / "out")
    assert counts["ok"] == counts["total"] == 2, counts
    md_path, html_path = build_report(tmp_path / "out")
    md, html = md_path.read_text(), html_path.read_text()
    link = re.search(r"under GL and under BT: \[(.+?)\]\((.+?)\)", md)
    assert link is not None and link[1] == link[2]
    assert not re.search(r"^\| 0 \| \d+ \| \d+ \|$", md, re.M)  # no per-robot rows in it
    with open(tmp_path / "out" / link[2], newline="") as f:
        whole = list(csv.reader(f))
    assert whole[0] == ["robot", "GL", "BT"] and [r[0] for r in whole[1:]] == ["0", "1", "2", "3"]
    folded = re.search(r"<details><summary>Task-points of each robot.*?</details>", html, re.S)
    assert folded is not None and folded[0].count("<tr>") == 5


def test_a_link_in_place_of_the_tables_folder_is_refused_before_anything_is_written(tmp_path):
    from blabench.errors import OutputError

    _a_full_store(tmp_path)
    outside = tmp_path.parent / f"{tmp_path.name}-outside"
    outside.mkdir()
    (tmp_path / "tables").symlink_to(outside)
    with pytest.raises(OutputError, match="a link or not a folder"):
        build_report(tmp_path)
    assert not list(outside.iterdir())
    assert not (tmp_path / "report.md").exists() and not list((tmp_path / "figures").iterdir())


# ----------------------------------------------------------------------------- the six claims

SIX = {
    "The two-direction algorithm always yields the optimal paths.",
    "The two-direction path algorithm is more efficient than Dijkstra's algorithm.",
    "Every formation is achieved safely (no collision, no deadlock or livelock).",
    "Each robot arrives with its task-point's heading.",
    "The travelled paths differ only slightly from the planned optimal ones.",
    "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear).",
}
MOTION = [
    "Every formation is achieved safely (no collision, no deadlock or livelock).",
    "Each robot arrives with its task-point's heading.",
    "The travelled paths differ only slightly from the planned optimal ones.",
    "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear).",
]


def _summary(html):
    block = re.search(r'<table id="summary">(.*?)</table>', html, re.S)[1]
    rows = re.findall(r"<tr><td>(.*?)</td><td[^>]*>(.*?)</td><td>(.*?)</td></tr>", block)
    return {c.replace("&#39;", "'"): (v, f) for c, v, f in rows}


def test_a_suite_without_simulate_cells_shows_the_motion_claims_not_measured(tmp_path):
    _write(
        tmp_path,
        [
            (f"hook-m{m}-s1@{m:016x}", "paths", method, _paths(m))
            for m in (10, 20)
            for method in ("two-direction", "csgraph-dijkstra")
        ],
    )
    md_path, html_path = build_report(tmp_path)
    claims = {c.replace("\\", ""): v for c, v in _claims(md_path.read_text()).items()}
    summary = _summary(html_path.read_text())
    assert set(claims) == set(summary) == SIX
    for claim in MOTION:
        assert claims[claim] == ("not measured", "no simulate cells in this suite"), claim
        assert summary[claim] == ("not measured", "no simulate cells in this suite"), claim


def test_a_timed_out_gl_run_leaves_the_bt_claim_not_measured_with_why(tmp_path):
    key = "hook-m2-s1@0000000000000002"
    _write(tmp_path, [(key, "simulate", "bottleneck-linear+moment", _sim(50))])
    with Store(tmp_path) as store:
        store.write(
            BASE
            | {
                "instance": key,
                "kind": "simulate",
                "method": "linear+moment",
                "status": "timeout",
                "message": "timed out",
                "metrics": {},
            }
        )
    md_path, html_path = build_report(tmp_path)
    claims = {c.replace("\\", ""): v for c, v in _claims(md_path.read_text()).items()}
    summary = _summary(html_path.read_text())
    assert set(claims) == set(summary) == SIX
    bt = "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear)."
    assert claims[bt][0] == summary[bt][0] == "not measured"
    assert "no scenario with both a GL and a BT run" in claims[bt][1]
    assert "GL: timed out" in claims[bt][1]
    for claim in (
        "The two-direction algorithm always yields the optimal paths.",
        "The two-direction path algorithm is more efficient than Dijkstra's algorithm.",
    ):
        assert claims[claim] == ("not measured", "no paths cells in this suite")


# ----------------------------------------------------------------------------- CSV


def test_a_csv_cell_that_would_start_a_formula_gets_an_apostrophe_and_numbers_stay(tmp_path):
    from blabench.store import spreadsheet_safe

    name = '=HYPERLINK("http-x","c")'
    _write(
        tmp_path,
        [
            (f"{name}@0000000000000001", "paths", "two-direction", _paths(3)),
            (f"{name}@0000000000000001", "paths", "csgraph-dijkstra", _paths(3, error=-1.5)),
        ],
    )
    build_report(tmp_path)
    with open(tmp_path / "tables/path-cost-matrices-against-the-reference.csv", newline="") as f:
        whole = list(csv.reader(f))
    assert [r[0] for r in whole[1:]] == ["'" + name] * 2
    errors = {r[1]: r[2] for r in whole[1:]}
    assert errors["csgraph-dijkstra"] == "-1.5"  # a number, not a formula: as it is
    for text in ("+x", "-x", "@SUM(A1)", "\tx", "\rx", "=1+1", "+0.0 %"):
        assert spreadsheet_safe(text) == "'" + text
    for kept in ("-1.5", "+2", "-inf", "1e-9", "plain", "–", "", 3, -1.5):
        assert spreadsheet_safe(kept) == kept


# ----------------------------------------------------------------------------- optimality words


def _assignment(max_cost, sum_cost, certified=True):
    return {
        "m": 2,
        "n": 8,
        "max_cost": max_cost,
        "sum_cost": sum_cost,
        "sorted_costs": [max_cost, sum_cost - max_cost],
        "status": "optimal",
        "certified": certified,
        "solve_s": 0.001,
        "task_of": [0, 1],
        "info": {},
    }


def test_the_optimality_tables_use_one_word_per_result(tmp_path):
    key = "hook-m2-s1@0000000000000002"
    _write(
        tmp_path,
        [
            (key, "assign", "linear", _assignment(5.0, 14.0, certified=False)),
            (key, "assign", "bottleneck", _assignment(4.0, 17.0)),
            (key, "assign", "test-no-such-method", _assignment(4.0, 16.0)),  # no objective
        ],
    )
    md = build_report(tmp_path)[0].read_text()
    title = "Assignment methods: optimal for their declared objective"
    header = md.split(f"## {title}\n", 1)[1].strip().splitlines()[0]
    assert [c.strip() for c in header.strip("|").split(" | ")] == [
        "method",
        "objective",
        "instances",
        "optimal",
        "certified by its own certificate",
        "off",
        "no certified optimum",
        "not judged",
        "largest gap (length units)",
    ]
    summary = {r[0]: r[1:8] for r in _table(md, title)}
    assert summary["linear"] == ["sum", "1", "0", "0", "0", "1", "0"]
    assert summary["bottleneck"] == ["max", "1", "0", "1", "0", "0", "0"]
    assert summary["test-no-such-method"] == ["–", "1", "0", "0", "0", "0", "1"]
    rows = {
        r[1]: r
        for r in _table(
            md, "Optimality: every assignment method against the certified optimum of its objective"
        )
    }
    assert rows["linear"][6:] == ["no certified optimum", "–"]
    assert rows["bottleneck"][6:] == ["certified by its own certificate", "yes"]
    assert rows["test-no-such-method"][6].startswith("not judged")
    per_instance = md.split("## Optimality: every assignment method", 1)[1].splitlines()[2]
    assert "certificate checked" in per_instance and "own certificate |" not in per_instance


def test_without_an_undeclared_method_no_not_judged_column_and_the_clearance_is_defined(
    tmp_path,
):
    key = "hook-m2-s1@0000000000000002"
    _write(
        tmp_path,
        [
            (key, "assign", "linear", _assignment(5.0, 14.0)),
            (key, "simulate", "linear+moment", _sim(60)),
            (key, "simulate", "bottleneck-linear+moment", _sim(50)),
        ],
    )
    md = build_report(tmp_path)[0].read_text()
    assert "not judged" not in md.split("## Assignment methods: optimal", 1)[1].split("\n## ")[0]
    claims = {c.replace("\\", ""): v for c, v in _claims(md).items()}
    safety = claims["Every formation is achieved safely (no collision, no deadlock or livelock)."]
    assert "smallest clearance 0.01 length units (the least distance" in safety[1]
    assert "a robot's disc and the object or another robot's disc" in safety[1]
