"""Every verdict of the report can fail: rows that violate a claim make it "does not hold".

Each claim of "## The paper's claims, measured" (and each verdict of the optimality
table) is fed rows written by hand, in the shape the runner writes them (see a
tiny suite's ``results.sqlite``): rows that satisfy it, rows that violate it (the
evidence must carry the violating number) and, where the code has one, rows that
make it "partly holds".  A verdict found unable to come out against the data, or
true by construction, is a test of how it should behave, marked ``xfail(strict=True)``
until ``blabench/report.py`` changes (the reason says what the change is).
The efficiency claim of two-direction against Dijkstra is left out: it is being rewritten.
"""

import json
import re
from pathlib import Path

import pytest

import blabench.report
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


@pytest.fixture(autouse=True)
def _no_png(monkeypatch):
    """No PNG: figures are not judged here, and saving them is most of a report's time."""
    monkeypatch.setattr(blabench.report, "_png", lambda fig, tight=True: b"", raising=False)


BASE = {"suite": "claims", "repeats": 1, "median_s": 0.5, "spread_s": 0.0, "status": "ok",
        "message": "", "finished_at": "2026-12-15T00:00:00"}


# ----------------------------------------------------------------------------- rows


def _sim(status="formed", steps=50, bound=40, errors=(0.01, 0.02), detours=(1.0, 1.1),
         planned=(10.0, 20.0), travelled=(10.5, 21.5), **extra):
    """A simulate row's metrics, as ``blabench.runner._simulate_cell`` writes them."""
    stalled = status != "formed"
    m = {"m": len(detours), "n": 8, "status": status, "steps": steps,
         "stalled": 1 if stalled else 0, "stall_reasons": ["deadlock"] if stalled else [],
         "stalled_robots": [1] if stalled else [], "violations": 0, "first_violation": "",
         "min_clearance": 0.01, "max_heading_error": 0.0, "travelled_sum": sum(travelled),
         "planned_sum": sum(planned), "travelled_max": max(travelled),
         "planned_max": max(planned), "detour_max": max(detours), "shortened": 0, "waits": 0,
         "holds": 0, "free_motion_bound": bound, "detours": list(detours),
         "arrival_heading_errors": list(errors), "stall_detail": {}, "turn_steps": 4,
         "replans": 0, "exchanges": 0, "overrides": 0, "no_route": 0, "sealed": 0,
         "go_rounds": 0, "planned_max_before": max(planned), "planned_sum_before": sum(planned),
         "planned_max_after": max(planned), "planned_sum_after": sum(planned),
         "task_of_planned": [0, 1], "task_of": [0, 1]}
    return m | extra


def _pcm(max_abs_error=0.0, wrong_entries=0, search_s=0.01, **extra):
    """A paths row's metrics, as ``blabench.runner._paths_cell`` writes them."""
    return {"m": 2, "n": 8, "visibility_s": 0.002, "prepare_s": 0.0001, "search_s": search_s,
            "max_abs_error": max_abs_error, "wrong_entries": wrong_entries, "entries": 4,
            "pcm_max": 11.7} | extra


def _assignment(max_cost, sum_cost, certified=True, sorted_costs=None):
    """An assign row's metrics, as ``blabench.runner._assign_cell`` writes them."""
    return {"m": 2, "n": 8, "max_cost": max_cost, "sum_cost": sum_cost,
            "sorted_costs": sorted_costs or [max_cost, sum_cost - max_cost],
            "status": "optimal", "certified": certified, "solve_s": 0.001, "task_of": [0, 1],
            "info": {}}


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
            row = BASE | {"instance": instance, "kind": kind, "method": method,
                          "metrics": metrics}
            if status:
                row |= {"status": status[0], "message": status[0], "metrics": {},
                        "median_s": None, "spread_s": None}
            store.write(row)
    return build_report(folder)[0].read_text()


def _claims(md: str) -> dict[str, tuple[str, str]]:
    block = md.split("## The paper's claims, measured\n\n", 1)[1].split("\n\n")[0]
    rows = [line.strip("|").split(" | ") for line in block.splitlines()[2:]]
    return {r[0].strip(): (r[1].strip(" *"), r[2].strip()) for r in rows}


def _table(md: str, title: str) -> list[list[str]]:
    block = md.split(f"## {title}\n", 1)[1].strip().split("\n\n")[0]
    return [[c.strip() for c in line.strip("|").split(" | ")] for line in block.splitlines()[2:]]


def _verdicts(md: str) -> dict[str, tuple[str, str]]:
    """The optimality table: method -> (compared, verdict)."""
    return {r[1].replace("\\", ""): (r[4], r[5]) for r in _table(md, OPTIMALITY)}


