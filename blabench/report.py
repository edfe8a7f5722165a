"""Reports of a results folder: ``report.md`` and a self-contained ``report.html``.

Everything is computed from the store (and the instance and trajectory files the
runner keeps beside it), so ``blabench report DIR`` rebuilds the same report.  The
store's rows are read as typed records (:mod:`blabench.records`).  Each of the
paper's claims is stated with the measured figure and a verdict, first in a summary
(claim, verdict, numbers), then with its full evidence; per-instance and per-run
tables are folded (HTML) or cut short with the whole table as a CSV beside the report
(Markdown).  Assignment methods are judged by the objective each declares, not by
their names.
"""

from __future__ import annotations

import base64
import csv
import io
import math
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blabench.instance import load_instance, write_atomic
from blabench.records import (
    AssignRecord,
    CellRecord,
    PathsRecord,
    SimulationRecord,
    record_of,
)
from blabench.store import STORE_NAME, Store, instance_file, read_trajectory, subfolder

__all__ = ["build_report", "build_benchmark_report", "Claim"]

TEMPLATES = Path(__file__).with_name("templates")
# The paper's two assignment methods, compared by name in its claims (and only there).
GL, BT = "linear", "bottleneck-linear"
LENGTH = "length units"  # the instance's own unit of length (docs/instance-format.rst)
_MD_ROWS = 12  # a folded table's rows shown in Markdown; the whole table is a CSV


@dataclass
class Claim:
    """One claim of the paper with what was measured.

    ``figure`` is the few numbers the verdict rests on (the summary's column);
    ``evidence`` the whole account.
    """

    claim: str
    verdict: str  # "holds", "partly holds", "does not hold", "not measured"
    evidence: str
    figure: str = ""


@dataclass
class Figure:
    """A matplotlib figure kept as PNG bytes (inlined in HTML, a file for Markdown)."""

    name: str
    caption: str
    png: bytes

    @property
    def data_uri(self) -> str:
        """The PNG as a data: URI."""
        return "data:image/png;base64," + base64.b64encode(self.png).decode()


@dataclass
class Table:
    """A table: a title, column names and rows of strings.

    A ``fold`` table is detail (a row per instance or run): folded in HTML, cut to
    its first rows in Markdown, and written whole to ``csv`` beside the report.
    """

    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""
    fold: bool = False
    csv: str = ""  # the CSV's path relative to the report (set when written)
    md_rows: int = _MD_ROWS  # of a fold table, the rows Markdown shows (0: the link only)

    @property
    def shown(self) -> list[list[str]]:
        """The rows the Markdown report shows."""
        return self.rows[: self.md_rows] if self.fold else self.rows


@dataclass
class Report:
    """What the templates render."""

    suite: str
    cells: int
    status_counts: dict[str, int]
    claims: list[Claim] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # lines under the claims: not claims
    scenarios: list[dict[str, Any]] = field(default_factory=list)
    scenarios_left_out: str = ""  # why some instances have no scenario section
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    failures: list[list[str]] = field(default_factory=list)
    environment: dict[str, str] = field(default_factory=dict)  # of the latest run shown
    executions: list[str] = field(default_factory=list)  # how the runs shown ran their cells
    availability: list[list[str]] = field(default_factory=list)


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _png(fig, tight: bool = True) -> bytes:
    """The figure as PNG bytes; ``tight=False`` for a figure laid out already (one draw less)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight" if tight else None)
    return buf.getvalue()


def _ok(records: Iterable[CellRecord], kind: str) -> list:
    """The records of a kind whose cell produced a result."""
    return [r for r in records if r.kind == kind and r.ok]


def _group(items: Iterable, key: Callable) -> dict:
    """Items by ``key(item)``, in the order keys first appear."""
    out: dict = {}
    for item in items:
        out.setdefault(key(item), []).append(item)
    return out


def _natural(text: Any) -> list:
    """Sort key of names with numbers in them: m100 after m23, not before."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", str(text))]


# ----------------------------------------------------------------------------- sections


_NAME_SHAPE = re.compile(r"([A-Za-z]+)-m\d+")


