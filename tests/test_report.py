"""The report's motion section and the paper's motion claims, from rows written by hand."""

from report_markdown import claims as _claims
from report_markdown import table as _table

import blabench
from blabench.instance import save_instance
from blabench.records import record_of
from blabench.report import build_report
from blabench.report.scenarios import _scenario_keys
from blabench.store import Store, instance_file

BASE = {
    "suite": "motion",
    "kind": "simulate",
    "repeats": 1,
    "median_s": 0.5,
    "spread_s": 0.0,
    "status": "ok",
    "message": "",
    "finished_at": "2026-12-15T00:00:00",
}


def _metrics(
    status="formed",
    steps=50,
    bound=40,
    errors=(0.01, 0.02),
    detours=(1.0, 1.2),
    planned=(10.0, 20.0),
    travelled=(11.0, 22.0),
    **extra,
):
    m = {
        "m": len(detours),
        "n": 8,
        "status": status,
        "steps": steps,
        "stalled": 0 if status == "formed" else 1,
        "stall_reasons": [] if status == "formed" else ["deadlock"],
        "stalled_robots": [] if status == "formed" else [1],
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
        "holds": 3,
        "free_motion_bound": bound,
        "detours": list(detours),
        "arrival_heading_errors": list(errors),
        "stall_detail": {},
        "exchanges": 0,
        "overrides": 0,
        "replans": 1,
        "sealed": 0,
        "steps_aside": 0,
        "turn_steps": 4,
        "no_route": 0,
        "planned_max_before": max(planned),
        "planned_max_after": max(planned),
        "planned_sum_before": sum(planned),
        "planned_sum_after": sum(planned),
        "task_of_planned": [0, 1],
        "task_of": [0, 1],
    }
    return m | extra


HEADING = "Each robot arrives with its task-point's heading."
SAFE = "Every formation is achieved safely (no collision, no deadlock or livelock)."
TRAVEL = "The travelled paths differ only slightly from the planned optimal ones."
BT_STEPS = "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear)."


