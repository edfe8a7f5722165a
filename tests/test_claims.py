"""Every verdict of the report can fail: rows that violate a claim make it "does not hold".

Each claim of "## The paper's claims, measured" (and each verdict of the optimality
table) is fed rows written by hand, in the shape the runner writes them (see a
tiny suite's ``results.sqlite``): rows that satisfy it, rows that violate it (the
evidence must carry the violating number) and, where the code has one, rows that
make it "partly holds".  A verdict that is true by construction (a reference
compared with itself) must say so instead of "holds", and a verdict with no evidence
is "not measured".
"""

import json
import re
from pathlib import Path

import pytest
from report_markdown import claims as _claims
from report_markdown import table as _table

import blabench.report.model
from blabench.report import build_report
from blabench.store import Store, instance_file

PAPER_INSTANCE = Path(__file__).resolve().parents[1] / "instances" / "paper" / "comb-m23-s1.json"
DELTA = 0.0349066  # the paper instance's delta_theta (pi/90 to 6 digits)
GL, BT = "linear+moment", "bottleneck-linear+moment"

SAFE = "Every formation is achieved safely (no collision, no deadlock or livelock)."
HEADING = "Each robot arrives with its task-point's heading."
TRAVEL = "The travelled paths differ only slightly from the planned optimal ones."
BT_STEPS = "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear)."
OPTIMAL_PATHS = "The two-direction algorithm always yields the optimal paths."
OPTIMALITY = "Optimality: every assignment method against the certified optimum of its objective"
SUM = "least total"
MAX = "z\\*"
MAX_THEN_SUM = "z\\*, then least total"


@pytest.fixture(autouse=True)
def _no_png(monkeypatch):
    """No PNG: figures are not judged here, and saving them is most of a report's time."""
    monkeypatch.setattr(blabench.report.model, "_png", lambda fig, tight=True: b"")


BASE = {
    "suite": "claims",
    "repeats": 1,
    "median_s": 0.5,
    "spread_s": 0.0,
    "status": "ok",
    "message": "",
    "finished_at": "2026-12-15T00:00:00",
}


# ----------------------------------------------------------------------------- rows


def _sim(
    status="formed",
    steps=50,
    bound=40,
    errors=(0.01, 0.02),
    detours=(1.0, 1.1),
    planned=(10.0, 20.0),
    travelled=(10.5, 21.5),
    **extra,
):
    """A simulate row's metrics, as ``blabench.runner._simulate_cell`` writes them."""
    stalled = status != "formed"
    m = {
        "m": len(detours),
        "n": 8,
        "status": status,
        "steps": steps,
        "stalled": 1 if stalled else 0,
        "stall_reasons": ["deadlock"] if stalled else [],
        "stalled_robots": [1] if stalled else [],
        "violations": 0,
        "first_violation": "",
        "min_clearance": 0.01,
        "max_heading_error": 0.0,
        "travelled_sum": sum(travelled),
        "planned_sum": sum(planned),
        "travelled_max": max(travelled),
        "planned_max": max(planned),
        "detour_max": max(detours),
        "shortened": 0,
        "waits": 0,
        "holds": 0,
        "free_motion_bound": bound,
        "detours": list(detours),
        "arrival_heading_errors": list(errors),
        "stall_detail": {},
        "turn_steps": 4,
        "replans": 0,
        "exchanges": 0,
        "overrides": 0,
        "no_route": 0,
        "sealed": 0,
        "go_rounds": 0,
        "planned_max_before": max(planned),
        "planned_sum_before": sum(planned),
        "planned_max_after": max(planned),
        "planned_sum_after": sum(planned),
        "task_of_planned": [0, 1],
        "task_of": [0, 1],
    }
    return m | extra


def _pcm(max_abs_error=0.0, wrong_entries=0, search_s=0.01, **extra):
    """A paths row's metrics, as ``blabench.runner._paths_cell`` writes them."""
    return {
        "m": 2,
        "n": 8,
        "visibility_s": 0.002,
        "prepare_s": 0.0001,
        "search_s": search_s,
        "max_abs_error": max_abs_error,
        "wrong_entries": wrong_entries,
        "entries": 4,
        "pcm_max": 11.7,
        "reference": "csgraph-dijkstra",
    } | extra


