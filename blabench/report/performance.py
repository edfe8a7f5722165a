"""Times and memory of every cell, and the scaling exponents fitted over a suite's sizes."""

from __future__ import annotations

import math

import numpy as np

from blabench.records import CellRecord, PathsRecord
from blabench.report import model
from blabench.report.model import (
    _MD_ROWS,
    Figure,
    Report,
    Table,
    _fmt,
    _group,
    _median_iqr,
    _natural,
    _ok,
)

_SPAN = 4.0  # the least ratio of largest to smallest size an exponent is fitted over
_TIME_PHASES = {
    "paths": (
        ("total", "whole PCM"),
        ("visibility", "visibility graph"),
        ("prepare", "set-up"),
        ("search", "search"),
    ),
    "assign": (
        ("total", "whole"),
        ("prepare", "checks"),
        ("solve", "solve"),
        ("certificate", "certificate"),
    ),
}


def _runtimes(records: list[CellRecord], report: Report, plt) -> None:
    # the latest run's way of running: side by side, cells time slower than one at a time
    ran = f"; cells ran {' or '.join(report.executions)}" if report.executions else ""
    spread = (
        "Milliseconds: the median (interquartile range) of the timed repeats; a single "
        "repeat has no range"
    )
    titles = {
        "paths": "Path methods: time of the whole PCM and its parts (ms)",
        "assign": "Assignment methods: time (ms)",
    }
    notes = {
        "paths": "; the whole PCM is the visibility graph a method builds, its set-up and "
        "its search (a peer builds its own structures, under set-up); the median "
        "of a sum is not the sum of the medians",
        "assign": "; whole: the checks of the matrix, the solve and the certificate",
    }
    timed: dict[str, tuple[Table, bool]] = {}  # kind: its table, whether it fitted exponents
    for kind in ("paths", "assign"):
        rows = _ok(records, kind)
        if not rows:
            continue
        table = Table(
            titles[kind],
            ["instance", "method", "repeats", *(c for _, c in _TIME_PHASES[kind])],
            [
                [r.instance, r.method, str(len(r.samples()))]
                + [_median_iqr(r.samples(ph)) for ph, _ in _TIME_PHASES[kind]]
                for r in rows
            ],
            fold=True,
        )
        report.tables.append(table)
        # scaling: the search of a path method (its graph is the same for all), an
        # assignment's whole time
        import pandas as pd

        sizes = pd.DataFrame(
            {
                "method": [r.method for r in rows],
                "m": [r.m for r in rows],
                "n": [r.n for r in rows],
                "t": [
                    float(
                        np.median(r.samples("search" if kind == "paths" else "total") or [np.nan])
                    )
                    for r in rows
                ],
            }
        )
        fitted = _scaling(sizes, kind, "m", "n", "m (robots)", report, plt)
        if kind == "paths":  # an assignment sees only the m x m matrix, not the object
            fitted |= _scaling(sizes, kind, "n", "m", "n (polygon vertices)", report, plt)
        timed[kind] = (table, fitted)
    _memory(records, report)
    per_phase = _phase_exponents(records, report)
    for kind, (table, fitted) in timed.items():
        table.note = (
            spread
            + notes[kind]
            + (
                f"; exponents (below) are fitted where at least 3 sizes span {_SPAN:g}x with "
                "the other size held"
                if fitted or kind in per_phase
                else ""
            )
            + ran
        )


# Per phase: (what, the phase's seconds or the metric of its memory, its unit).  Memory is
# the peak resident set of the cell's process during the phase less its resident set as
# the phase began (MiB): what the phase added to what the process already held.
_PHASES = {
    "paths": [
        ("time", "total", "whole PCM"),
        ("time", "visibility", "visibility graph"),
        ("time", "prepare", "set-up"),
        ("time", "search", "search"),
        ("memory", "cell", "whole cell"),
        ("memory", "visibility", "visibility graph"),
        ("memory", "prepare", "set-up"),
        ("memory", "search", "search"),
    ],
    "assign": [
        ("time", "total", "whole"),
        ("time", "prepare", "checks"),
        ("time", "solve", "solve"),
        ("time", "certificate", "certificate"),
        ("memory", "cell", "whole cell"),
    ],
}


def _phase_value(r: CellRecord, what: str, phase: str) -> float:
    """A row's median seconds of a phase, or the memory (MiB) the phase added; NaN if none."""
    if what == "time":
        samples = r.samples(phase)
        return float(np.median(samples)) if samples else math.nan
    if phase == "cell":
        if r.peak_rss_mb is None or r.rss_start_mb is None:
            return math.nan
        return float(r.peak_rss_mb - r.rss_start_mb)
    added = r.phase_added_mb.get(phase) if isinstance(r, PathsRecord) else None
    return math.nan if added is None else float(added)


def _fit(values) -> float | None:
    """The least-squares slope of log value on log size over a series of medians by size.

    None unless at least 3 sizes span ``_SPAN`` and every value is positive.
    """
    v = values.dropna()
    if len(v) < 3 or v.index.max() < _SPAN * v.index.min() or (v.values <= 0).any():
        return None
    return float(np.polyfit(np.log(v.index.astype(float)), np.log(v.values), 1)[0])