def _save(inst, folder, key):
    path = instance_file(folder, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_instance(inst, path)


def _store(folder, rows):
    with Store(folder) as store:
        for instance, method, metrics in rows:
            store.write(BASE | {"instance": instance, "method": method, "metrics": metrics})


def test_claims_are_judged_on_the_new_fields_with_the_instances_delta_theta(tmp_path):
    # delta_theta 0.1 from the instance file: errors up to 0.09 are within it, though past
    # the paper's pi/90
    inst = blabench.generate("comb", robots=2, seed=1, params={"delta_theta": 0.1})
    key = "comb-m2-s1@00000000000000aa"
    _save(inst, tmp_path, key)
    side = "hook-m2-s1[layout=side]@00000000000000bb"  # no file: shape and layout by name
    _store(
        tmp_path,
        [
            (key, "linear+moment", _metrics(steps=60, errors=(0.05, 0.09))),
            (
                key,
                "bottleneck-linear+moment",
                _metrics(
                    steps=50,
                    errors=(0.0, 0.08),
                    exchanges=1,
                    steps_aside=2,
                    planned_max_after=21.0,
                    planned_sum_after=31.0,
                ),
            ),
            (key, "linear+orca", _metrics(status="stalled", errors=(0.01, None))),
            (
                side,
                "linear+moment",
                _metrics(
                    status="stalled",
                    errors=(0.5, None),
                    stall_detail={
                        "1": "deadlock: no progress for 150 steps at [0, 0], 3 from its task-point"
                    },
                ),
            ),
            (side, "bottleneck-linear+moment", _metrics(steps=45)),
        ],
    )
    md = build_report(tmp_path)[0].read_text()
    claims = _claims(md)
    verdict, evidence = claims[SAFE]
    assert verdict == "does not hold"
    assert (
        "3 of 4 runs formed (75.0 %); 1 stalled, 1 robots in all (runs with deadlock: 1)"
        in evidence
    )
    assert "robot 1 deadlock: no progress for 150 steps" in evidence
    assert "1 exchanges" in evidence and "0 overrides" in evidence
    assert "2 steps aside" in evidence
    assert "orca beside it: 0 of 1 formed" in evidence
    verdict, evidence = claims[HEADING]
    assert verdict == "holds", evidence  # the hook's 0.5 has no delta_theta: left out, said so
    assert "4 robots of 2 runs" in evidence and "within delta\\_theta = 0.1 rad" in evidence
    assert (
        "largest 0.09 rad" in evidence and "2 runs whose instance file cannot be read" in evidence
    )
    verdict, evidence = claims[TRAVEL]
    assert verdict == "holds" and "median 1.100, worst 1.100" in evidence
    assert "threshold for 'slightly': median ≤ 1.10" in evidence
    verdict, evidence = claims[BT_STEPS]
    assert verdict == "holds" and "fewer steps in 1, as many in 0, more in 0 of 1" in evidence
    assert "only BT formed in 1 scenarios (counted as fewer)" in evidence
    assert "- BT (bottleneck-linear): task-points exchanged in 1 of 2 runs (1 exchanges)" in md
    assert "max 20 → 21, sum 30 → 31" in md
    moment = {(r[0], r[1]): r for r in _table(md, "Motion by shape and layout (moment)")}
    assert moment[("comb", "around")][2:] == [
        "2",
        "2 (100.0 %)",
        "1.1",
        "1.2",
        "1.38",
        "1",
        "0",
        "0",
        "2",
    ]
    assert moment[("hook", "side")][2:4] == ["2", "1 (50.0 %)"]
    assert "Motion by shape and layout (orca)" in md
    assert (tmp_path / "figures" / "motion-by-shape.png").is_file()


def test_a_heading_off_on_arrival_fails_though_the_final_heading_is_exact(tmp_path):
    key = "slot-m2-s1@00000000000000cc"
    _save(blabench.generate("slot", robots=2, seed=1), tmp_path, key)
    _store(tmp_path, [(key, "bottleneck-linear+moment", _metrics(errors=(0.0, 1.5)))])
    verdict, evidence = _claims(build_report(tmp_path)[0].read_text())[HEADING]
    assert verdict == "does not hold"
    assert "1 of 2 (50.0 %) within delta\\_theta = 0.03491 rad" in evidence
    assert "is off by at most 0 rad (not what is judged)" in evidence


def test_rows_of_the_older_simulator_still_make_a_report(tmp_path):
    old = {
        k: v
        for k, v in _metrics().items()
        if k
        in (
            "m",
            "n",
            "status",
            "steps",
            "stalled",
            "stall_reasons",
            "stalled_robots",
            "violations",
            "first_violation",
            "min_clearance",
            "max_heading_error",
            "travelled_sum",
            "planned_sum",
            "travelled_max",
            "planned_max",
            "detour_max",
            "shortened",
            "waits",
            "holds",
            "task_of",
        )
    }
    _store(
        tmp_path,
        [
            ("hook-m2-s1@00000000000000dd", "linear+moment", old),
            ("hook-m2-s1@00000000000000dd", "bottleneck-linear+moment", old),
        ],
    )
    md = build_report(tmp_path)[0].read_text()
    claims = _claims(md)
    assert claims[HEADING][0] == "not measured"
    assert "2 runs recorded before the arrival heading was kept are left out" in claims[HEADING][1]
    assert claims[SAFE][0] == "holds"
    row = _table(md, "Motion by shape and layout (moment)")[0]
    assert row[:4] == ["hook", "around", "2", "2 (100.0 %)"] and row[-4:] == ["–"] * 4
    assert "A dash: not recorded by older rows." in md
    assert "(first robots): some rows" not in md  # no row was cut


def test_stall_details_and_names_are_escaped(tmp_path):
    key = "x|<b>*y*-m2-s1@00000000000000ee"
    _store(
        tmp_path,
        [
            (
                key,
                "linear+moment",
                _metrics(
                    status="stalled", stall_detail={"0": "<script>alert(1)</script> | `code`"}
                ),
            )
        ],
    )
    md, html = build_report(tmp_path)
    text = md.read_text()
    assert "<script>" not in text and "<script>" not in html.read_text()
    line = next(x for x in text.splitlines() if x.startswith("| " + SAFE[:20]))
    assert line.count(" | ") == 2  # the claim's three cells, none broken


def test_past_the_cap_the_scenarios_put_failures_first_and_take_shapes_in_turn():
    rows = []
    for shape in ("comb", "hook", "ring"):
        for k in range(10):
            key = f"{shape}-m{k + 2}-s1@{k:016x}"
            for method in ("linear+moment", "bottleneck-linear+moment"):
                status = "stalled" if (shape, k, method[0]) == ("ring", 7, "l") else "formed"
                row = {"instance": key, "kind": "simulate", "method": method, "status": "ok"}
                rows.append(
                    record_of(row | {"metrics": {"status": status}}, (shape, "around", None))
                )
    from blabench.report.model import Report

    report = Report(suite="s", cells=0, status_counts={})
    keys = _scenario_keys(rows, report)
    assert len(keys) == 24 and keys[0] == f"ring-m9-s1@{7:016x}"
    assert sum(k.startswith("comb") for k in keys) == 8
    assert "24 of 30 instances are shown" in report.scenarios_left_out


def test_detours_cut_to_the_first_robots_are_said_to_be(tmp_path):
    # the runner keeps at most 60 entries of a list: m = 3 with two detours stands for it
    cut = _metrics(errors=(0.0, None, 0.0), detours=(1.0, 3.0)) | {"m": 3}
    _store(tmp_path, [("ring-m3-s1@00000000000000ff", "linear+moment", cut)])
    md = build_report(tmp_path)[0].read_text()
    assert _table(md, "Motion by shape and layout (moment)")[0][5] == "1 (first robots)"
    assert "1 robots): 95th percentile 1.000" in _claims(md)[TRAVEL][1]
    assert "(1 runs kept the detours of their first robots only)" in _claims(md)[TRAVEL][1]


def test_a_store_whose_every_moment_run_failed_still_reports(tmp_path):
    # The note on exchanges selected the rows of each assignment with a list: empty when no
    # moment run was ok, it selected no columns, and the report died of KeyError 'metrics'.
    with Store(tmp_path) as store:
        for method in ("linear+moment", "bottleneck-linear+moment"):
            store.write(
                BASE
                | {
                    "instance": "comb-m2-s1@00000000000000aa",
                    "method": method,
                    "metrics": {},
                    "status": "failed",
                    "message": "set-up: AttributeError: no such thing",
                }
            )
    md, _ = build_report(tmp_path)
    claims = _claims(md.read_text())
    assert claims[SAFE][0] == "does not hold", claims[SAFE]
    assert "failed" in claims[SAFE][1]


def test_an_instance_without_a_generator_record_has_an_unknown_layout(tmp_path):
    # No instance files kept: shape and layout come from the names alone.
    from blabench.report.facts import _instance_facts

    keys = ["teeth-m60-far@a1", "hook-m23-s1@b2", "hook-m23-s1[layout=side]@c3", "bar@d4"]
    facts = _instance_facts(tmp_path, keys)
    assert [facts[k][:2] for k in keys] == [
        ("teeth", "unknown"),
        ("hook", "around"),
        ("hook", "side"),
        ("other", "unknown"),
    ]