def _instance_facts(folder: Path, keys) -> dict[str, tuple[str, str, float | None]]:
    """Each instance key's (shape, layout, delta_theta), from the kept instance file.

    The shape and layout come from the instance's ``meta`` (the generator's record),
    else from its name (``hook-m23-s1``, a ``-side`` suffix or ``layout=side`` in the
    brackets of a generated name); delta_theta from its params, None when the file
    cannot be read.
    """
    facts = {}
    for key in keys:
        name = key.rpartition("@")[0] or key
        shape = layout = None
        delta = None
        try:
            inst = load_instance(instance_file(folder, key))
        except Exception:  # noqa: BLE001 - a lost file loses its delta_theta, no more
            inst = None
        if inst is not None:
            delta = float(inst.params.delta_theta)
            meta = inst.meta if isinstance(inst.meta, dict) else {}
            if isinstance(meta.get("shape"), str):
                shape = meta["shape"]
            opts = meta.get("options")
            if isinstance(opts, dict) and isinstance(opts.get("layout"), str):
                layout = opts["layout"]
        if shape is None:
            found = _NAME_SHAPE.match(name)
            shape = found.group(1) if found else "other"
        if layout is None:
            layout = (
                "side"
                if name.endswith("-side") or re.search(r"\[[^]]*\blayout=side\b", name)
                else "around"
            )
        facts[key] = (shape, layout, delta)
    return facts


def _shape_order(shape: str) -> tuple[int, str]:
    from blabench.generator import SHAPES

    names = list(SHAPES)
    return (names.index(shape) if shape in names else len(names), shape)


