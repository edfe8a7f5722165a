"""The paper's claims, each with its verdict, the numbers it rests on and the whole evidence."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from blabench.records import CellRecord, PathsRecord, SimulationRecord
from blabench.report.model import (
    BT,
    GL,
    LENGTH,
    Claim,
    Report,
    Table,
    _count,
    _fmt,
    _group,
    _median,
    _moment,
    _natural,
    _ok,
    _pct,
    _percentile,
    _total,
)


def _claims(records: list[CellRecord], report: Report) -> None:
    """Each of the paper's six claims, always: ``not measured``, with why, where no data is."""
    sims = _ok(records, "simulate")
    moment = _moment(sims)
    lost = [r for r in records if r.kind == "simulate" and not r.ok and r.controller == "moment"]
    if moment or lost:
        others = [r for r in sims if r.controller != "moment"]
        _claim_safety(moment, others, report, dict(_count(r.status for r in lost)))
        _claim_heading(moment, report)
        _claim_travel(moment, report)
        _claim_bt_steps(moment, report, lost)
        _note_exchanges(moment, report)
    else:
        why = (
            "no simulate cells of the moment controller in this suite"
            if any(r.kind == "simulate" for r in records)
            else "no simulate cells in this suite"
        )
        for claim in (SAFETY, HEADING, TRAVEL, BT_STEPS):
            report.claims.append(Claim(claim, "not measured", why, why))
    paths = _ok(records, "paths")
    if paths:
        _claim_efficiency(paths, report)
        if any(r.method == "two-direction" for r in paths):
            _claim_optimal_paths(paths, report)
        else:
            why = "no two-direction row (the exact method, all cores)"
            report.claims.append(Claim(OPTIMAL_PATHS, "not measured", why, why))
    else:
        why = (
            "no paths cell with a result in this suite"
            if any(r.kind == "paths" for r in records)
            else "no paths cells in this suite"
        )
        for claim in (EFFICIENCY, OPTIMAL_PATHS):
            report.claims.append(Claim(claim, "not measured", why, why))


def _claim_optimal_paths(paths: list[PathsRecord], report: Report) -> None:
    """Two-direction's PCM against the reference's, where the reference is another method.

    Against itself (a suite whose ``reference_paths`` is two-direction) it is equal
    by construction: said so, and not counted as a result.
    """
    exact = [r for r in paths if r.method == "two-direction"]
    judged = [r for r in exact if not r.reference.startswith("two-direction")]
    variants = ("two-direction[variant=literal]", "two-direction[variant=paper-order]")
    wrong = {
        v: sum(r.wrong_entries or 0 for r in paths if r.method == v)
        for v in variants
        if any(r.method == v for r in paths)
    }
    named = sorted({r.reference for r in exact if r.reference}) or ["the suite's reference"]
    if not judged:
        report.claims.append(
            Claim(
                OPTIMAL_PATHS,
                "not measured",
                f"the reference PCM is two-direction's own ({', '.join(named)}): equal to it by "
                "construction, not a result; compare with csgraph-dijkstra (reference_paths)",
                "compared with itself: no result",
            )
        )
        return
    worst = max(r.max_abs_error for r in judged)
    report.claims.append(
        Claim(
            OPTIMAL_PATHS,
            "holds" if worst <= 1e-9 else "does not hold",
            f"exact reconstruction: largest difference from the reference PCM ({', '.join(named)}) "
            f"{worst:.3g} over {len(judged)} instances (holds up to 1e-9, rounding; "
            f"{LENGTH})" + "".join(f"; {v}: {n} entries too long" for v, n in wrong.items()),
            f"largest difference from {', '.join(named)}: {worst:.3g} {LENGTH} "
            f"({len(judged)} instances)",
        )
    )


_RIVALS = {"csgraph-dijkstra": "scipy csgraph Dijkstra", "visibility-dijkstra": "networkx Dijkstra"}
_SHORT_RIVALS = {"csgraph-dijkstra": "csgraph", "visibility-dijkstra": "networkx"}
_THREADS = {"all": "all cores", 1: "one thread"}
OPTIMAL_PATHS = "The two-direction algorithm always yields the optimal paths."
EFFICIENCY = "The two-direction path algorithm is more efficient than Dijkstra's algorithm."


def _ratio(rival: list[float], ours: list[float]) -> float:
    """Median of ``rival`` over median of ``ours``; NaN without samples or time."""
    if not rival or not ours or not np.median(ours) > 0:
        return math.nan
    return float(np.median(rival) / np.median(ours))