def _assignment(max_cost, sum_cost, certified=True, sorted_costs=None):
    """An assign row's metrics, as ``blabench.runner._assign_cell`` writes them."""
    return {
        "m": 2,
        "n": 8,
        "max_cost": max_cost,
        "sum_cost": sum_cost,
        "sorted_costs": sorted_costs or [max_cost, sum_cost - max_cost],
        "status": "optimal",
        "certified": certified,
        "solve_s": 0.001,
        "task_of": [0, 1],
        "info": {},
    }


def _instance(folder, key, delta_theta=DELTA):
    """Keep an instance file for ``key`` (the report reads its delta_theta, shape and layout)."""
    data = json.loads(PAPER_INSTANCE.read_text())
    data["params"]["delta_theta"] = delta_theta
    path = instance_file(folder, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


def _report(folder, rows, files=()):
    """Write (instance, kind, method, metrics[, status]) rows; return report.md's text.

    A row with a status other than ``ok`` is written as the runner writes a cell that
    produced no result (no metrics, no times).
    """
    for key in files:
        _instance(folder, key)
    with Store(folder) as store:
        for instance, kind, method, metrics, *status in rows:
            row = BASE | {"instance": instance, "kind": kind, "method": method, "metrics": metrics}
            if status:
                row |= {
                    "status": status[0],
                    "message": status[0],
                    "metrics": {},
                    "median_s": None,
                    "spread_s": None,
                }
            store.write(row)
    return build_report(folder)[0].read_text()


def _verdicts(md: str) -> dict[str, tuple[str, str]]:
    """The optimality table: method -> (compared, result)."""
    return {r[1].replace("\\", ""): (r[5], r[6]) for r in _table(md, OPTIMALITY)}


A = "comb-m2-s1@00000000000000a1"
B = "comb-m2-s2@00000000000000b2"
C = "comb-m2-s3@00000000000000c3"


# ----------------------------------------------------------------------------- (a) safety


def test_safety_holds_when_every_moment_run_formed_with_no_violation(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "simulate", GL, _sim()),
            (A, "simulate", BT, _sim()),
            (A, "simulate", "linear+orca", _sim(status="stalled", violations=3)),
        ],
    )
    verdict, evidence = _claims(md)[SAFE]
    assert verdict == "holds", evidence  # the orca baseline beside it is not the claim
    assert "2 of 2 runs formed (100.0 %); 0 stalled" in evidence
    assert "; 0 safety violations found by the independent swept check" in evidence
    assert "orca beside it: 0 of 1 formed, 3 violations" in evidence


def test_safety_fails_on_a_swept_violation_though_every_run_formed(tmp_path):
    md = _report(
        tmp_path,
        [(A, "simulate", GL, _sim()), (A, "simulate", BT, _sim(violations=7, min_clearance=-0.02))],
    )
    verdict, evidence = _claims(md)[SAFE]
    assert verdict == "does not hold"
    assert "2 of 2 runs formed" in evidence
    assert "; 7 safety violations found by the independent swept check" in evidence
    assert "smallest clearance -0.02" in evidence


@pytest.mark.parametrize("reason", ["deadlock", "livelock", "step cap"])
def test_safety_fails_on_a_run_that_stalled(tmp_path, reason):
    stalled = _sim(
        status="stalled",
        stall_reasons=[reason],
        errors=(0.0, None),
        stall_detail={"1": f"{reason}: no progress for 150 steps"},
    )
    md = _report(tmp_path, [(A, "simulate", GL, _sim()), (A, "simulate", BT, stalled)])
    verdict, evidence = _claims(md)[SAFE]
    assert verdict == "does not hold"
    assert (
        f"1 of 2 runs formed (50.0 %); 1 stalled, 1 robots in all (runs with {reason}: 1)"
        in evidence
    )
    assert f"bottleneck-linear: robot 1 {reason}: no progress for 150 steps" in evidence