def _percentile(values, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def _moment(records: Iterable[SimulationRecord]) -> list[SimulationRecord]:
    """The runs of the paper's controller (the others are shown beside the claims)."""
    return [r for r in records if r.controller == "moment"]


def _scenario_figures(folder: Path, records: list[CellRecord], report: Report, plt) -> None:
    sims = _moment(_ok(records, "simulate"))
    by_key = _group(sims, lambda r: r.key)
    for key in _scenario_keys(sims, report):
        runs = {r.assignment: r for r in by_key[key]}
        shown = runs[GL].instance
        try:
            inst = load_instance(instance_file(folder, key))
            trajectories = {
                name: read_trajectory(folder, key, runs[name].method, inst.m) for name in (GL, BT)
            }
        except Exception as exc:  # noqa: BLE001 - a damaged file loses its figure, no more
            report.failures.append(
                [
                    shown,
                    "simulate",
                    f"{GL}, {BT}",
                    "no figure",
                    f"a file of the results folder cannot be read: {exc}",
                ]
            )
            continue
        panels = [
            (f"GL ({GL})", runs[GL], trajectories[GL]),
            (f"BT ({BT})", runs[BT], trajectories[BT]),
        ]
        report.figures.append(
            Figure(
                f"trajectories-{key.rpartition('@')[2]}",
                f"{shown}: the trajectories of GL and BT",
                _png(_pair_figure(inst, panels, plt)),
            )
        )
        plt.close("all")
        report.scenarios.append(
            {
                "instance": shown,
                "figure": report.figures[-1],
                "summary": [
                    [
                        label.split()[0],
                        r.outcome,
                        _fmt(r.steps),
                        _fmt(r.planned_max),
                        _fmt(r.planned_sum),
                        _fmt(r.travelled_max),
                        _fmt(r.travelled_sum),
                    ]
                    for label, r, _ in panels
                ],
                "tasks": Table(
                    f"Task-points of each robot under GL and BT ({shown})",
                    ["robot", "GL", "BT"],
                    [
                        [str(i), str(int(g)), str(int(b))]
                        for i, (g, b) in enumerate(
                            zip(trajectories[GL][1], trajectories[BT][1], strict=True)
                        )
                    ],
                    fold=True,
                    md_rows=0,
                ),
            }
        )


_SCENARIO_COLUMNS = [
    "",
    "outcome",
    "steps",
    f"longest planned path ({LENGTH})",
    f"planned total ({LENGTH})",
    f"longest travelled ({LENGTH})",
    f"travelled total ({LENGTH})",
]


def _pair_figure(inst, panels, plt):
    """Two runs side by side, sized to the instance's shape (no band between title and axes).

    One legend for both, under them.
    """
    from blabench.plotting import draw_simulation, simulation_legend_handles

    pts = np.vstack([inst.object, inst.robots[:, :2], inst.tasks[:, :2]])
    span = np.ptp(pts, axis=0) + 4 * inst.params.DR
    aspect = float(np.clip(span[1] / max(span[0], 1e-9), 0.3, 2.5))
    width = 5.6  # inches a panel
    fig, axes = plt.subplots(1, 2, figsize=(2 * width, width * aspect + 1.1), layout="constrained")
    for ax, (label, r, (poses, task_of)) in zip(axes, panels, strict=True):
        draw_simulation(inst, _SimView(poses, task_of, r), ax)
        ax.set_title(f"{label}: {r.outcome} in {r.steps} steps", fontsize="medium")
        ax.set_xlabel(f"x ({LENGTH})")
    axes[0].set_ylabel(f"y ({LENGTH})")
    fig.legend(
        handles=simulation_legend_handles(any(r.stalled_robots for _, r, _ in panels)),
        loc="outside lower center",
        ncol=6,
        fontsize="small",
    )
    return fig


_MOST_SCENARIOS = 24  # a scenario section per instance up to here; past it, a choice


def _scenario_keys(sims: list[SimulationRecord], report: Report) -> list[str]:
    """The instances that get a scenario section (GL and BT trajectories side by side).

    All of them up to :data:`_MOST_SCENARIOS`; past it (the motion suite has 288), the
    instances where a moment run did not form first, then the rest, taking the shapes
    and layouts in turn, so that the figures do not all show one shape.
    """
    moment = _moment(sims)
    keys = sorted(
        (
            key
            for key, grp in _group(moment, lambda r: r.key).items()
            if {GL, BT} <= {r.assignment for r in grp}
        ),
        key=_natural,
    )
    if len(keys) <= _MOST_SCENARIOS:
        return keys
    failed = {r.key for r in moment if not r.formed}
    group_of = {r.key: (r.shape, r.layout) for r in sims}

    def round_robin(pool: list[str]) -> list[str]:
        queues = _group(pool, group_of.__getitem__)
        order = sorted(queues, key=lambda g: (_shape_order(g[0]), g[1]))
        out = []
        while any(queues.values()):
            for g in order:
                if queues[g]:
                    out.append(queues[g].pop(0))
        return out

    chosen = (
        round_robin([k for k in keys if k in failed])
        + round_robin([k for k in keys if k not in failed])
    )[:_MOST_SCENARIOS]
    report.scenarios_left_out = (
        f"{_MOST_SCENARIOS} of {len(keys)} instances are shown as scenarios: those where a "
        f"moment run did not form first ({min(len(failed & set(keys)), _MOST_SCENARIOS)} shown "
        f"of {len(failed & set(keys))}), then one shape and layout after another; every run is "
        "in the tables below."
    )
    return sorted(
        chosen,
        key=lambda k: (k not in failed, _shape_order(group_of[k][0]), group_of[k][1], _natural(k)),
    )


def _shown_names(keys) -> dict[str, str]:
    """How a report names each instance key: its name, with the tag where two names clash."""
    names: dict[str, list[str]] = {}
    for key in keys:
        names.setdefault(key.rpartition("@")[0] or key, []).append(key)
    return {key: (name if len(same) == 1 else key) for name, same in names.items() for key in same}


def _change(new: float, old: float) -> str:
    """``new`` against ``old`` in per cent; a dash where ``old`` is 0 (robots already there)."""
    if old == 0:
        return "+0.0 %" if new == 0 else "–"
    return f"{100 * (new / old - 1):+.1f} %"


@dataclass
class _SimView:
    """Just enough of a Simulation to draw a stored trajectory."""

    poses: np.ndarray
    task_of: np.ndarray
    record: SimulationRecord

    @property
    def m(self) -> int:
        return self.poses.shape[1]

    @property
    def stalled(self) -> dict:
        return dict.fromkeys(self.record.stalled_robots, "stalled")

    @property
    def status(self) -> str:
        return self.record.outcome

    @property
    def steps(self) -> int:
        return self.record.steps


def _claims(records: list[CellRecord], report: Report) -> None:
    sims = _ok(records, "simulate")
    moment = _moment(sims)
    lost = [r for r in records if r.kind == "simulate" and not r.ok and r.controller == "moment"]
    if moment or lost:
        others = [r for r in sims if r.controller != "moment"]
        _claim_safety(moment, others, report, dict(_count(r.status for r in lost)))
        _claim_heading(moment, report)
        _claim_travel(moment, report)
        _claim_bt_steps(moment, report)
        _note_exchanges(moment, report)
    paths = _ok(records, "paths")
    if paths:
        _claim_efficiency(paths, report)
        if any(r.method == "two-direction" for r in paths):
            _claim_optimal_paths(paths, report)
        else:
            why = "no two-direction row (the exact method, all cores)"
            report.claims.append(Claim(OPTIMAL_PATHS, "not measured", why, why))


def _count(values: Iterable[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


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


def _median_iqr(samples: list[float], scale: float = 1e3) -> str:
    """Median and interquartile range of samples in milliseconds; one sample, no range.

    ``scale`` 1 prints seconds.
    """
    if not samples:
        return "–"
    ms = scale * np.asarray(samples, dtype=float)
    if len(ms) == 1:
        return _fmt(float(ms[0]), 3)
    q1, med, q3 = np.percentile(ms, [25, 50, 75])
    return f"{_fmt(float(med), 3)} ({_fmt(float(q1), 3)}–{_fmt(float(q3), 3)})"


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


_THRESHOLD_DETOUR = 1.10  # "slightly": the median run's total travelled / total planned


def _pct(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"


def _total(records: Iterable[SimulationRecord], name: str) -> int:
    """The sum of an integer metric over records (a missing one counts 0)."""
    return sum(int(getattr(r, name) or 0) for r in records)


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
            robot, what = sorted(
                r.stall_detail.items(), key=lambda kv: int(kv[0]) if str(kv[0]).isdigit() else 0
            )[0]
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
        + (f"; smallest clearance {min(clear):.3g} {LENGTH}" if clear else "")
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
        total = {k: _total(counted, k) for k in ("exchanges", "overrides", "sealed", "no_route")}
        evidence += (
            f"; the world's rules: {total['exchanges']} exchanges of task-points "
            f"(mutual waiters or a waiter in the way), {total['overrides']} overrides "
            "(cycles of waits broken), "
            f"{total['sealed']} routes sealed by standing robots, {total['no_route']} "
            "robots with no disc route"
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
            "Every formation is achieved safely (no collision, no deadlock or livelock).",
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
    claim = "Each robot arrives with its task-point's heading."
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


TRAVEL = "The travelled paths differ only slightly from the planned optimal ones."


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


def _claim_bt_steps(moment: list[SimulationRecord], report: Report) -> None:
    """(d) BT forms the formation in fewer steps than GL, on every instance where both formed."""
    pairs = []
    for runs in _group(moment, lambda r: r.key).values():
        by = {r.assignment: r for r in runs}
        if GL in by and BT in by:
            pairs.append((by[GL], by[BT]))
    if not pairs:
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
            "BT (bottleneck-linear) forms the formation in fewer steps than GL (linear).",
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
                "own certificate",
            ],
            rows,
            "objective: what the method's class declares it minimises (sum, max, "
            "max-then-sum, lexicographic; – none declared, not judged). Each row is "
            "compared with the best other certified row of its objective on that instance: "
            "its least total, or z* (the least longest path, proved by a certified max or "
            "max-then-sum method), then the least total at z*; a negative gap beats a "
            "certified optimum (a certificate is wrong).",
            fold=True,
        )
    )
    _bt_against_gl(assign, report)


OPTIMALITY = "Optimality: every assignment method against the certified optimum of its objective"


def _optimality_summary(verdicts: list[tuple[AssignRecord, str, float | None]]) -> Table:
    """Per method: its objective and how many instances it met the optimum of it on."""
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
                str(results.count(_NO_OPTIMUM) + results.count(_NOT_JUDGED)),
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
            "own certificate only",
            "off",
            "not judged",
            f"largest gap ({LENGTH})",
        ],
        rows,
        "optimal: equal (to 1e-9, relative) to the best other certified method of the same "
        "objective; own certificate only: no other certified method to compare with; off: "
        "a gap either way (the per-instance table below says which); not judged: no "
        "certified optimum of its objective, or no objective declared.",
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


_COUNTED = ("exchanges", "overrides", "sealed")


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
                "mutual waiters or a waiter in the way; overrides: cycles of waits broken "
                "(nearest its goal first); sealed: routes blocked by standing robots with no way "
                "round. A dash: not recorded by older rows; (first robots): some rows kept the "
                "detours of their first robots only.",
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
            _png(fig),
        )
    )
    plt.close(fig)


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
            f"scaling-{kind}-{vary}", f"{kind}: log-log scaling in {vary}", _png(fig, tight=False)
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