def _claim_efficiency(paths: list[PathsRecord], report: Report) -> None:
    """Two-direction against Dijkstra over the whole PCM (visibility graph + set-up + search).

    Per instance and thread setting, a rival's median time over two-direction's
    (above 1: two-direction is faster), for scipy's compiled Dijkstra and networkx;
    the verdict is judged on the whole PCM, the work a user waits for.  Every graph
    method builds the same visibility graph with the same code, so its time is the
    median over all their repeats at that thread setting: timed in separate cells, a
    busy spell in one would otherwise decide a ratio the search differs in by little.
    """
    from solvers.registry import parse_method

    by: dict[tuple[str, Any], dict[str, PathsRecord]] = {}
    for r in paths:
        name, params = parse_method(r.method)
        # the exact methods, on all cores or one thread; rows of before the repeats were
        # kept timed the search alone, not the whole PCM
        if not set(params) - {"threads"} and r.times.get("visibility"):
            by.setdefault((r.instance, params.get("threads", "all")), {})[name] = r

    def whole_pcm(row: PathsRecord, graph_s: float) -> list[float]:
        search = row.samples("search")
        prepare = row.samples("prepare") or [0.0] * len(search)
        return [graph_s + p + q for p, q in zip(prepare, search, strict=True)]

    found: dict[tuple[str, Any], list[tuple[str, int, int, float, float]]] = {}
    table = []
    for (inst, threads), methods in sorted(
        by.items(), key=lambda kv: (_natural(kv[0][0]), kv[0][1] != "all")
    ):
        td = methods.get("two-direction")
        if td is None or not any(r in methods for r in _RIVALS):
            continue
        graph_s = float(np.median([x for r in methods.values() for x in r.samples("visibility")]))
        cells = []
        for rival in _RIVALS:
            if rival not in methods:
                cells += ["–", "–"]
                continue
            full = _ratio(whole_pcm(methods[rival], graph_s), whole_pcm(td, graph_s))
            search = _ratio(methods[rival].samples("search"), td.samples("search"))
            if not math.isfinite(full):
                cells += ["–", "–"]
                continue
            found.setdefault((rival, threads), []).append((inst, td.m, td.n, full, search))
            cells += [_fmt(full, 3), _fmt(search, 3)]
        table.append([inst, str(td.m), str(td.n), _THREADS[threads], *cells])
    if not found:
        why = (
            "no instance has two-direction and csgraph-dijkstra or "
            "visibility-dijkstra on the same thread setting (threads=1 or all cores) with "
            "their timed repeats"
        )
        report.claims.append(Claim(EFFICIENCY, "not measured", why, "no timed pair"))
        return
    parts, figures, wins, total = [], [], 0, 0
    for (rival, threads), rows in sorted(
        found.items(), key=lambda kv: (kv[0][0], kv[0][1] != "all")
    ):
        whole = np.array([r[3] for r in rows])
        search = np.array([r[4] for r in rows if math.isfinite(r[4])])
        lost = [f"m {m}, n {n}" for _, m, n, w, _ in rows if w <= 1]
        wins += int((whole > 1).sum())
        total += len(rows)
        parts.append(
            f"against {_RIVALS[rival]} on {_THREADS[threads]}: whole PCM {rival} / two-direction "
            f"median {np.median(whole):.3g}x (range {whole.min():.3g}x to {whole.max():.3g}x), "
            + (f"search only {np.median(search):.3g}x; " if len(search) else "")
            + f"two-direction faster on {(whole > 1).sum()} "
            f"of {len(rows)} instances"
            + (
                f", slower at {'; '.join(lost[:6])}{' ...' if len(lost) > 6 else ''}"
                if lost
                else ""
            )
        )
        figures.append(
            f"{_SHORT_RIVALS[rival]}, {_THREADS[threads]}: {np.median(whole):.3g}x "
            f"(faster on {(whole > 1).sum()} of {len(rows)})"
        )
    verdict = "holds" if wins == total else "does not hold" if wins == 0 else "partly holds"
    report.claims.append(
        Claim(
            EFFICIENCY,
            verdict,
            "; ".join(parts) + ". Above 1x two-direction "
            "is faster; judged on the whole PCM (the visibility graph, the "
            "same build for every graph method, plus each method's set-up "
            "and search), medians of the timed repeats: holds if two-direction "
            "is faster on every instance against every rival on every thread "
            "setting, partly holds if on some, does not hold if on none.",
            "rival's time over two-direction's, whole PCM, median: " + "; ".join(figures),
        )
    )
    report.tables.append(
        Table(
            "Two-direction against Dijkstra: a rival's time over two-direction's",
            [
                "instance",
                "m",
                "n",
                "threads",
                "csgraph: whole PCM",
                "csgraph: search",
                "networkx: whole PCM",
                "networkx: search",
            ],
            table,
            "Ratios of median times (no unit; above 1: two-direction is faster). The whole PCM is "
            "the visibility graph plus a method's set-up and search; every graph method builds the "
            "same graph with the same code, so its time is the median over all their repeats at "
            "that thread setting. one thread: numba and BLAS limited to one thread "
            "(method[threads=1]).",
            fold=True,
        )
    )