def _phase_exponents(records: list[CellRecord], report: Report) -> set[str]:
    """Exponents of every phase's time and memory in m, the other size held, per method.

    Returns the kinds of cell that have one.
    """
    import pandas as pd

    fitted = set()
    for kind, phases in _PHASES.items():
        rows = _ok(records, kind)
        table = []
        groups = _group(rows, lambda r: (r.method, r.n))
        for (method, n), grp in sorted(
            groups.items(), key=lambda kv: (_natural(kv[0][0]), kv[0][1])
        ):
            for what, phase, label in phases:
                series = (
                    pd.Series([_phase_value(r, what, phase) for r in grp], index=[r.m for r in grp])
                    .groupby(level=0)
                    .median()
                )
                k = _fit(series)
                if k is not None:
                    sizes = series.dropna()
                    table.append(
                        [
                            method,
                            f"n = {n}",
                            what,
                            label,
                            f"{k:.2f}",
                            str(len(sizes)),
                            f"{int(sizes.index.min())}-{int(sizes.index.max())}",
                        ]
                    )
        if table:
            fitted.add(kind)
            report.tables.append(
                Table(
                    f"Fitted exponents per phase ({kind}): time and memory ~ m^k",
                    ["method", "held", "what", "phase", "k", "sizes", "m"],
                    table,
                    "k: the least-squares slope of log y on log m (no unit), y the median over a "
                    "size's rows of a phase's seconds, or of the memory it added (its process's "
                    "peak resident set during the phase less the resident set as it began, MiB; "
                    "whole cell: loading the instance and any reference PCM included); fitted "
                    f"where at least 3 sizes span {_SPAN:g}x with n held; a phase whose figure "
                    "is 0 at some size (nothing to add) is not fitted",
                    fold=len(table) > _MD_ROWS,
                )
            )
    return fitted


def _memory(records: list[CellRecord], report: Report) -> None:
    """Peak memory of each cell and of each phase of a path method, where the rows have it."""
    rows = [
        r for r in records if r.ok and r.kind in ("paths", "assign") and r.peak_rss_mb is not None
    ]
    if not rows:
        return
    table = []
    for r in sorted(rows, key=lambda r: (_natural(r.instance), r.kind, _natural(r.method))):
        peaks = r.phase_peak_mb if isinstance(r, PathsRecord) else {}
        table.append(
            [
                r.instance,
                r.kind,
                r.method,
                _fmt(r.peak_rss_mb, 4),
                _fmt(r.rss_start_mb, 4),
                *[_fmt(peaks.get(ph), 4) for ph in ("visibility", "prepare", "search")],
            ]
        )
    report.tables.append(
        Table(
            "Peak memory per cell (MiB)",
            [
                "instance",
                "kind",
                "method",
                "cell peak",
                "at start",
                "visibility peak",
                "set-up peak",
                "search peak",
            ],
            table,
            "The peak resident set of the process that ran the cell (a serial run's child "
            "process or a Dask worker, one cell at a time), over the whole cell and over each "
            "phase of a path method (its largest over the repeats), from the kernel's "
            "high-water mark reset as each began (Linux); at start: its resident set as the "
            "cell began (imports, and what the process held).",
            fold=True,
        )
    )


def _scaling(sizes, kind: str, vary: str, hold: str, axis: str, report: Report, plt) -> bool:
    """Fit time ~ vary^k per method on each series of >= 3 sizes at one value of ``hold``.

    Holding the other size fixed keeps, say, the m = 100 point of an m-series from
    mixing instances of 200 and of 1000 vertices.  A series must span ``_SPAN``:
    over less (the paper's m = 23..43), timing noise alone fits exponents from -1 to 2.
    Returns whether any exponent was fitted (and shown).
    """
    fits, curves = [], []
    for held, series in sizes.groupby(hold):
        for method, grp in series.groupby("method"):
            t = grp.groupby(vary)["t"].median()
            slope = _fit(t)
            if slope is None:
                continue
            curves.append((t, f"{method}, {hold} = {held} (~{vary}^{slope:.2f})"))
            fits.append([method, f"{hold} = {held}", f"{slope:.2f}", str(len(t))])
    if not fits:
        return False
    fig, ax = plt.subplots(figsize=(7, 4.5))
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.12, top=0.93)  # legend inside the axes
    for t, label in curves:
        ax.loglog(t.index, t.values, "o-", label=label)
    ax.set_xlabel(axis)
    ax.set_ylabel("seconds")
    ax.set_title(f"{kind}: time against {vary}", y=1.0)  # placed: no search of the tick labels
    ax.legend(fontsize="small")
    report.figures.append(
        Figure(
            f"scaling-{kind}-{vary}",
            f"{kind}: log-log scaling in {vary}",
            model._png(fig, tight=False),
        )
    )
    plt.close(fig)
    report.tables.append(
        Table(
            f"Fitted exponents ({kind}): time ~ {vary}^k",
            ["method", "held", "k", "sizes"],
            fits,
            "k: the least-squares slope of log time on log size (no unit)",
        )
    )
    return True