def _records(folder: Path, df) -> list[CellRecord]:
    """The store's rows as typed records, instances in natural order (m23 before m100)."""
    rows = df.to_dict("records")
    keys = sorted({r["instance"] for r in rows}, key=_natural)
    shown = _shown_names(keys)
    facts = _instance_facts(folder, keys)
    records = [record_of(r, facts[r["instance"]], shown[r["instance"]]) for r in rows]
    return sorted(records, key=lambda r: (_natural(r.instance), r.kind, _natural(r.method)))


def build_report(folder: str | Path) -> tuple[Path, Path]:
    """(Re)build ``report.md`` and ``report.html`` of a results folder from its store.

    The Markdown report shows the first rows of each detail table and links the whole
    table, written as a CSV under ``tables/``.

    Returns
    -------
    (Path, Path)
        The Markdown and the HTML report.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    if not os.path.lexists(folder / STORE_NAME):  # (a link or a folder: Store says so)
        from blabench.errors import BlabenchError

        raise BlabenchError(f"{folder}: no results store ({STORE_NAME}) here")
    with Store(folder) as store:
        df = store.frame()
        runs = store.runs()
    records = _records(folder, df)
    suites = sorted({r.suite for r in records}) or ["(empty)"]
    used = sorted({r.run for r in records if r.run is not None} & set(runs))
    report = Report(
        suite=", ".join(suites),
        cells=len(records),
        status_counts=_count(r.status for r in records),
        environment=runs[used[-1]] if used else {},
        executions=sorted({runs[r].get("execution", "") for r in used} - {""}),
    )
    if records:
        _scenario_figures(folder, records, report, plt)
        _claims(records, report)
        _optimality(records, report)
        _pcm_errors(records, report)
        _motion(records, report, plt)
        _runtimes(records, report, plt)
        report.failures += [
            [r.instance, r.kind, r.method, r.status, r.message] for r in records if not r.ok
        ]
    report.availability = _availability()
    fig_dir = subfolder(folder, "figures")
    for f in report.figures:
        write_atomic(fig_dir / f"{f.name}.png", lambda fh, f=f: fh.write(f.png))
    _write_tables(folder, [*report.tables, *(s["tasks"] for s in report.scenarios)])
    md, html = (
        write_atomic(folder / name, _render(name, r=report, scenario_columns=_SCENARIO_COLUMNS))
        for name in ("report.md", "report.html")
    )
    return md, html


def _availability() -> list[list[str]]:
    """Every registered solver: family, name, whether it runs here, what it is or why not."""
    try:
        import solvers

        return [
            [
                r.family,
                r.name,
                "yes" if r.available else "no",
                (r.summary if r.available else r.reason)
                + (f" (minimises {r.objective})" if r.objective else ""),
            ]
            for r in solvers.available()
        ]
    except Exception as exc:  # noqa: BLE001 - the report must render without solvers too
        return [["?", "?", "no", f"solvers not importable: {exc}"]]


def _write_tables(folder: Path, tables: list[Table]) -> None:
    """Write each detail table whole as ``tables/<slug>.csv`` (the Markdown report links it)."""
    folded = [t for t in tables if t.fold]
    if not folded:
        return
    out = subfolder(folder, "tables")
    used: set[str] = set()
    for t in folded:
        slug = re.sub(r"[^a-z0-9]+", "-", t.title.lower()).strip("-")[:60] or "table"
        name, k = slug, 2
        while name in used:
            name, k = f"{slug}-{k}", k + 1
        used.add(name)
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(t.columns)
        writer.writerows(t.rows)
        write_atomic(out / f"{name}.csv", buf.getvalue())
        t.csv = f"tables/{name}.csv"


class _Markdown(str):
    """Text that is Markdown already (a table row of escaped cells)."""


def _md_text(value: Any) -> str:
    """Any value as plain text in Markdown: no HTML, no table break, no markup, one line."""
    if isinstance(value, _Markdown):
        return value
    text = " ".join(str(value).split())
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"([\\`|\[\]*_])", r"\\\1", text)  # code, cells, links, emphasis


def _render(name: str, **context: Any) -> str:
    """Render template ``name`` (``.md`` or ``.html``), every value escaped for its format.

    HTML autoescapes; in Markdown every printed value goes through :func:`_md_text`
    (``finalize``), and ``cells`` joins a row of escaped values into a table row.
    """
    import jinja2

    html = name.endswith(".html")
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=html,
        finalize=None if html else _md_text,
        trim_blocks=True,
        lstrip_blocks=True,
        undefined=jinja2.StrictUndefined,
    )
    env.filters["cells"] = lambda row: _Markdown(" | ".join(map(_md_text, row)))
    env.filters["link"] = lambda path: _Markdown(f"[{_md_text(path)}]({path})")
    return env.get_template(name + ".j2").render(**context)


# ----------------------------------------------------------------------------- benchmarks


def _benchmark_runs(folder: Path) -> list[dict]:
    """Saved pytest-benchmark runs under ``folder`` (``--benchmark-autosave``), oldest first."""
    import json

    runs = []
    for path in sorted(folder.rglob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        try:  # a file that is not a pytest-benchmark run is passed over, like bad JSON
            marks = data["benchmarks"]
            runs.append(
                {
                    "name": path.stem,
                    "datetime": str(data.get("datetime", "")),
                    "medians": {str(b["fullname"]): float(b["stats"]["median"]) for b in marks},
                    "groups": {str(b["fullname"]): str(b.get("group") or "") for b in marks},
                }
            )
        except (KeyError, TypeError, ValueError, AttributeError):
            continue
    return sorted(runs, key=lambda r: (r["datetime"], r["name"]))


def build_benchmark_report(folder: str | Path, out: str | Path | None = None) -> tuple[Path, Path]:
    """Render the history of saved benchmark runs: a trend per group, latest against previous.

    Parameters
    ----------
    folder : path
        Where pytest-benchmark saved its runs (``.benchmarks/``).
    out : path, optional
        Where to write ``benchmarks.md`` and ``benchmarks.html`` (default: ``folder``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from blabench.errors import BlabenchError

    folder = Path(folder)
    out = Path(out) if out is not None else folder
    runs = _benchmark_runs(folder)
    if not runs:
        raise BlabenchError(
            f"{folder}: no saved pytest-benchmark runs "
            "(run pytest tests/benchmarks --benchmark-enable --benchmark-autosave)"
        )
    names = sorted({n for r in runs for n in r["medians"]})
    groups: dict[str, list[str]] = {}
    for n in names:
        g = next(r["groups"][n] for r in runs if n in r["groups"])
        groups.setdefault(g, []).append(n)
    figures = []
    for g, members in sorted(groups.items()):
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for n in members:
            xs = [k for k, r in enumerate(runs) if n in r["medians"]]
            ax.plot(xs, [runs[k]["medians"][n] for k in xs], "o-", label=n.split("::")[-1])
        ax.set_xticks(range(len(runs)), [r["name"][:4] for r in runs])
        ax.set_ylabel("median s")
        ax.set_yscale("log")
        ax.set_title(g or "(no group)")
        ax.legend(fontsize="x-small")
        figures.append(Figure(f"bench-{len(figures)}", g or "(no group)", _png(fig)))
        plt.close(fig)
    latest, previous = runs[-1], runs[-2] if len(runs) > 1 else None
    rows = []
    for n in names:
        if n not in latest["medians"]:
            continue
        new = latest["medians"][n]
        old = previous["medians"].get(n) if previous else None
        change = f"{100 * (new / old - 1):+.1f} %" if old else "–"
        rows.append([n, _fmt(old, 3), _fmt(new, 3), change])
    table = Table(
        f"Latest run ({latest['name']}) against the previous "
        f"({previous['name'] if previous else 'none'})",
        ["benchmark", "previous median s", "latest median s", "change"],
        rows,
        "Runs on a shared machine swing by ±50 %; compare ratios within one run.",
    )
    out.mkdir(parents=True, exist_ok=True)
    for f in figures:  # the Markdown links them; the HTML inlines them
        write_atomic(out / f"{f.name}.png", lambda fh, f=f: fh.write(f.png))
    md, html = (
        write_atomic(out / name, _render(name, runs=runs, figures=figures, table=table))
        for name in ("benchmarks.md", "benchmarks.html")
    )
    return md, html