A = "comb-m2-s1@00000000000000a1"
B = "comb-m2-s2@00000000000000b2"
C = "comb-m2-s3@00000000000000c3"


# ----------------------------------------------------------------------------- (a) safety


def test_safety_holds_when_every_moment_run_formed_with_no_violation(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim()), (A, "simulate", BT, _sim()),
                            (A, "simulate", "linear+orca", _sim(status="stalled",
                                                                violations=3))])
    verdict, evidence = _claims(md)[SAFE]
    assert verdict == "holds", evidence  # the orca baseline beside it is not the claim
    assert "2 of 2 runs formed (100.0 %); 0 stalled" in evidence
    assert "; 0 safety violations found by the independent swept check" in evidence
    assert "orca beside it: 0 of 1 formed, 3 violations" in evidence


def test_safety_fails_on_a_swept_violation_though_every_run_formed(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim()),
                            (A, "simulate", BT, _sim(violations=7, min_clearance=-0.02))])
    verdict, evidence = _claims(md)[SAFE]
    assert verdict == "does not hold"
    assert "2 of 2 runs formed" in evidence
    assert "; 7 safety violations found by the independent swept check" in evidence
    assert "smallest clearance -0.02" in evidence


@pytest.mark.parametrize("reason", ["deadlock", "livelock", "step cap"])
def test_safety_fails_on_a_run_that_stalled(tmp_path, reason):
    stalled = _sim(status="stalled", stall_reasons=[reason], errors=(0.0, None),
                   stall_detail={"1": f"{reason}: no progress for 150 steps"})
    md = _report(tmp_path, [(A, "simulate", GL, _sim()), (A, "simulate", BT, stalled)])
    verdict, evidence = _claims(md)[SAFE]
    assert verdict == "does not hold"
    assert (f"1 of 2 runs formed (50.0 %); 1 stalled, 1 robots in all (runs with {reason}: 1)"
            in evidence)
    assert f"bottleneck-linear: robot 1 {reason}: no progress for 150 steps" in evidence


@pytest.mark.xfail(strict=True, reason=(
    "report._claims judges safety on _rows(df, 'simulate'), the rows with status 'ok' only: a "
    "moment cell that timed out (or failed) drops out, and 'every formation is achieved' holds "
    "over the runs that finished. Change: in _claim_safety, count the moment simulate rows "
    "whose status is not 'ok' (pass them from _claims); the verdict is 'holds' only when there "
    "are none, and the evidence says how many timed out or failed."))
def test_safety_cannot_hold_while_a_moment_run_timed_out(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim()),
                            (A, "simulate", BT, {}, "timeout")])
    verdict, evidence = _claims(md)[SAFE]
    assert verdict != "holds", evidence
    assert re.search(r"time(d )?out", evidence), evidence


# ----------------------------------------------------------------------------- (b) heading


def test_heading_holds_when_every_arrival_is_within_delta_theta(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim(errors=(0.0, DELTA))),
                            (B, "simulate", BT, _sim(errors=(0.03, None), status="stalled"))],
                 files=(A, B))
    verdict, evidence = _claims(md)[HEADING]
    assert verdict == "holds", evidence  # delta_theta itself is within; no arrival, no error
    assert "(3 robots of 2 runs)" in evidence
    assert "3 of 3 (100.0 %) within delta\\_theta = 0.03491 rad" in evidence


def test_heading_fails_on_one_arrival_past_delta_theta(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim(errors=(0.0, 0.01))),
                            (A, "simulate", BT, _sim(errors=(0.02, 0.0375)))], files=(A,))
    verdict, evidence = _claims(md)[HEADING]
    assert verdict == "does not hold"
    assert "largest 0.0375 rad" in evidence
    assert "3 of 4 (75.0 %) within delta\\_theta = 0.03491 rad" in evidence


def test_heading_is_not_measured_when_no_robot_reached_its_point(tmp_path):
    md = _report(tmp_path, [(A, "simulate", GL, _sim(status="stalled", errors=(None, None)))],
                 files=(A,))
    verdict, evidence = _claims(md)[HEADING]
    assert (verdict, evidence) == ("not measured", "no robot reached its task-point")


# ----------------------------------------------------------------------------- (c) travel


def test_travel_holds_when_the_median_run_is_within_ten_per_cent(tmp_path):
    md = _report(tmp_path, [
        (A, "simulate", GL, _sim(travelled=(10.5, 21.0))),  # 31.5 / 30 = 1.05
        (A, "simulate", BT, _sim(travelled=(10.0, 20.0))),  # 1.0
        (B, "simulate", GL, _sim(travelled=(12.0, 21.0))),  # 1.1: the threshold itself
        (B, "simulate", BT, _sim(status="stalled", travelled=(50.0, 50.0))),  # not formed
    ])
    verdict, evidence = _claims(md)[TRAVEL]
    assert verdict == "holds", evidence
    assert "per formed run (3 runs): median 1.050, worst 1.100 (comb-m2-s2, linear)" in evidence


