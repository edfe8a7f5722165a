"""Results against a reference: assignments against the certified optimum of their objective.

Each assignment method is judged by the objective its class declares; each path method's
PCM is compared with the reference PCM entry by entry.
"""

from __future__ import annotations

from blabench.records import AssignRecord, CellRecord
from blabench.report.model import (
    BT,
    GL,
    LENGTH,
    Report,
    Table,
    _change,
    _fmt,
    _group,
    _natural,
    _ok,
)

# What each declared objective is judged on: (the part, the objectives whose certified
# rows give its optimum) in order; a method with another objective (None) is not judged.
_Z_STAR = ("max", "max-then-sum")  # a certificate of either proves z*, the least max
_JUDGED_ON: dict[str, list[tuple[str, tuple[str, ...]]]] = {
    "sum": [("sum", ("sum",))],
    "max": [("max", _Z_STAR)],
    "max-then-sum": [("max", _Z_STAR), ("sum", ("max-then-sum",))],
    "lexicographic": [("max", _Z_STAR)],
}
_COMPARED = {  # what of the best other certified row of the objective a row is compared with
    "sum": "least total",
    "max": "z*",
    "max-then-sum": "z*, then least total",
    "lexicographic": "z* (the rest: no certificate)",
}
_OWN = "certified by its own certificate"
_NO_OPTIMUM = "no certified optimum"
_NOT_JUDGED = "not judged: no objective declared"


def _judge(r: AssignRecord, same: list[AssignRecord]) -> tuple[str, float | None]:
    """An assignment row against the best other certified rows of its objective (one instance).

    Not against itself: either another certified method does better (one certificate
    is wrong: "off by"), or the row is the only one certified, optimal by its own
    certificate, which is not a measurement.  ``max-then-sum`` is judged on the max
    first, then on the sum among the rows that minimise it.

    Returns
    -------
    (str, float or None)
        The result, and the gap (got - optimum, a length) where it is "off by" one.
    """
    if r.objective not in _JUDGED_ON:
        return _NOT_JUDGED, None
    others = [o for o in same if o is not r and o.certified]
    compared = False
    for part, objectives in _JUDGED_ON[r.objective]:
        pool = [o for o in others if o.objective in objectives]
        if not pool:
            continue
        compared = True
        best = min(pool, key=lambda o: (o.max_cost, o.sum_cost))
        got, target = (r.max_cost, best.max_cost) if part == "max" else (r.sum_cost, best.sum_cost)
        if abs(got - target) > 1e-9 * max(1.0, abs(target)):
            return f"off by {got - target:.3g}", got - target
    if compared:
        return "optimal", None
    return (_OWN if r.certified else _NO_OPTIMUM), None


def _optimality(records: list[CellRecord], report: Report) -> None:
    """Every assignment method against the certified optimum of the objective it declares."""
    assign = _ok(records, "assign")
    if not assign:
        return
    rows, verdicts = [], []
    for same in _group(assign, lambda r: r.key).values():
        for r in sorted(same, key=lambda r: _natural(r.method)):
            verdict, gap = _judge(r, same)
            verdicts.append((r, verdict, gap))
            extra = ""
            if r.objective == "lexicographic" and r.sorted_costs:
                extra = " (sorted costs: " + ", ".join(_fmt(x, 3) for x in r.sorted_costs[:3])
                extra += ", ...)"
            rows.append(
                [
                    r.instance,
                    r.method,
                    r.objective or "–",
                    _fmt(r.max_cost),
                    _fmt(r.sum_cost),
                    _COMPARED.get(r.objective, "–"),
                    verdict + extra,
                    "yes" if r.certified else "–",
                ]
            )
    report.tables.append(_optimality_summary(verdicts))
    report.tables.append(
        Table(
            OPTIMALITY,
            [
                "instance",
                "method",
                "objective",
                f"longest path ({LENGTH})",
                f"total ({LENGTH})",
                "compared with",
                "result",
                "certificate checked",
            ],
            rows,
            "objective: what the method's class declares it minimises (sum, max, "
            "max-then-sum, lexicographic)"
            + ("; –: none declared, not judged" if any(r.objective is None for r in assign) else "")
            + "; certificate checked: yes where the method's certificate was checked and proves "
            "it optimal for its objective"
            + ". Each row is compared with the best other certified row of its objective on "
            "that instance: its least total, or z* (the least longest path, proved by a "
            "certified max or max-then-sum method), then the least total at z*"
            + (
                "; a negative gap beats a certified optimum (a certificate is wrong)"
                if any(gap is not None and gap < 0 for _, _, gap in verdicts)
                else ""
            )
            + ".",
            fold=True,
        )
    )
    _bt_against_gl(assign, report)