def test_the_stall_example_is_the_robot_that_stalled_by_itself(tmp_path):
    # Robot 0 waits for robot 7, which is stuck: the example must show robot 7, the cause.
    detail = {
        "0": "waits: waiting for robots [7] (their routes pass its task-point), stalled: [7]",
        "7": "deadlock: no progress for 150 steps at [0.0, 1.0]",
    }
    stalled = _sim(status="stalled", errors=(0.0, None), stall_detail=detail)
    md = _report(tmp_path, [(A, "simulate", GL, _sim()), (A, "simulate", BT, stalled)])
    evidence = _claims(md)[SAFE][1]
    assert "bottleneck-linear: robot 7 deadlock: no progress for 150 steps" in evidence
    assert "robot 0 waits" not in evidence


def test_safety_cannot_hold_while_a_moment_run_timed_out(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim()), (A, "simulate", BT, {}, "timeout")])
    verdict, evidence = _claims(md)[SAFE]
    assert verdict != "holds", evidence
    assert re.search(r"time(d )?out", evidence), evidence


# ----------------------------------------------------------------------------- (b) heading


def test_heading_holds_when_every_arrival_is_within_delta_theta(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "simulate", GL, _sim(errors=(0.0, DELTA))),
            (B, "simulate", BT, _sim(errors=(0.03, None), status="stalled")),
        ],
        files=(A, B),
    )
    verdict, evidence = _claims(md)[HEADING]
    assert verdict == "holds", evidence  # delta_theta itself is within; no arrival, no error
    assert "(3 robots of 2 runs)" in evidence
    assert "3 of 3 (100.0 %) within delta\\_theta = 0.03491 rad" in evidence


def test_heading_fails_on_one_arrival_past_delta_theta(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "simulate", GL, _sim(errors=(0.0, 0.01))),
            (A, "simulate", BT, _sim(errors=(0.02, 0.0375))),
        ],
        files=(A,),
    )
    verdict, evidence = _claims(md)[HEADING]
    assert verdict == "does not hold"
    assert "largest 0.0375 rad" in evidence
    assert "3 of 4 (75.0 %) within delta\\_theta = 0.03491 rad" in evidence


def test_heading_is_not_measured_when_no_robot_reached_its_point(tmp_path):
    md = _report(
        tmp_path, [(A, "simulate", GL, _sim(status="stalled", errors=(None, None)))], files=(A,)
    )
    verdict, evidence = _claims(md)[HEADING]
    assert (verdict, evidence) == ("not measured", "no robot reached its task-point")


# ----------------------------------------------------------------------------- (c) travel


def test_travel_holds_when_the_median_run_is_within_ten_per_cent(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "simulate", GL, _sim(travelled=(10.5, 21.0))),  # 31.5 / 30 = 1.05
            (A, "simulate", BT, _sim(travelled=(10.0, 20.0))),  # 1.0
            (B, "simulate", GL, _sim(travelled=(12.0, 21.0))),  # 1.1: the threshold itself
            (B, "simulate", BT, _sim(status="stalled", travelled=(50.0, 50.0))),  # not formed
        ],
    )
    verdict, evidence = _claims(md)[TRAVEL]
    assert verdict == "holds", evidence
    assert "per formed run (3 runs): median 1.050, worst 1.100 (comb-m2-s2, linear)" in evidence


def test_travel_fails_when_the_median_run_detours_more(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "simulate", GL, _sim(travelled=(15.0, 30.0), detours=(1.5, 1.5))),  # 1.5
            (A, "simulate", BT, _sim(travelled=(10.0, 20.0))),  # 1.0
            (B, "simulate", GL, _sim(travelled=(13.5, 21.0), detours=(1.35, 1.05))),  # 1.15
        ],
    )
    verdict, evidence = _claims(md)[TRAVEL]
    assert verdict == "does not hold"
    assert "median 1.150, worst 1.500 (comb-m2-s1, linear)" in evidence
    assert "largest 1.500" in evidence


# ----------------------------------------------------------------------------- (d) BT steps


def _pair(key, gl_steps, bt_steps, gl_status="formed", bt_status="formed"):
    return [
        (key, "simulate", GL, _sim(steps=gl_steps, status=gl_status)),
        (key, "simulate", BT, _sim(steps=bt_steps, status=bt_status)),
    ]


def test_bt_steps_holds_when_bt_took_fewer_steps_everywhere(tmp_path):
    md = _report(tmp_path, _pair(A, 60, 50) + _pair(B, 80, 40))
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict == "holds", evidence
    assert "BT took fewer steps in 2, as many in 0, more in 0 of 2 scenarios" in evidence
    assert "median BT / GL 0.667" in evidence