def test_travel_fails_when_the_median_run_detours_more(tmp_path):
    md = _report(tmp_path, [
        (A, "simulate", GL, _sim(travelled=(15.0, 30.0), detours=(1.5, 1.5))),  # 1.5
        (A, "simulate", BT, _sim(travelled=(10.0, 20.0))),  # 1.0
        (B, "simulate", GL, _sim(travelled=(13.5, 21.0), detours=(1.35, 1.05))),  # 1.15
    ])
    verdict, evidence = _claims(md)[TRAVEL]
    assert verdict == "does not hold"
    assert "median 1.150, worst 1.500 (comb-m2-s1, linear)" in evidence
    assert "largest 1.500" in evidence


# ----------------------------------------------------------------------------- (d) BT steps


def _pair(key, gl_steps, bt_steps, gl_status="formed", bt_status="formed"):
    return [(key, "simulate", GL, _sim(steps=gl_steps, status=gl_status)),
            (key, "simulate", BT, _sim(steps=bt_steps, status=bt_status))]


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


@pytest.mark.xfail(strict=True, reason=(
    "_claim_bt_steps leaves out every scenario where one of GL and BT stalled: BT stalling where "
    "GL formed is BT not forming in fewer steps, yet with one scenario where both formed and BT "
    "was faster the claim 'holds'. Change: count a scenario where GL formed and BT stalled as "
    "BT taking more steps (and BT formed, GL stalled, as fewer); leave out only the scenarios "
    "where both stalled, and say how many of each there are."))
def test_bt_steps_cannot_hold_where_bt_stalled_and_gl_formed(tmp_path):
    md = _report(tmp_path, _pair(A, 60, 50) + _pair(B, 40, 400, bt_status="stalled")
                 + _pair(C, 30, 300, bt_status="stalled"))
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict != "holds", evidence


@pytest.mark.xfail(strict=True, reason=(
    "_claim_bt_steps says 'does not hold' when no scenario has both GL and BT formed ('fewer "
    "steps in 0 ... of 0'): a verdict on no evidence. Change: when `both` is empty (and no "
    "scenario has exactly one of them formed), report 'not measured'."))
def test_bt_steps_is_not_measured_when_both_stalled_everywhere(tmp_path):
    md = _report(tmp_path, _pair(A, 60, 50, "stalled", "stalled"))
    verdict, evidence = _claims(md)[BT_STEPS]
    assert verdict == "not measured", evidence


# ----------------------------------------------------------------------------- paths


def test_two_direction_optimal_paths_holds_when_it_matches_the_reference(tmp_path):
    md = _report(tmp_path, [
        (A, "paths", "two-direction", _pcm(max_abs_error=0.0)),
        (B, "paths", "two-direction", _pcm(max_abs_error=4e-10)),  # rounding: within 1e-9
        (A, "paths", "two-direction[variant=literal]", _pcm(1.53, wrong_entries=3)),
        (A, "paths", "csgraph-dijkstra", _pcm()),
    ])
    verdict, evidence = _claims(md)[OPTIMAL_PATHS]
    assert verdict == "holds", evidence
    assert "largest difference from the reference PCM 4e-10 over 2 instances" in evidence
    assert "two-direction\\[variant=literal\\]: 3 entries too long" in evidence


def test_two_direction_optimal_paths_fails_on_one_wrong_entry(tmp_path):
    md = _report(tmp_path, [
        (A, "paths", "two-direction", _pcm(max_abs_error=0.0)),
        (B, "paths", "two-direction", _pcm(max_abs_error=0.375, wrong_entries=1)),
        (B, "paths", "csgraph-dijkstra", _pcm()),
    ])
    verdict, evidence = _claims(md)[OPTIMAL_PATHS]
    assert verdict == "does not hold"
    assert "largest difference from the reference PCM 0.375 over 2 instances" in evidence


@pytest.mark.xfail(strict=True, reason=(
    "The optimal-paths claim compares two-direction with the suite's reference PCM "
    "(solvers.reference_paths), which a suite may set to two-direction itself: then "
    "max_abs_error is 0 by construction and the claim 'holds'. A paths row does not record "
    "its reference. Change: runner._paths_cell writes metrics['reference'] = "
    "cell.reference_paths, and the claim judges only rows whose reference is not a "
    "two-direction method (none left: 'not measured', said to be true by construction), "
    "naming the reference in the evidence."))
