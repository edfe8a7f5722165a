"""The motion runs: by shape and layout (a table per controller and a figure), and every run."""

from __future__ import annotations

import numpy as np

from blabench.records import CellRecord, SimulationRecord
from blabench.report import model
from blabench.report.model import (
    LENGTH,
    Figure,
    Report,
    Table,
    _fmt,
    _group,
    _median,
    _median_iqr,
    _ok,
    _pct,
    _percentile,
    _shape_order,
    _total,
)

_COUNTED = ("exchanges", "overrides", "sealed", "steps_aside")


def _motion(records: list[CellRecord], report: Report, plt) -> None:
    sims = _ok(records, "simulate")
    if not sims:
        return
    _motion_by_shape(sims, report, plt)
    rows = [
        [
            r.instance,
            f"{r.assignment}, {r.controller}",
            r.outcome,
            f"{_fmt(r.steps)} ({_fmt(r.free_motion_bound)})",
            _fmt(r.violations),
            _fmt(r.min_clearance, 3),
            _fmt(r.travelled_sum / r.planned_sum if r.planned_sum else None, 4),
            _fmt(r.exchanges),
            _fmt(r.holds),
            _median_iqr(r.samples(), scale=1.0),
        ]
        for r in sims
    ]
    report.tables.append(
        Table(
            "Motion: every run, scored by blabench's own checks",
            [
                "instance",
                "assignment, controller",
                "outcome",
                "steps (free-motion bound)",
                "swept violations",
                f"min clearance ({LENGTH})",
                "travelled/planned",
                "exchanges",
                "robot-steps held back",
                "time (s)",
            ],
            rows,
            "Violations come from the independent swept check of every step (blabench.validate."
            "motion_problems), never from a controller's own word. The free-motion bound is "
            "ceil(longest planned path / SR): the steps the longest path needs with nobody in "
            "the way. travelled/planned: total travelled over total planned length (no unit); "
            "robot-steps held back: by the arrival order; time: seconds, of the one timed run "
            "(the median and interquartile range where a suite times several).",
            fold=True,
        )
    )


def _motion_by_shape(sims: list[SimulationRecord], report: Report, plt) -> None:
    """Per controller: formation rate, detours, steps over the bound and rule counts by shape."""
    plotted: dict[str, dict[tuple[str, str], tuple[float, float | None, float | None]]] = {}
    by_ctrl = _group(sims, lambda r: r.controller)
    for ctrl in sorted(by_ctrl, key=lambda c: (c != "moment", c)):
        rows = []
        plotted[ctrl] = {}
        uncounted = first_robots = False  # which of the table's notes apply
        cells = _group(by_ctrl[ctrl], lambda r: (r.shape, r.layout))
        for (shape, layout), runs in sorted(
            cells.items(), key=lambda kv: (_shape_order(kv[0][0]), kv[0][1])
        ):
            formed = [r for r in runs if r.formed]
            totals = [r.total_ratio for r in formed if r.total_ratio is not None]
            robots = [d for r in formed for d in r.reached_detours()]
            bound = [r.steps_over_bound for r in formed if r.steps_over_bound is not None]
            counted = [r for r in runs if r.exchanges is not None]
            cut = any(r.detours_cut for r in formed)
            uncounted |= not counted
            first_robots |= cut
            rows.append(
                [
                    shape,
                    layout,
                    str(len(runs)),
                    f"{len(formed)} ({_pct(len(formed), len(runs))})",
                    _fmt(_median(totals), 4),
                    _fmt(_percentile(robots, 95), 4) + (" (first robots)" if cut else ""),
                    _fmt(_median(bound), 3),
                    *[str(_total(counted, k)) if counted else "–" for k in _COUNTED],
                ]
            )
            plotted[ctrl][(shape, layout)] = (
                100 * len(formed) / len(runs),
                _median(totals),
                _median(bound),
            )
        report.tables.append(
            Table(
                f"Motion by shape and layout ({ctrl})",
                [
                    "shape",
                    "layout",
                    "runs",
                    "formed",
                    "travelled/planned (median run total)",
                    "detour p95 (per robot)",
                    "steps / free-motion bound (median)",
                    *_COUNTED,
                ],
                rows,
                "Over the formed runs: travelled/planned is each run's total travelled over "
                "its total planned length; the detour is a robot's travelled over planned length "
                "to its final task-point (95th percentile over the robots that reached it); the "
                "bound is ceil(longest planned path / SR); all three are ratios (no unit). "
                "exchanges: task-points swapped by "
                "mutual waiters, a robot in the way, a hold-up or a deadlock; overrides: cycles "
                "of waits broken "
                "(nearest its goal first); sealed: routes blocked by standing robots with no way "
                "round; steps_aside: robots that made room for one sealed in by standing "
                "robots (off their points, or deeper in a row) or behind a yielder that "
                "could not step off."
                + (" A dash: not recorded by older rows." if uncounted else "")
                + (
                    " (first robots): some rows kept the detours of their first robots only."
                    if first_robots
                    else ""
                ),
            )
        )
    _motion_figure(plotted, report, plt)


def _motion_figure(plotted, report: Report, plt) -> None:
    """Per shape, bars per controller and layout: formation rate, travelled/planned, steps/bound."""
    shapes = sorted({s for cells in plotted.values() for s, _ in cells}, key=_shape_order)
    series = [
        (ctrl, layout) for ctrl in plotted for layout in sorted({lay for _, lay in plotted[ctrl]})
    ]
    if not shapes or not series:
        return
    panels = (
        ("formed (% of runs)", 0, None),
        ("travelled / planned\n(median run, formed)", 1, 1.0),
        ("steps / free-motion bound\n(median, formed)", 2, 1.0),
    )
    fig, axes = plt.subplots(
        len(panels),
        1,
        figsize=(max(7.0, 0.9 * len(shapes) + 2), 8.0),
        sharex=True,
        layout="constrained",
    )
    width = 0.8 / len(series)
    x = np.arange(len(shapes))
    drawn: dict[int, list[float]] = {}
    for k, (ctrl, layout) in enumerate(series):
        at = x - 0.4 + width * (k + 0.5)
        for ax, (_, index, _) in zip(axes, panels, strict=True):
            values = [plotted[ctrl].get((s, layout), (None,) * 3)[index] for s in shapes]
            values = [np.nan if v is None else v for v in values]
            drawn.setdefault(index, []).extend(v for v in values if not np.isnan(v))
            ax.bar(at, values, width, label=f"{ctrl}, {layout}")
    for ax, (label, index, line) in zip(axes, panels, strict=True):
        ax.set_ylabel(label, fontsize="small")
        if line is not None:  # a ratio: >= 1 by construction, its differences near 1 shown
            ax.axhline(line, color="grey", lw=0.8)
            if drawn.get(index):
                low, high = min(drawn[index]), max(drawn[index])
                pad = max(0.02, 0.08 * (high - low))
                ax.set_ylim(min(line, low) - pad, high + pad)
    axes[0].set_ylim(0, 105)
    axes[-1].set_xticks(x, shapes)
    fig.suptitle("Motion by shape: formation rate, travelled over planned, steps over the bound")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, fontsize="small", ncol=min(len(series), 4), loc="outside lower center"
    )
    report.figures.append(
        Figure(
            "motion-by-shape",
            "Motion by shape and layout: the share of runs that formed, the median over the "
            "formed runs of total travelled over total planned length, and of steps over the "
            "free-motion bound, per controller and layout",
            model._png(fig),
        )
    )
    plt.close(fig)