def test_bt_steps_fails_when_bt_never_took_fewer(tmp_path):
    md = _report(tmp_path, _pair(A, 50, 60) + _pair(B, 40, 40))
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict == "does not hold"
    assert "BT took fewer steps in 0, as many in 1, more in 1 of 2 scenarios" in evidence
    assert "(median steps GL 45, BT 50; median BT / GL 1.100)" in evidence


def test_bt_steps_partly_holds_when_bt_wins_some_and_loses_some(tmp_path):
    md = _report(tmp_path, _pair(A, 60, 50) + _pair(B, 40, 44) + _pair(C, 30, 30))
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict == "partly holds"
    assert "BT took fewer steps in 1, as many in 1, more in 1 of 3 scenarios" in evidence


def test_bt_steps_cannot_hold_where_bt_stalled_and_gl_formed(tmp_path):
    md = _report(
        tmp_path,
        _pair(A, 60, 50)
        + _pair(B, 40, 400, bt_status="stalled")
        + _pair(C, 30, 300, bt_status="stalled"),
    )
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict != "holds", evidence


def test_bt_steps_is_not_measured_when_both_stalled_everywhere(tmp_path):
    md = _report(tmp_path, _pair(A, 60, 50, "stalled", "stalled"))
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict == "not measured", evidence


# ----------------------------------------------------------------------------- paths


def test_two_direction_optimal_paths_holds_when_it_matches_the_reference(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "paths", "two-direction", _pcm(max_abs_error=0.0)),
            (B, "paths", "two-direction", _pcm(max_abs_error=4e-10)),  # rounding: within 1e-9
            (A, "paths", "two-direction[variant=literal]", _pcm(1.53, wrong_entries=3)),
            (A, "paths", "csgraph-dijkstra", _pcm()),
        ],
    )
    verdict, evidence = _claims(md)[OPTIMAL_PATHS]
    assert verdict == "holds", evidence
    assert "reference PCM (csgraph-dijkstra) 4e-10 over 2 instances" in evidence
    assert "two-direction\\[variant=literal\\]: 3 entries too long" in evidence


def test_two_direction_optimal_paths_fails_on_one_wrong_entry(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "paths", "two-direction", _pcm(max_abs_error=0.0)),
            (B, "paths", "two-direction", _pcm(max_abs_error=0.375, wrong_entries=1)),
            (B, "paths", "csgraph-dijkstra", _pcm()),
        ],
    )
    verdict, evidence = _claims(md)[OPTIMAL_PATHS]
    assert verdict == "does not hold"
    assert "reference PCM (csgraph-dijkstra) 0.375 over 2 instances" in evidence


def test_two_direction_against_itself_is_no_result(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "paths", "two-direction", _pcm(max_abs_error=0.0, reference="two-direction")),
            (A, "paths", "csgraph-dijkstra", _pcm(max_abs_error=0.0, reference="two-direction")),
        ],
    )
    verdict, evidence = _claims(md)[OPTIMAL_PATHS]
    assert verdict != "holds", evidence
    assert "two-direction" in evidence.split("reference", 1)[1], evidence


# ----------------------------------------------------------------------------- optimality


def _optimal_assignments():
    return [
        (A, "assign", "linear", _assignment(5.0, 14.0)),
        (A, "assign", "bottleneck-linear", _assignment(4.0, 17.0)),
    ]


def test_optimality_says_optimal_where_each_method_meets_its_certified_optimum(tmp_path):
    md = _report(
        tmp_path,
        _optimal_assignments()
        + [
            (A, "assign", "linear[backend=lap]", _assignment(5.0, 14.0)),
            (A, "assign", "bottleneck", _assignment(4.0, 18.0)),  # its objective is the max only
            (A, "assign", "elimination", _assignment(4.0, 17.0, certified=False)),
            (A, "assign", "bottleneck-linear-lp", _assignment(4.0, 17.0)),
        ],
    )
    v = _verdicts(md)
    assert v["linear[backend=lap]"] == (SUM, "optimal")
    assert v["bottleneck"] == (MAX, "optimal")
    assert v["elimination"][1].startswith("optimal (sorted costs: 4, 13")
    assert v["bottleneck-linear-lp"] == (MAX_THEN_SUM, "optimal")