def test_two_direction_against_itself_is_no_result(tmp_path):
    md = _report(tmp_path, [
        (A, "paths", "two-direction", _pcm(max_abs_error=0.0, reference="two-direction")),
        (A, "paths", "csgraph-dijkstra", _pcm(max_abs_error=0.0, reference="two-direction")),
    ])
    verdict, evidence = _claims(md)[OPTIMAL_PATHS]
    assert verdict != "holds", evidence
    assert "two-direction" in evidence.split("reference", 1)[1], evidence


# ----------------------------------------------------------------------------- optimality


def _optimal_assignments():
    return [(A, "assign", "linear", _assignment(5.0, 14.0)),
            (A, "assign", "bottleneck-linear", _assignment(4.0, 17.0))]


def test_optimality_says_optimal_where_each_method_meets_its_certified_optimum(tmp_path):
    md = _report(tmp_path, _optimal_assignments() + [
        (A, "assign", "linear[backend=lap]", _assignment(5.0, 14.0)),
        (A, "assign", "bottleneck", _assignment(4.0, 18.0)),  # its objective is the max only
        (A, "assign", "elimination", _assignment(4.0, 17.0, certified=False)),
        (A, "assign", "bottleneck-linear-lp", _assignment(4.0, 17.0)),
    ])
    v = _verdicts(md)
    assert v["linear[backend=lap]"] == ("sum vs certified LSAP", "optimal")
    assert v["bottleneck"] == ("max vs certified z\\*", "optimal")
    assert v["elimination"][1].startswith("optimal (lexicographic: 4, 13")
    assert v["bottleneck-linear-lp"] == ("sum vs certified bottleneck-linear", "optimal")


def test_optimality_says_off_by_where_a_method_misses_its_certified_optimum(tmp_path):
    md = _report(tmp_path, _optimal_assignments() + [
        (A, "assign", "linear[backend=lap]", _assignment(5.0, 14.5)),
        (A, "assign", "bottleneck", _assignment(4.25, 17.0)),
        (A, "assign", "elimination", _assignment(4.5, 17.0, certified=False)),
        (A, "assign", "bottleneck-linear-lp", _assignment(4.0, 17.75)),
        (A, "assign", "bottleneck-linear-mip", _assignment(4.125, 16.0)),  # max first
    ])
    v = _verdicts(md)
    assert v["linear[backend=lap]"] == ("sum vs certified LSAP", "off by 0.5")
    assert v["bottleneck"] == ("max vs certified z\\*", "off by 0.25")
    assert v["elimination"][1].startswith("off by 0.5 (lexicographic")
    assert v["bottleneck-linear-lp"] == ("sum vs certified bottleneck-linear", "off by 0.75")
    assert v["bottleneck-linear-mip"] == ("max vs certified z\\*", "off by 0.125")


def test_optimality_has_no_verdict_without_a_certified_optimum(tmp_path):
    md = _report(tmp_path, [
        (A, "assign", "linear", _assignment(5.0, 14.0, certified=False)),
        (A, "assign", "linear[backend=lap]", _assignment(5.0, 15.0)),
        (A, "assign", "bottleneck", _assignment(4.0, 17.0)),
    ])
    v = _verdicts(md)
    assert v["linear[backend=lap]"][1] == "no certified optimum"
    assert v["bottleneck"][1] == "no certified optimum"  # no bottleneck-linear row at all


@pytest.mark.xfail(strict=True, reason=(
    "report._optimality compares the row of 'linear' (and of 'bottleneck-linear') with its own "
    "figure, the target of the column: gap 0, 'optimal' whatever it holds, even where another "
    "certified method has a better objective. Change: do not compare the reference row with "
    "itself: compare it with the best other certified row of its objective ('off by' when one "
    "beats it) and otherwise mark it as the reference, optimal by its own checked certificate "
    "(e.g. compared 'the reference: its certificate checked'), not as a measured 'optimal'."))
@pytest.mark.parametrize("reference, better", [
    ("linear", ("linear[backend=lap]", _assignment(5.0, 13.0))),
    ("bottleneck-linear", ("bottleneck-linear[backend=scipy]", _assignment(4.0, 16.0))),
])
def test_optimality_of_a_reference_is_not_a_comparison_with_itself(tmp_path, reference, better):
    md = _report(tmp_path, _optimal_assignments() + [(A, "assign", *better)])
    v = _verdicts(md)
    assert v[better[0]][1] == "off by -1"  # the other backend beats the "certified optimum"
    assert v[reference][1] != "optimal", v[reference]