OPTIMALITY = "Optimality: every assignment method against the certified optimum of its objective"


def _optimality_summary(verdicts: list[tuple[AssignRecord, str, float | None]]) -> Table:
    """Per method: its objective and how many instances it met the optimum of it on.

    The columns count the per-instance results by the same words: ``optimal``,
    ``certified by its own certificate``, ``off`` (by a gap), ``no certified optimum``,
    and, only where some method declares no objective, ``not judged``.
    """
    undeclared = any(r.objective not in _JUDGED_ON for r, _, _ in verdicts)
    rows = []
    for method, got in sorted(
        _group(verdicts, lambda v: v[0].method).items(), key=lambda kv: _natural(kv[0])
    ):
        results = [v for _, v, _ in got]
        off = [gap for _, _, gap in got if gap is not None]
        rows.append(
            [
                method,
                got[0][0].objective or "–",
                str(len(results)),
                str(results.count("optimal")),
                str(results.count(_OWN)),
                str(len(off)),
                str(results.count(_NO_OPTIMUM)),
                *([str(results.count(_NOT_JUDGED))] if undeclared else []),
                _fmt(max(off, key=abs), 3) if off else "–",
            ]
        )
    return Table(
        "Assignment methods: optimal for their declared objective",
        [
            "method",
            "objective",
            "instances",
            "optimal",
            _OWN,
            "off",
            _NO_OPTIMUM,
            *(["not judged"] if undeclared else []),
            f"largest gap ({LENGTH})",
        ],
        rows,
        "Instances by the result of the per-instance table below. optimal: equal (to 1e-9, "
        "relative) to the best other certified method of the same objective; certified by its "
        "own certificate: no other certified method of its objective to compare with (not a "
        "measurement); off: a gap either way (the per-instance table says which); no certified "
        "optimum: neither the method's own certificate nor another method's of its "
        "objective was checked"
        + ("; not judged: the method declares no objective" if undeclared else "")
        + ".",
    )


def _bt_against_gl(assign: list[AssignRecord], report: Report) -> None:
    """What BT buys over GL on each instance (the paper's two methods)."""
    gains = []
    for same in _group(assign, lambda r: r.key).values():
        by = {r.method: r for r in same}
        if GL in by and BT in by:
            g, b = by[GL], by[BT]
            gains.append(
                [
                    g.instance,
                    _fmt(g.max_cost),
                    _fmt(b.max_cost),
                    _change(b.max_cost, g.max_cost),
                    _fmt(g.sum_cost),
                    _fmt(b.sum_cost),
                    _change(b.sum_cost, g.sum_cost),
                ]
            )
    if gains:
        report.tables.append(
            Table(
                "BT against GL on the planned paths",
                [
                    "instance",
                    "GL longest",
                    "BT longest",
                    "longest: change",
                    "GL total",
                    "BT total",
                    "total: change",
                ],
                gains,
                f"Longest and total planned path of the assignment, in {LENGTH}; change: BT's "
                "relative to GL's, in %.",
            )
        )


def _pcm_errors(records: list[CellRecord], report: Report) -> None:
    """Every path method's PCM against the reference's: per method, then entry by entry."""
    paths = _ok(records, "paths")
    if not paths:
        return
    summary = []
    for method, rows in sorted(
        _group(paths, lambda r: r.method).items(), key=lambda kv: _natural(kv[0])
    ):
        summary.append(
            [
                method,
                str(len(rows)),
                _fmt(max(r.max_abs_error for r in rows), 3),
                f"{sum(r.wrong_entries for r in rows)} / {sum(r.entries for r in rows)}"
                + (" (the reference: equal by construction)" if rows[0].is_reference else ""),
            ]
        )
    report.tables.append(
        Table(
            "Path cost matrices against the reference, per method",
            ["method", "instances", f"largest |error| ({LENGTH})", "entries too long"],
            summary,
            "largest |error|: the largest difference from the reference PCM's entry over "
            "the method's instances; entries too long: more than 1e-9 longer.",
        )
    )
    report.tables.append(
        Table(
            "Path cost matrices against the reference",
            ["instance", "method", f"max |error| ({LENGTH})", "entries too long"],
            [
                [
                    r.instance,
                    r.method,
                    _fmt(r.max_abs_error, 3),
                    f"{r.wrong_entries} / {r.entries}"
                    + (" (the reference: equal by construction)" if r.is_reference else ""),
                ]
                for r in paths
            ],
            "max |error|: the largest difference from the reference PCM's entry.",
            fold=True,
        )
    )