SAFETY = "Every formation is achieved safely (no collision, no deadlock or livelock)."
HEADING = "Each robot arrives with its task-point's heading."
TRAVEL = "The travelled paths differ only slightly from the planned optimal ones."
BT_STEPS = "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear)."
CLEARANCE = (
    "the least distance, over the poses of every step of a run, between a robot's disc and "
    "the object or another robot's disc; negative would be an overlap"
)
_THRESHOLD_DETOUR = 1.10  # "slightly": the median run's total travelled / total planned


def _claim_safety(
    moment: list[SimulationRecord],
    others: list[SimulationRecord],
    report: Report,
    lost: dict[str, int],
) -> None:
    """(a) Every formation is achieved safely: all formed and no violation of the swept check.

    ``lost`` counts the moment runs with no result by status (timed out, failed): a run
    that did not finish formed nothing, so the claim cannot hold beside one.
    """
    n = len(moment)
    formed = sum(r.formed for r in moment)
    viol = _total(moment, "violations")
    clear = [r.min_clearance for r in moment if r.min_clearance is not None]
    robots = _total((r for r in moment if not r.formed), "stalled")
    reasons = _count(reason for r in moment for reason in sorted(set(r.stall_reasons)))
    example = ""
    for r in moment:
        if not r.formed and r.stall_detail:
            # A robot stalled by itself (deadlock, livelock, step cap) before one that
            # waits for it: the example should show the cause, not a follower.
            robot, what = min(
                r.stall_detail.items(),
                key=lambda kv: (
                    str(kv[1]).startswith("waits"),
                    int(kv[0]) if str(kv[0]).isdigit() else 0,
                ),
            )
            example = f"; e.g. {r.instance}, {r.assignment}: robot {robot} {what}"
            break
    evidence = (
        f"{formed} of {n} runs formed ({_pct(formed, n)}); {n - formed} stalled"
        + (
            f", {robots} robots in all (runs with "
            + ", ".join(f"{k}: {v}" for k, v in reasons.items())
            + ")"
            if reasons
            else ""
        )
        + example
        + f"; {viol} safety violations found by the independent swept check"
        + (f"; smallest clearance {min(clear):.3g} {LENGTH} ({CLEARANCE})" if clear else "")
    )
    figure = f"{formed} of {n} runs formed; {viol} violations" + (
        f"; smallest clearance {min(clear):.3g} {LENGTH}" if clear else ""
    )
    if lost:
        unfinished = ", ".join(
            f"{k} {'timed out' if s == 'timeout' else s}" for s, k in sorted(lost.items())
        )
        evidence = (
            unfinished
            + f" of {n + sum(lost.values())} runs, with no result; of the others, "
            + evidence
        )
        figure = f"{unfinished}; " + figure
    counted = [r for r in moment if r.exchanges is not None]
    if counted:
        rules = ("exchanges", "overrides", "sealed", "steps_aside", "no_route")
        total = {k: _total(counted, k) for k in rules}
        evidence += (
            f"; the world's rules: {total['exchanges']} exchanges of task-points "
            "(mutual waiters, a robot in the way, a hold-up or a deadlock), "
            f"{total['overrides']} overrides "
            "(cycles of waits broken), "
            f"{total['sealed']} routes sealed by standing robots, {total['steps_aside']} "
            "steps aside (robots that made room for one sealed in by standing robots, "
            "or behind a yielder that could not step off), "
            f"{total['no_route']} robots with no disc route"
        )
        if len(counted) < n:
            evidence += (
                f" (in {len(counted)} runs; {n - len(counted)} older rows do not count them)"
            )
    evidence += f"; robot-steps held back by the arrival order: {_total(moment, 'holds')}"
    for ctrl, runs in sorted(_group(others, lambda r: r.controller).items()):
        evidence += (
            f"; {ctrl} beside it: {sum(r.formed for r in runs)} of {len(runs)} formed, "
            f"{_total(runs, 'violations')} violations"
        )
    report.claims.append(
        Claim(
            SAFETY,
            "holds" if formed == n and viol == 0 and not lost else "does not hold",
            evidence,
            figure,
        )
    )