def test_optimality_says_off_by_where_a_method_misses_its_certified_optimum(tmp_path):
    md = _report(
        tmp_path,
        _optimal_assignments()
        + [
            (A, "assign", "linear[backend=lap]", _assignment(5.0, 14.5)),
            (A, "assign", "bottleneck", _assignment(4.25, 17.0)),
            (A, "assign", "elimination", _assignment(4.5, 17.0, certified=False)),
            (A, "assign", "bottleneck-linear-lp", _assignment(4.0, 17.75)),
            (A, "assign", "bottleneck-linear-mip", _assignment(4.125, 16.0)),  # max first
        ],
    )
    v = _verdicts(md)
    assert v["linear[backend=lap]"] == (SUM, "off by 0.5")
    assert v["bottleneck"] == (MAX, "off by 0.25")
    assert v["elimination"][1].startswith("off by 0.5 (sorted costs")
    assert v["bottleneck-linear-lp"] == (MAX_THEN_SUM, "off by 0.75")
    assert v["bottleneck-linear-mip"] == (MAX_THEN_SUM, "off by 0.125")


def test_optimality_has_no_verdict_without_a_certified_optimum(tmp_path):
    md = _report(
        tmp_path,
        [
            (A, "assign", "linear", _assignment(5.0, 14.0, certified=False)),
            (A, "assign", "linear[backend=lap]", _assignment(5.0, 15.0)),
            (A, "assign", "bottleneck", _assignment(4.0, 17.0)),
        ],
    )
    v = _verdicts(md)
    # each is the only certified row of its objective: optimal by its own word, not measured
    assert v["linear[backend=lap]"][1] == "certified by its own certificate"
    assert v["bottleneck"][1] == "certified by its own certificate"
    # uncertified, it beats linear[backend=lap]'s "certified" 15: a certificate is wrong
    assert v["linear"][1] == "off by -1"


@pytest.mark.parametrize(
    "reference, better",
    [
        ("linear", ("linear[backend=lap]", _assignment(5.0, 13.0))),
        ("bottleneck-linear", ("bottleneck-linear[backend=scipy]", _assignment(4.0, 16.0))),
    ],
)
def test_optimality_of_a_reference_is_not_a_comparison_with_itself(tmp_path, reference, better):
    md = _report(tmp_path, _optimal_assignments() + [(A, "assign", *better)])
    v = _verdicts(md)
    assert v[better[0]][1] == "off by -1"  # the other backend beats the "certified optimum"
    assert v[reference][1] != "optimal", v[reference]


# ----------------------------------------------------------------------------- efficiency

EFFICIENCY = "The two-direction path algorithm is more efficient than Dijkstra's algorithm."


def _timed_pcm(visibility, search, repeats=3):
    """A paths row whose every repeat took ``visibility`` + ``search`` seconds."""
    times = {
        "visibility": [visibility] * repeats,
        "prepare": [0.0] * repeats,
        "search": [search] * repeats,
    }
    times["total"] = [visibility + search] * repeats
    return _pcm(search_s=search, visibility_s=visibility, reference="csgraph-dijkstra"), times