def _claim_heading(moment: list[SimulationRecord], report: Report) -> None:
    """(b) Each robot arrives with its heading: the error when it reached its point, <= delta_theta.

    Judged on ``arrival_heading_errors`` (before any turn in place), against the
    delta_theta of each run's own instance.
    """
    errs: list[float] = []
    within = runs = older = unknown = 0
    deltas: set[float] = set()
    for r in moment:
        if r.arrival_heading_errors is None:
            older += 1
            continue
        if r.delta_theta is None or math.isnan(r.delta_theta):
            unknown += 1
            continue
        got = [float(e) for e in r.arrival_heading_errors if e is not None]
        runs += 1
        errs += got
        within += sum(e <= r.delta_theta + 1e-12 for e in got)
        deltas.add(r.delta_theta)
    left = "".join(
        [
            f"; {older} runs recorded before the arrival heading was kept are left out"
            if older
            else "",
            f"; {unknown} runs whose instance file cannot be read (no delta_theta) are left out"
            if unknown
            else "",
        ]
    )
    claim = HEADING
    if not errs:
        why = (
            "no robot reached its task-point"
            if runs
            else "no run's instance file can be read (its delta_theta)"
            if unknown
            else "no run recorded the heading on arrival"
        )
        report.claims.append(Claim(claim, "not measured", why + left, why))
        return
    bound = (
        f"delta_theta = {min(deltas):.4g} rad"
        if len(deltas) == 1
        else f"its instance's delta_theta ({min(deltas):.4g} to {max(deltas):.4g} rad)"
    )
    finals = [r.max_heading_error for r in moment if r.max_heading_error is not None]
    turns = _total(moment, "turn_steps")
    evidence = (
        f"heading error at the moment each robot reached its task-point, before any "
        f"turn in place ({len(errs)} robots of {runs} runs): median {_median(errs):.3g} "
        f"rad, 90th percentile {_percentile(errs, 90):.3g} rad, largest {max(errs):.3g} "
        f"rad; {within} of {len(errs)} ({_pct(within, len(errs))}) within {bound}"
        + (
            f"; the final heading, set by turning in place ({turns} robot-steps), is off by "
            f"at most {max(finals):.3g} rad (not what is judged)"
            if finals
            else ""
        )
        + left
    )
    report.claims.append(
        Claim(
            claim,
            "holds" if within == len(errs) else "does not hold",
            evidence,
            f"{within} of {len(errs)} robots within {bound}; largest error {max(errs):.3g} rad",
        )
    )


def _claim_travel(moment: list[SimulationRecord], report: Report) -> None:
    """(c) Travelled paths differ only slightly from the planned: median run total <= 1.10."""
    formed = [r for r in moment if r.total_ratio is not None]
    if not formed:
        report.claims.append(Claim(TRAVEL, "not measured", "no run formed", "no run formed"))
        return
    ratios = [r.total_ratio for r in formed]
    robots = [d for r in formed for d in r.reached_detours()]
    med, worst = float(np.median(ratios)), int(np.argmax(ratios))
    evidence = (
        f"total travelled / total planned length per formed run ({len(ratios)} runs): "
        f"median {med:.3f}, worst {ratios[worst]:.3f} "
        f"({formed[worst].instance}, {formed[worst].assignment})"
    )
    if robots:
        cut = sum(r.detours_cut for r in formed)
        evidence += (
            f"; per robot (travelled / planned length to its final task-point, "
            f"{len(robots)} robots): 95th percentile {_percentile(robots, 95):.3f}, "
            f"largest {max(robots):.3f}"
            + (f" ({cut} runs kept the detours of their first robots only)" if cut else "")
        )
    evidence += f" (threshold for 'slightly': median ≤ {_THRESHOLD_DETOUR:.2f})"
    report.claims.append(
        Claim(
            TRAVEL,
            "holds" if med <= _THRESHOLD_DETOUR else "does not hold",
            evidence,
            f"travelled / planned, median run: {med:.3f} (threshold {_THRESHOLD_DETOUR:.2f}); "
            f"worst run {ratios[worst]:.3f}",
        )
    )


def _claim_bt_steps(
    moment: list[SimulationRecord], report: Report, lost: list[SimulationRecord]
) -> None:
    """(d) BT forms the formation in fewer steps than GL, on every instance where both formed.

    ``lost`` are the moment runs with no result (timed out, failed): named in the
    reason when no scenario has both runs.
    """
    pairs = []
    for runs in _group(moment, lambda r: r.key).values():
        by = {r.assignment: r for r in runs}
        if GL in by and BT in by:
            pairs.append((by[GL], by[BT]))
    if not pairs:
        why = "no scenario with both a GL and a BT run that finished"
        unfinished = [r for r in lost if r.assignment in (GL, BT)]
        if unfinished:
            why += (
                " ("
                + "; ".join(
                    f"{r.instance}, {'GL' if r.assignment == GL else 'BT'}: "
                    f"{'timed out' if r.status == 'timeout' else r.status}"
                    for r in unfinished[:4]
                )
                + ("; ..." if len(unfinished) > 4 else "")
                + ")"
            )
        report.claims.append(Claim(BT_STEPS, "not measured", why, why))
        return
    both = [(g, b) for g, b in pairs if g.formed and b.formed]
    fewer = sum(b.steps < g.steps for g, b in both)
    equal = sum(b.steps == g.steps for g, b in both)
    # one formed, the other did not: the one that formed took fewer steps
    bt_only = sum(b.formed and not g.formed for g, b in pairs)
    gl_only = sum(g.formed and not b.formed for g, b in pairs)
    judged = len(both) + bt_only + gl_only
    shorter_max = sum(b.planned_max <= g.planned_max + 1e-9 for g, b in pairs)
    evidence = (
        f"BT took fewer steps in {fewer}, as many in {equal}, more in "
        f"{len(both) - fewer - equal} of {len(both)} scenarios where both formed"
    )
    ratio = _median([b.steps / g.steps for g, b in both if g.steps])
    if both:
        evidence += (
            f" (median steps GL {_median([g.steps for g, _ in both]):.4g}, BT "
            f"{_median([b.steps for _, b in both]):.4g}"
            + (f"; median BT / GL {ratio:.3f}" if ratio is not None else "")
            + ")"
        )
    if bt_only or gl_only:
        evidence += (
            f"; only BT formed in {bt_only} scenarios (counted as fewer), only GL in "
            f"{gl_only} (counted as more)"
        )
    if judged < len(pairs):
        evidence += f"; {len(pairs) - judged} scenarios where both stalled are left out"
    evidence += (
        f"; its longest planned path is no longer than GL's in {shorter_max} of {len(pairs)}"
    )
    wins = fewer + bt_only
    verdict = (
        "not measured"
        if not judged
        else "holds"
        if wins == judged
        else "partly holds"
        if wins
        else "does not hold"
    )
    report.claims.append(
        Claim(
            BT_STEPS,
            verdict,
            evidence,
            f"BT fewer steps in {wins} of {judged} scenarios"
            + (f"; median BT / GL steps {ratio:.3f}" if ratio is not None else ""),
        )
    )


def _note_exchanges(moment: list[SimulationRecord], report: Report) -> None:
    """A line per assignment: its max and sum after exchanges beside the planned ones."""
    for method, label in ((GL, "GL (linear)"), (BT, "BT (bottleneck-linear)")):
        runs = [r for r in moment if r.assignment == method and r.planned_max_before is not None]
        swapped = [r for r in runs if r.exchanges]
        if not runs:
            continue
        if not swapped:
            report.notes.append(
                f"{label}: no exchange of task-points in its {len(runs)} runs: "
                "the assignment driven is the one planned."
            )
            continue
        dmax = [
            r.planned_max_after / r.planned_max_before - 1 for r in swapped if r.planned_max_before
        ]
        dsum = [
            r.planned_sum_after / r.planned_sum_before - 1 for r in swapped if r.planned_sum_before
        ]
        line = (
            f"{label}: task-points exchanged in {len(swapped)} of {len(runs)} runs "
            f"({_total(swapped, 'exchanges')} exchanges); there the "
            "assignment's longest path, planned → after exchanges: "
        )
        if dmax:
            line += (
                f"median change {100 * _median(dmax):+.1f} %, largest "
                f"{100 * max(dmax):+.1f} %, longer in {sum(d > 1e-12 for d in dmax)}"
            )
        if dsum:
            line += (
                f"; its sum: median change {100 * _median(dsum):+.1f} %, largest "
                f"{100 * max(dsum):+.1f} %"
            )
        shown = swapped[:5]
        line += (
            "; "
            + "; ".join(
                f"{r.instance}: max {_fmt(r.planned_max_before)} → {_fmt(r.planned_max_after)}, "
                f"sum {_fmt(r.planned_sum_before)} → {_fmt(r.planned_sum_after)}"
                for r in shown
            )
            + ("; ..." if len(swapped) > len(shown) else "")
            + f" ({LENGTH})"
        )
        report.notes.append(line)