def _efficiency_report(folder, rows):
    """Paths rows (instance, method, (metrics, times)) through the store into report.md."""
    with Store(folder) as store:
        for instance, method, (metrics, times) in rows:
            store.write(
                BASE
                | {
                    "instance": instance,
                    "kind": "paths",
                    "method": method,
                    "metrics": metrics,
                    "times": times,
                    "median_s": sorted(times["total"])[len(times["total"]) // 2],
                }
            )
    return build_report(folder)[0].read_text()


def test_efficiency_holds_only_when_two_direction_is_faster_end_to_end(tmp_path):
    md = _efficiency_report(
        tmp_path,
        [
            (A, "two-direction", _timed_pcm(0.010, 0.001)),
            (A, "csgraph-dijkstra", _timed_pcm(0.010, 0.004)),
            (A, "visibility-dijkstra", _timed_pcm(0.010, 0.050)),
        ],
    )
    verdict, evidence = _claims(md)[EFFICIENCY]
    assert verdict == "holds", evidence
    assert "median 1.27x" in evidence and "search only 4x" in evidence  # 0.014 / 0.011


def test_efficiency_does_not_hold_when_the_whole_pcm_is_slower(tmp_path):
    md = _efficiency_report(
        tmp_path,
        [
            (A, "two-direction", _timed_pcm(0.010, 0.006)),
            (A, "csgraph-dijkstra", _timed_pcm(0.010, 0.004)),
        ],
    )
    verdict, evidence = _claims(md)[EFFICIENCY]
    assert verdict == "does not hold", evidence
    assert "median 0.875x" in evidence and "search only 0.667x" in evidence  # 0.014 / 0.016
    assert "faster on 0 of 1 instances, slower at m 2, n 8" in evidence


def test_a_busy_spell_in_one_cells_graph_build_does_not_decide_the_ratio(tmp_path):
    # the same graph build timed 3x slower in two-direction's cell: the graph's time is
    # the median over both cells' repeats, and the faster search decides
    md = _efficiency_report(
        tmp_path,
        [
            (A, "two-direction", _timed_pcm(0.030, 0.001)),
            (A, "csgraph-dijkstra", _timed_pcm(0.010, 0.004)),
        ],
    )
    verdict, evidence = _claims(md)[EFFICIENCY]
    assert verdict == "holds" and "median 1.14x" in evidence, evidence  # 0.024 / 0.021


def test_efficiency_partly_holds_and_says_where_it_loses(tmp_path):
    md = _efficiency_report(
        tmp_path,
        [
            (A, "two-direction", _timed_pcm(0.010, 0.001)),
            (A, "csgraph-dijkstra", _timed_pcm(0.010, 0.004)),
            (A, "two-direction[threads=1]", _timed_pcm(0.010, 0.008)),
            (A, "csgraph-dijkstra[threads=1]", _timed_pcm(0.010, 0.004)),
        ],
    )
    verdict, evidence = _claims(md)[EFFICIENCY]
    assert verdict == "partly holds", evidence
    assert "on one thread: whole PCM csgraph-dijkstra / two-direction median 0.778x" in evidence
    table = _table(md, "Two-direction against Dijkstra: a rival's time over two-direction's")
    assert [r[3] for r in table] == ["all cores", "one thread"]
    assert [r[4] for r in table] == ["1.27", "0.778"]


def test_efficiency_is_not_judged_on_rows_without_their_repeats(tmp_path):
    # rows of before the repeats were kept timed the search only: no whole-PCM verdict
    with Store(tmp_path) as store:
        for method, search in (("two-direction", 0.001), ("csgraph-dijkstra", 0.004)):
            store.write(
                BASE
                | {
                    "instance": A,
                    "kind": "paths",
                    "method": method,
                    "metrics": _pcm(search_s=search),
                }
            )
    md = build_report(tmp_path)[0].read_text()
    verdict, evidence = _claims(md)[EFFICIENCY]
    assert verdict == "not measured" and "timed repeats" in evidence


def test_the_reference_pcm_row_says_it_is_compared_with_itself(tmp_path):
    md = _report(
        tmp_path, [(A, "paths", "two-direction", _pcm()), (A, "paths", "csgraph-dijkstra", _pcm())]
    )
    rows = {r[1]: r[3] for r in _table(md, "Path cost matrices against the reference")}
    assert rows["csgraph-dijkstra"] == "0 / 4 (the reference: equal by construction)"
    assert rows["two-direction"] == "0 / 4"


def test_the_results_csv_starts_no_spreadsheet_formula(tmp_path):
    # an instance file named =HYPERLINK(...).json: results.csv quotes it, parquet keeps it
    import pandas as pd

    evil = '=HYPERLINK("http-x","c")@00000000000000e1'
    with Store(tmp_path) as store:
        store.write(BASE | {"instance": evil, "kind": "assign", "method": "-x", "metrics": {}})
        store.write(BASE | {"instance": A, "kind": "assign", "method": "linear", "metrics": {}})
        parquet, csv = store.export()
    text = pd.read_csv(csv, dtype=str)
    assert set(text["instance"]) == {"'" + evil, A}
    assert set(text["method"]) == {"'-x", "linear"}
    assert set(text["median_s"]) == {"0.5"}  # numbers stay numbers
    assert set(pd.read_parquet(parquet)["instance"]) == {evil, A}
