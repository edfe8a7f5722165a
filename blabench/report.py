"""Reports of a results folder: ``report.md`` and a self-contained ``report.html``.

Everything is computed from the store (and the instance and trajectory files the
runner keeps beside it), so ``blabench report DIR`` rebuilds the same report.
Each of the paper's claims is stated with the measured figure and a verdict.
"""

from __future__ import annotations

import base64
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blabench.instance import load_instance, write_atomic
from blabench.store import STORE_NAME, Store, instance_file, read_trajectory, subfolder

__all__ = ["build_report", "build_benchmark_report", "Claim"]

TEMPLATES = Path(__file__).with_name("templates")
GL, BT = "linear", "bottleneck-linear"


@dataclass
class Claim:
    """One claim of the paper with what was measured."""

    claim: str
    verdict: str  # "holds", "does not hold", "not measured"
    evidence: str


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
    """A table: a title, column names and rows of strings."""

    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""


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


def _rows(df, kind):
    return df[(df["kind"] == kind) & (df["status"] == "ok")]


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


def _controller(method: str) -> str:
    return method.rpartition("+")[2] if "+" in method else "moment"


def _get(m: dict, key: str) -> Any:
    """A metric of a row, None when the row predates it (or it was not measured)."""
    value = m.get(key) if isinstance(m, dict) else None
    return None if isinstance(value, float) and math.isnan(value) else value


def _percentile(values, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def _reached_detours(m: dict) -> list[float]:
    """Per-robot travelled/planned of the robots that reached their point (all, in old rows)."""
    detours = _get(m, "detours") or []
    errors = _get(m, "arrival_heading_errors")
    if errors is not None and len(errors) >= len(detours):  # a row may keep the first robots'
        detours = [d for d, e in zip(detours, errors[: len(detours)], strict=True) if e is not None]
    return [float(d) for d in detours if d is not None]


def _detours_cut(m: dict) -> bool:
    """Whether a row kept the detours of only its first robots (long lists are cut)."""
    detours = _get(m, "detours")
    return detours is not None and isinstance(m.get("m"), int) and len(detours) < m["m"]


def _steps_over_bound(m: dict) -> float | None:
    """Steps to formation over the free-motion bound (formed runs with a bound > 0 only)."""
    bound = _get(m, "free_motion_bound")
    if m.get("status") != "formed" or not bound:
        return None
    return m["steps"] / bound


def _total_ratio(m: dict) -> float | None:
    if m.get("status") != "formed" or not m.get("planned_sum"):
        return None
    return m["travelled_sum"] / m["planned_sum"]


def _scenario_figures(folder: Path, df, report: Report, plt) -> None:
    from blabench.plotting import draw_simulation

    sims = _rows(df, "simulate")
    for key in _scenario_keys(sims, report):
        grp = sims[sims["key"] == key]
        shown = grp["instance"].iloc[0]
        rows = {
            r["method"].split("+")[0]: r
            for _, r in grp.iterrows()
            if r["method"].endswith("+moment")
        }
        if GL not in rows or BT not in rows:
            continue
        try:
            inst = load_instance(instance_file(folder, key))
            trajectories = {
                name: read_trajectory(folder, key, f"{name}+moment", inst.m) for name in (GL, BT)
            }
        except Exception as exc:  # noqa: BLE001 - a damaged file loses its figure, no more
            report.failures.append(
                [
                    shown,
                    "simulate",
                    "linear, bottleneck-linear",
                    "no figure",
                    f"a file of the results folder cannot be read: {exc}",
                ]
            )
            continue
        fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
        runs = {}
        panels = ((axes[0], GL, "GL (linear)"), (axes[1], BT, "BT (bottleneck-linear)"))
        for ax, name, label in panels:
            poses, task_of = trajectories[name]
            metrics = rows[name]["metrics"]
            draw_simulation(inst, _SimView(poses, task_of, metrics), ax)
            ax.set_title(f"{label}: {metrics['status']} in {metrics['steps']} steps")
            runs[name] = (metrics, task_of)
        fig.suptitle(shown)
        report.figures.append(
            Figure(f"trajectories-{key.rpartition('@')[2]}", f"{shown}: GL and BT", _png(fig))
        )
        plt.close(fig)
        (gl, gl_task), (bt, bt_task) = runs[GL], runs[BT]
        report.scenarios.append(
            {
                "instance": shown,
                "figure": report.figures[-1],
                "summary": [
                    [
                        label,
                        _fmt(m["steps"]),
                        m["status"],
                        _fmt(m["planned_max"]),
                        _fmt(m["planned_sum"]),
                        _fmt(m["travelled_max"]),
                        _fmt(m["travelled_sum"]),
                    ]
                    for label, m in (("GL", gl), ("BT", bt))
                ],
                "tasks": [
                    [str(i), str(int(g)), str(int(b))]
                    for i, (g, b) in enumerate(zip(gl_task, bt_task, strict=True))
                ],
            }
        )


_MOST_SCENARIOS = 24  # a scenario section per instance up to here; past it, a choice


def _scenario_keys(sims, report: Report) -> list[str]:
    """The instances that get a scenario section (GL and BT trajectories side by side).

    All of them up to :data:`_MOST_SCENARIOS`; past it (the motion suite has 288), the
    instances where a moment run did not form first, then the rest, taking the shapes
    and layouts in turn, so that the figures do not all show one shape.
    """
    moment = sims[sims["method"].str.endswith("+moment")]
    both = [
        key
        for key, grp in moment.groupby("key")
        if {GL, BT} <= {m.split("+")[0] for m in grp["method"]}
    ]
    keys = sorted(both)
    if len(keys) <= _MOST_SCENARIOS:
        return keys
    failed = set(moment[[m.get("status") != "formed" for m in moment["metrics"]]]["key"])
    group_of = dict(zip(sims["key"], zip(sims["shape"], sims["layout"], strict=True), strict=True))

    def round_robin(pool: list[str]) -> list[str]:
        queues: dict[tuple, list[str]] = {}
        for key in pool:
            queues.setdefault(group_of[key], []).append(key)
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
        chosen, key=lambda k: (k not in failed, _shape_order(group_of[k][0]), group_of[k][1], k)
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
    metrics: dict

    @property
    def m(self) -> int:
        return self.poses.shape[1]

    @property
    def stalled(self) -> dict:
        return dict.fromkeys(self.metrics.get("stalled_robots", []), "stalled")

    @property
    def status(self) -> str:
        return self.metrics["status"]

    @property
    def steps(self) -> int:
        return self.metrics["steps"]


def _claims(df, report: Report) -> None:
    sims = _rows(df, "simulate")
    moment = sims[sims["method"].str.endswith("+moment")]
    lost = df[
        (df["kind"] == "simulate") & (df["status"] != "ok") & df["method"].str.endswith("+moment")
    ]
    if len(moment) or len(lost):
        others = sims[~sims["method"].str.endswith("+moment")]
        _claim_safety(moment, others, report, lost["status"].value_counts().to_dict())
        _claim_heading(moment, report)
        _claim_travel(moment, report)
        _claim_bt_steps(moment, report)
        _note_exchanges(moment, report)
    paths = _rows(df, "paths")
    if len(paths):
        _claim_efficiency(paths, report)
        if "two-direction" in set(paths["method"]):
            _claim_optimal_paths(paths, report)
        else:
            report.claims.append(
                Claim(
                    OPTIMAL_PATHS,
                    "not measured",
                    "no two-direction row (the exact method, all cores)",
                )
            )


def _claim_optimal_paths(paths, report: Report) -> None:
    """Two-direction's PCM against the reference's, where the reference is another method.

    Against itself (a suite whose ``reference_paths`` is two-direction) it is equal
    by construction: said so, and not counted as a result.
    """
    exact = paths[paths["method"] == "two-direction"]
    refs = [m.get("reference", "") for m in exact["metrics"]]  # "": a row of before
    judged = [
        m
        for m, ref in zip(exact["metrics"], refs, strict=True)
        if not ref.startswith("two-direction")
    ]
    variants = ("two-direction[variant=literal]", "two-direction[variant=paper-order]")
    wrong = {
        v: sum(m["wrong_entries"] for m in paths[paths["method"] == v]["metrics"])
        for v in variants
        if v in set(paths["method"])
    }
    named = sorted({r for r in refs if r}) or ["the suite's reference"]
    if not judged:
        report.claims.append(
            Claim(
                OPTIMAL_PATHS,
                "not measured",
                f"the reference PCM is two-direction's own ({', '.join(named)}): equal to it by "
                "construction, not a result; compare with csgraph-dijkstra (reference_paths)",
            )
        )
        return
    worst = max(m["max_abs_error"] for m in judged)
    report.claims.append(
        Claim(
            OPTIMAL_PATHS,
            "holds" if worst <= 1e-9 else "does not hold",
            f"exact reconstruction: largest difference from the reference PCM ({', '.join(named)}) "
            f"{worst:.3g} over {len(judged)} instances (holds up to 1e-9, rounding)"
            + "".join(f"; {v}: {n} entries too long" for v, n in wrong.items()),
        )
    )


_RIVALS = {"csgraph-dijkstra": "scipy csgraph Dijkstra", "visibility-dijkstra": "networkx Dijkstra"}
_THREADS = {"all": "all cores", 1: "one thread"}
OPTIMAL_PATHS = "The two-direction algorithm always yields the optimal paths."
EFFICIENCY = "The two-direction path algorithm is more efficient than Dijkstra's algorithm."


def _samples(row, phase: str = "total") -> list[float]:
    """The seconds of every timed repeat of a row's ``phase`` (``total``: its whole time).

    A row of before repeats were kept has only its median (``median_s``, ``<phase>_s``).
    """
    times = row["times"] if isinstance(row.get("times"), dict) else {}
    if phase in times:
        return list(times[phase])
    one = row["median_s"] if phase == "total" else row["metrics"].get(f"{phase}_s")
    return [] if one is None or (isinstance(one, float) and math.isnan(one)) else [one]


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


def _natural(text: str) -> list:
    """Sort key of names with numbers in them: m100 after m23, not before."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(text))]


def _claim_efficiency(paths, report: Report) -> None:
    """Two-direction against Dijkstra over the whole PCM (visibility graph + set-up + search).

    Per instance and thread setting, a rival's median time over two-direction's
    (above 1: two-direction is faster), for scipy's compiled Dijkstra and networkx;
    the verdict is judged on the whole PCM, the work a user waits for.  Every graph
    method builds the same visibility graph with the same code, so its time is the
    median over all their repeats at that thread setting: timed in separate cells, a
    busy spell in one would otherwise decide a ratio the search differs in by little.
    """
    from solvers.registry import parse_method

    by: dict[tuple[str, Any], dict[str, Any]] = {}
    for _, r in paths.iterrows():
        name, params = parse_method(r["method"])
        # the exact methods, on all cores or one thread; rows of before the repeats were
        # kept timed the search alone, not the whole PCM
        if not set(params) - {"threads"} and (r.get("times") or {}).get("visibility"):
            by.setdefault((r["instance"], params.get("threads", "all")), {})[name] = r

    def whole_pcm(row, graph_s: float) -> list[float]:
        search = _samples(row, "search")
        prepare = _samples(row, "prepare") or [0.0] * len(search)
        return [graph_s + p + q for p, q in zip(prepare, search, strict=True)]

    found: dict[tuple[str, Any], list[tuple[str, int, int, float, float]]] = {}
    table = []
    for (inst, threads), methods in sorted(
        by.items(), key=lambda kv: (_natural(kv[0][0]), kv[0][1] != "all")
    ):
        td = methods.get("two-direction")
        if td is None or not any(r in methods for r in _RIVALS):
            continue
        graph_s = float(np.median([x for r in methods.values() for x in _samples(r, "visibility")]))
        cells = []
        for rival in _RIVALS:
            if rival not in methods:
                cells += ["–", "–"]
                continue
            full = _ratio(whole_pcm(methods[rival], graph_s), whole_pcm(td, graph_s))
            search = _ratio(_samples(methods[rival], "search"), _samples(td, "search"))
            if not math.isfinite(full):
                cells += ["–", "–"]
                continue
            found.setdefault((rival, threads), []).append(
                (inst, td["metrics"]["m"], td["metrics"]["n"], full, search)
            )
            cells += [_fmt(full, 3), _fmt(search, 3)]
        table.append(
            [inst, str(td["metrics"]["m"]), str(td["metrics"]["n"]), _THREADS[threads], *cells]
        )
    if not found:
        report.claims.append(
            Claim(
                EFFICIENCY,
                "not measured",
                "no instance has two-direction and csgraph-dijkstra or "
                "visibility-dijkstra on the same thread setting (threads=1 or all cores) with "
                "their timed repeats",
            )
        )
        return
    parts, wins, total = [], 0, 0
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
        )
    )


_THRESHOLD_DETOUR = 1.10  # "slightly": the median run's total travelled / total planned


def _pct(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"


def _claim_safety(moment, others, report: Report, lost: dict[str, int]) -> None:
    """(a) Every formation is achieved safely: all formed and no violation of the swept check.

    ``lost`` counts the moment runs with no result by status (timed out, failed): a run
    that did not finish formed nothing, so the claim cannot hold beside one.
    """
    ms = list(moment["metrics"])
    n = len(ms)
    formed = sum(m.get("status") == "formed" for m in ms)
    viol = sum(int(_get(m, "violations") or 0) for m in ms)
    clear = [c for c in (_get(m, "min_clearance") for m in ms) if c is not None]
    robots = sum(int(_get(m, "stalled") or 0) for m in ms if m.get("status") != "formed")
    reasons: dict[str, int] = {}
    for m in ms:
        for reason in sorted(set(_get(m, "stall_reasons") or [])):
            reasons[reason] = reasons.get(reason, 0) + 1
    example = ""
    for (_, r), m in zip(moment.iterrows(), ms, strict=True):
        detail = _get(m, "stall_detail")
        if m.get("status") != "formed" and isinstance(detail, dict) and detail:
            robot, what = sorted(
                detail.items(), key=lambda kv: int(kv[0]) if str(kv[0]).isdigit() else 0
            )[0]
            example = f"; e.g. {r['instance']}, {r['method'].split('+')[0]}: robot {robot} {what}"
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
        + (
            f"; smallest clearance {min(clear):.3g} (a length in the instance's units)"
            if clear
            else ""
        )
    )
    if lost:
        evidence = (
            ", ".join(
                f"{k} {'timed out' if s == 'timeout' else s}" for s, k in sorted(lost.items())
            )
            + f" of {n + sum(lost.values())} runs, with no result; of the others, "
            + evidence
        )
    counted = [m for m in ms if _get(m, "exchanges") is not None]
    if counted:
        total = {
            k: sum(int(_get(m, k) or 0) for m in counted)
            for k in ("exchanges", "overrides", "sealed", "no_route")
        }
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
    holds = sum(int(_get(m, "holds") or 0) for m in ms)
    evidence += f"; robot-steps held back by the arrival order: {holds}"
    for ctrl in sorted({_controller(x) for x in others["method"]}):
        os_ = [
            m
            for x, m in zip(others["method"], others["metrics"], strict=True)
            if _controller(x) == ctrl
        ]
        evidence += (
            f"; {ctrl} beside it: {sum(m.get('status') == 'formed' for m in os_)} of "
            f"{len(os_)} formed, "
            f"{sum(int(_get(m, 'violations') or 0) for m in os_)} violations"
        )
    report.claims.append(
        Claim(
            "Every formation is achieved safely (no collision, no deadlock or livelock).",
            "holds" if formed == n and viol == 0 and not lost else "does not hold",
            evidence,
        )
    )


def _claim_heading(moment, report: Report) -> None:
    """(b) Each robot arrives with its heading: the error when it reached its point, <= delta_theta.

    Judged on ``arrival_heading_errors`` (before any turn in place), against the
    delta_theta of each run's own instance.
    """
    errs: list[float] = []
    within = runs = older = unknown = 0
    deltas: set[float] = set()
    for delta, m in zip(moment["delta_theta"], moment["metrics"], strict=True):
        arrival = _get(m, "arrival_heading_errors")
        if arrival is None:
            older += 1
            continue
        if delta is None or math.isnan(delta):
            unknown += 1
            continue
        got = [float(e) for e in arrival if e is not None]
        runs += 1
        errs += got
        within += sum(e <= delta + 1e-12 for e in got)
        deltas.add(delta)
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
        report.claims.append(
            Claim(
                claim,
                "not measured",
                (
                    "no robot reached its task-point"
                    if runs
                    else "no run recorded the heading on arrival"
                )
                + left,
            )
        )
        return
    bound = (
        f"delta_theta = {min(deltas):.4g} rad"
        if len(deltas) == 1
        else f"its instance's delta_theta ({min(deltas):.4g} to {max(deltas):.4g} rad)"
    )
    finals = [f for f in (_get(m, "max_heading_error") for m in moment["metrics"]) if f is not None]
    turns = sum(int(_get(m, "turn_steps") or 0) for m in moment["metrics"])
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
        Claim(claim, "holds" if within == len(errs) else "does not hold", evidence)
    )


def _claim_travel(moment, report: Report) -> None:
    """(c) Travelled paths differ only slightly from the planned: median run total <= 1.10."""
    ratios, where, robots = [], [], []
    for (_, r), m in zip(moment.iterrows(), moment["metrics"], strict=True):
        ratio = _total_ratio(m)
        if ratio is None:
            continue
        ratios.append(ratio)
        where.append(f"{r['instance']}, {r['method'].split('+')[0]}")
        robots += _reached_detours(m)
    if not ratios:
        report.claims.append(
            Claim(
                "The travelled paths differ only slightly from the planned optimal ones.",
                "not measured",
                "no run formed",
            )
        )
        return
    med, worst = float(np.median(ratios)), int(np.argmax(ratios))
    evidence = (
        f"total travelled / total planned length per formed run ({len(ratios)} runs): "
        f"median {med:.3f}, worst {ratios[worst]:.3f} ({where[worst]})"
    )
    if robots:
        cut = sum(_detours_cut(m) for m in moment["metrics"] if _total_ratio(m) is not None)
        evidence += (
            f"; per robot (travelled / planned length to its final task-point, "
            f"{len(robots)} robots): 95th percentile {_percentile(robots, 95):.3f}, "
            f"largest {max(robots):.3f}"
            + (f" ({cut} runs kept the detours of their first robots only)" if cut else "")
        )
    evidence += f" (threshold for 'slightly': median ≤ {_THRESHOLD_DETOUR:.2f})"
    report.claims.append(
        Claim(
            "The travelled paths differ only slightly from the planned optimal ones.",
            "holds" if med <= _THRESHOLD_DETOUR else "does not hold",
            evidence,
        )
    )


def _claim_bt_steps(moment, report: Report) -> None:
    """(d) BT forms the formation in fewer steps than GL, on every instance where both formed."""
    pairs = []
    for inst_key, grp in moment.groupby("instance"):
        by = {r["method"].split("+")[0]: r["metrics"] for _, r in grp.iterrows()}
        if GL in by and BT in by:
            pairs.append((inst_key, by[GL], by[BT]))
    if not pairs:
        return
    both = [(k, g, b) for k, g, b in pairs if g["status"] == b["status"] == "formed"]
    fewer = sum(b["steps"] < g["steps"] for _, g, b in both)
    equal = sum(b["steps"] == g["steps"] for _, g, b in both)
    # one formed, the other did not: the one that formed took fewer steps
    bt_only = sum(b["status"] == "formed" != g["status"] for _, g, b in pairs)
    gl_only = sum(g["status"] == "formed" != b["status"] for _, g, b in pairs)
    judged = len(both) + bt_only + gl_only
    shorter_max = sum(b["planned_max"] <= g["planned_max"] + 1e-9 for _, g, b in pairs)
    evidence = (
        f"BT took fewer steps in {fewer}, as many in {equal}, more in "
        f"{len(both) - fewer - equal} of {len(both)} scenarios where both formed"
    )
    if both:
        ratio = _median([b["steps"] / g["steps"] for _, g, b in both if g["steps"]])
        evidence += (
            f" (median steps GL {_median([g['steps'] for _, g, _ in both]):.4g}, BT "
            f"{_median([b['steps'] for _, _, b in both]):.4g}"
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
        )
    )


def _note_exchanges(moment, report: Report) -> None:
    """A line per assignment: its max and sum after exchanges beside the planned ones."""
    for method, label in ((GL, "GL (linear)"), (BT, "BT (bottleneck-linear)")):
        # (a boolean mask: an empty list would select no columns, not no rows)
        grp = moment[(moment["method"].str.split("+").str[0] == method).astype(bool)]
        ms = [m for m in grp["metrics"] if _get(m, "planned_max_before") is not None]
        swapped = [
            (r["instance"], m)
            for (_, r), m in zip(grp.iterrows(), grp["metrics"], strict=True)
            if _get(m, "planned_max_before") is not None and (_get(m, "exchanges") or 0)
        ]
        if not ms:
            continue
        if not swapped:
            report.notes.append(
                f"{label}: no exchange of task-points in its {len(ms)} runs: "
                "the assignment driven is the one planned."
            )
            continue
        dmax = [
            m["planned_max_after"] / m["planned_max_before"] - 1
            for _, m in swapped
            if m["planned_max_before"]
        ]
        dsum = [
            m["planned_sum_after"] / m["planned_sum_before"] - 1
            for _, m in swapped
            if m["planned_sum_before"]
        ]
        line = (
            f"{label}: task-points exchanged in {len(swapped)} of {len(ms)} runs "
            f"({sum(int(m['exchanges']) for _, m in swapped)} exchanges); there the "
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
                f"{name}: max {_fmt(m['planned_max_before'])} → {_fmt(m['planned_max_after'])}, "
                f"sum {_fmt(m['planned_sum_before'])} → {_fmt(m['planned_sum_after'])}"
                for name, m in shown
            )
            + ("; ..." if len(swapped) > len(shown) else "")
        )
        report.notes.append(line)


def _optimality(df, report: Report) -> None:
    assign = _rows(df, "assign")
    if not len(assign):
        return
    rows = []
    for inst_key, grp in assign.groupby("instance"):
        by = {r["method"]: r["metrics"] for _, r in grp.iterrows()}
        lsap = (
            by.get("linear", {}).get("sum_cost") if by.get("linear", {}).get("certified") else None
        )
        bl = by.get(BT) if by.get(BT, {}).get("certified") else None
        lex = by.get("elimination", {}).get("sorted_costs")
        for method, m in sorted(by.items()):
            name = method.split("[")[0]
            if name == "linear":
                target, got = lsap, m["sum_cost"]
                what = "sum vs certified LSAP"
            elif name == "bottleneck":
                target, got = bl and bl["max_cost"], m["max_cost"]
                what = "max vs certified z*"
            elif name == "elimination":
                target, got = bl and bl["max_cost"], m["max_cost"]
                what = "max vs certified z*"
            else:
                target, got = bl and bl["sum_cost"], m["sum_cost"]
                what = "sum vs certified bottleneck-linear"
                if bl and m["max_cost"] != bl["max_cost"]:
                    target, got, what = bl["max_cost"], m["max_cost"], "max vs certified z*"
            if method in ("linear", BT):  # the reference itself: against the other rows
                target, got, what, verdict = _reference_verdict(method, m, by)
            elif target is None:
                verdict = "no certified optimum"
            else:
                gap = got - target
                verdict = (
                    "optimal" if abs(gap) <= 1e-9 * max(1.0, abs(target)) else f"off by {gap:.3g}"
                )
            extra = ""
            if name == "elimination" and lex is not None:
                extra = " (lexicographic: " + ", ".join(_fmt(x, 3) for x in lex[:4]) + ", ...)"
            rows.append(
                [
                    inst_key,
                    method,
                    _fmt(m["max_cost"]),
                    _fmt(m["sum_cost"]),
                    what,
                    verdict + extra,
                    "yes" if m["certified"] else "–",
                ]
            )
    report.tables.append(
        Table(
            "Optimality: every assignment method against the certified optimum of its objective",
            ["instance", "method", "max", "sum", "compared", "verdict", "own certificate"],
            rows,
            "max: the longest assigned path; sum: the total; lengths in the instance's units",
        )
    )
    # what BT buys over GL on each instance
    gains = []
    for inst_key, grp in assign.groupby("instance"):
        by = {r["method"]: r["metrics"] for _, r in grp.iterrows()}
        if GL in by and BT in by:
            g, b = by[GL], by[BT]
            gains.append(
                [
                    inst_key,
                    _fmt(g["max_cost"]),
                    _fmt(b["max_cost"]),
                    _change(b["max_cost"], g["max_cost"]),
                    _fmt(g["sum_cost"]),
                    _fmt(b["sum_cost"]),
                    _change(b["sum_cost"], g["sum_cost"]),
                ]
            )
    if gains:
        report.tables.append(
            Table(
                "BT against GL on the planned paths",
                ["instance", "GL max", "BT max", "max change", "GL sum", "BT sum", "sum change"],
                gains,
                "Lengths in the instance's units; change: BT's relative to GL's, in %",
            )
        )


def _reference_verdict(method: str, m: dict, by: dict[str, dict]) -> tuple:
    """The row a column is compared with, against the best other certified row of its objective.

    It cannot be compared with itself: either another certified method does better
    (its certificate is wrong: "off by"), or it is the reference, optimal by the
    certificate checked for it, which is not a measurement.
    """
    same = (
        ("linear",) if method == "linear" else (BT, "bottleneck-linear-mip", "bottleneck-linear-lp")
    )
    key = (
        (lambda r: (r["sum_cost"],))
        if method == "linear"
        else (lambda r: (r["max_cost"], r["sum_cost"]))
    )
    others = [
        r
        for other, r in by.items()
        if other != method and other.split("[")[0] in same and r.get("certified")
    ]
    what = "the reference, against the other certified methods of its objective"
    if others:
        best = min(others, key=key)
        for got, target in zip(key(m), key(best), strict=True):
            if got > target + 1e-9 * max(1.0, abs(target)):
                return target, got, what, f"off by {got - target:.3g}"
    return (
        None,
        None,
        what,
        (
            "the reference: its certificate checked"
            if m.get("certified")
            else "no certified optimum"
        ),
    )


def _pcm_errors(df, report: Report) -> None:
    """Every path method's PCM against the reference's, entry by entry."""
    paths = _rows(df, "paths")
    if not len(paths):
        return
    prow = [
        [
            r["instance"],
            r["method"],
            _fmt(r["metrics"]["max_abs_error"], 3),
            f"{r['metrics']['wrong_entries']} / {r['metrics']['entries']}"
            + (
                " (the reference: equal by construction)"
                if r["method"] == r["metrics"].get("reference")
                else ""
            ),
        ]
        for _, r in paths.iterrows()
    ]
    report.tables.append(
        Table(
            "Path cost matrices against the reference",
            ["instance", "method", "max |error|", "entries too long"],
            prow,
            "max |error|: the largest difference from the "
            "reference PCM's entry, a length in the instance's units",
        )
    )


_COUNTED = ("exchanges", "overrides", "sealed")


def _motion(df, report: Report, plt) -> None:
    sims = _rows(df, "simulate")
    if not len(sims):
        return
    _motion_by_shape(sims, report, plt)
    rows = []
    for _, r in sims.iterrows():
        m = r["metrics"]
        ratio = m["travelled_sum"] / m["planned_sum"] if m["planned_sum"] else float("nan")
        rows.append(
            [
                r["instance"],
                r["method"],
                m["status"],
                _fmt(m["steps"]),
                _fmt(_get(m, "free_motion_bound")),
                str(m["violations"]),
                _fmt(m["min_clearance"], 3),
                _fmt(ratio, 4),
                _fmt(_get(m, "exchanges")),
                str(m["holds"]),
                _median_iqr(_samples(r), scale=1.0),
            ]
        )
    report.tables.append(
        Table(
            "Motion: every run, scored by blabench's own checks",
            [
                "instance",
                "assignment+controller",
                "status",
                "steps",
                "free-motion bound",
                "swept violations",
                "min clearance",
                "travelled/planned",
                "exchanges",
                "held robot-steps",
                "time (s)",
            ],
            rows,
            "Violations come from the independent swept check of every step (blabench.validate."
            "motion_problems), never from a controller's own word. The free-motion bound is "
            "ceil(longest planned path / SR): the steps the longest path needs with nobody in "
            "the way. Steps are simulator steps; the clearance is a length in the instance's "
            "units; travelled/planned is a ratio; time: seconds, of the one timed run (the median "
            "and interquartile range where a suite times several).",
        )
    )


def _motion_by_shape(sims, report: Report, plt) -> None:
    """Per controller: formation rate, detours, steps over the bound and rule counts by shape."""
    by: dict[str, dict[tuple[str, str], list[dict]]] = {}
    for method, shape, layout, m in zip(
        sims["method"], sims["shape"], sims["layout"], sims["metrics"], strict=True
    ):
        by.setdefault(_controller(method), {}).setdefault((shape, layout), []).append(m)
    plotted: dict[str, dict[tuple[str, str], tuple[float, float | None]]] = {}
    for ctrl in sorted(by, key=lambda c: (c != "moment", c)):
        rows = []
        plotted[ctrl] = {}
        for (shape, layout), ms in sorted(
            by[ctrl].items(), key=lambda kv: (_shape_order(kv[0][0]), kv[0][1])
        ):
            formed = sum(m.get("status") == "formed" for m in ms)
            totals = [x for x in map(_total_ratio, ms) if x is not None]
            robots = [d for m in ms if m.get("status") == "formed" for d in _reached_detours(m)]
            bound = [x for x in map(_steps_over_bound, ms) if x is not None]
            counted = [m for m in ms if _get(m, "exchanges") is not None]
            cut = any(_detours_cut(m) for m in ms if m.get("status") == "formed")
            rows.append(
                [
                    shape,
                    layout,
                    str(len(ms)),
                    f"{formed} ({_pct(formed, len(ms))})",
                    _fmt(_median(totals), 4),
                    _fmt(_percentile(robots, 95), 4) + (" (first robots)" if cut else ""),
                    _fmt(_median(bound), 3),
                    *[
                        str(sum(int(_get(m, k) or 0) for m in counted)) if counted else "–"
                        for k in _COUNTED
                    ],
                ]
            )
            plotted[ctrl][(shape, layout)] = (100 * formed / len(ms), _median(bound))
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
                "bound is ceil(longest planned path / SR). exchanges: task-points swapped by "
                "mutual waiters or a waiter in the way; overrides: cycles of waits broken "
                "(nearest its goal first); sealed: routes blocked by standing robots with no way "
                "round. A dash: not recorded by older rows; (first robots): some rows kept the "
                "detours of their first robots only.",
            )
        )
    _motion_figure(plotted, report, plt)


def _motion_figure(plotted, report: Report, plt) -> None:
    """Formation rate and median steps over the free-motion bound per shape, bars per run kind."""
    shapes = sorted({s for cells in plotted.values() for s, _ in cells}, key=_shape_order)
    series = [
        (ctrl, layout) for ctrl in plotted for layout in sorted({lay for _, lay in plotted[ctrl]})
    ]
    if not shapes or not series:
        return
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(max(7.0, 0.9 * len(shapes) + 2), 6.5), sharex=True
    )
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.08, top=0.86, hspace=0.12)
    width = 0.8 / len(series)
    x = np.arange(len(shapes))
    for k, (ctrl, layout) in enumerate(series):
        rate = [plotted[ctrl].get((s, layout), (np.nan, None))[0] for s in shapes]
        over = [plotted[ctrl].get((s, layout), (np.nan, None))[1] for s in shapes]
        over = [np.nan if v is None else v for v in over]
        at = x - 0.4 + width * (k + 0.5)
        top.bar(at, rate, width, label=f"{ctrl}, {layout}")
        bottom.bar(at, over, width, label=f"{ctrl}, {layout}")
    top.set_ylabel("formed (% of runs)")
    top.set_ylim(0, 105)
    fig.suptitle("Motion by shape: formation rate and steps over the free-motion bound", y=0.985)
    handles, labels = top.get_legend_handles_labels()  # above the axes: bars reach 100 %
    fig.legend(
        handles,
        labels,
        fontsize="small",
        ncol=min(len(series), 4),
        loc="upper center",
        bbox_to_anchor=(0.5, 0.94),
    )
    bottom.axhline(1.0, color="grey", lw=0.8)
    bottom.set_ylabel("steps / bound (median, formed)")
    bottom.set_xticks(x, shapes)
    report.figures.append(
        Figure(
            "motion-by-shape",
            "Motion by shape: the share of runs that "
            "formed, and the median steps over the free-motion bound of the "
            "formed runs, per controller and layout",
            _png(fig, tight=False),
        )
    )
    plt.close(fig)


_SPAN = 4.0  # the least ratio of largest to smallest size an exponent is fitted over


def _runtimes(df, report: Report, plt) -> None:
    # the latest run's way of running: side by side, cells time slower than one at a time
    ran = f"; cells ran {' or '.join(report.executions)}" if report.executions else ""
    spread = (
        "Milliseconds: the median (interquartile range) of the timed repeats; a single "
        "repeat has no range"
    )
    phases = {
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
    for kind in ("paths", "assign"):
        rows = _rows(df, kind)
        if not len(rows):
            continue
        order = sorted(
            rows.index, key=lambda i: (_natural(rows.at[i, "instance"]), rows.at[i, "method"])
        )
        table = [
            [r["instance"], r["method"], str(len(_samples(r)))]
            + [_median_iqr(_samples(r, ph)) for ph, _ in phases[kind]]
            for r in (rows.loc[i] for i in order)
        ]
        report.tables.append(
            Table(
                titles[kind],
                ["instance", "method", "repeats", *(c for _, c in phases[kind])],
                table,
                spread + notes[kind] + "; exponents are fitted where at least 3 sizes span "
                f"{_SPAN:g}x with the other size held (the scale suite)" + ran,
            )
        )
        # scaling: the search of a path method (its graph is the same for all), an
        # assignment's whole time
        value = [
            float(np.median(_samples(r, "search" if kind == "paths" else "total") or [np.nan]))
            for _, r in rows.iterrows()
        ]
        sizes = rows.assign(
            m=[mm["m"] for mm in rows["metrics"]], n=[mm["n"] for mm in rows["metrics"]], t=value
        )
        _scaling(sizes, kind, "m", "n", "m (robots)", report, plt)
        if kind == "paths":  # an assignment sees only the m x m matrix, not the object
            _scaling(sizes, kind, "n", "m", "n (polygon vertices)", report, plt)
    _memory(df, report)
    _phase_exponents(df, report)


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


def _phase_value(row, what: str, phase: str) -> float:
    """A row's median seconds of a phase, or the memory (MiB) the phase added; NaN if none."""
    if what == "time":
        samples = _samples(row, phase)
        return float(np.median(samples)) if samples else math.nan
    m = row["metrics"]
    if phase == "cell":
        peak, start = m.get("peak_rss_mb"), m.get("rss_start_mb")
        return math.nan if peak is None or start is None else float(peak - start)
    added = m.get(f"{phase}_added_mb")
    return math.nan if added is None else float(added)


def _fit(values) -> float | None:
    """The least-squares slope of log value on log size over a series of medians by size.

    None unless at least 3 sizes span ``_SPAN`` and every value is positive.
    """
    v = values.dropna()
    if len(v) < 3 or v.index.max() < _SPAN * v.index.min() or (v.values <= 0).any():
        return None
    return float(np.polyfit(np.log(v.index.astype(float)), np.log(v.values), 1)[0])


def _phase_exponents(df, report: Report) -> None:
    """Exponents of every phase's time and memory in m, the other size held, per method."""
    for kind, phases in _PHASES.items():
        rows = _rows(df, kind)
        if not len(rows):
            continue
        table = []
        for (method, n), grp in rows.groupby([rows["method"], [mm["n"] for mm in rows["metrics"]]]):
            ms = [mm["m"] for mm in grp["metrics"]]
            for what, phase, label in phases:
                values = [_phase_value(r, what, phase) for _, r in grp.iterrows()]
                series = grp.assign(m=ms, v=values).groupby("m")["v"].median()
                k = _fit(series)
                if k is not None:
                    table.append(
                        [
                            method,
                            f"n = {n}",
                            what,
                            label,
                            f"{k:.2f}",
                            str(len(series.dropna())),
                            f"{int(series.dropna().index.min())}-"
                            f"{int(series.dropna().index.max())}",
                        ]
                    )
        if table:
            report.tables.append(
                Table(
                    f"Fitted exponents per phase ({kind}): time and memory ~ m^k",
                    ["method", "held", "what", "phase", "k", "sizes", "m"],
                    table,
                    "k: the least-squares slope of log y on log m (no unit), y the median over a "
                    "size's rows of a phase's seconds, or of the memory it added (its process's "
                    "peak resident set during the phase less the resident set as it began, MiB; "
                    "whole cell: loading the instance and any reference PCM included); fitted "
                    f"where at least 3 sizes span {_SPAN:g}x with n held (the scale and huge "
                    "suites); a phase whose figure is 0 at some size (nothing to add) is not "
                    "fitted",
                )
            )


def _memory(df, report: Report) -> None:
    """Peak memory of each cell and of each phase of a path method, where the rows have it."""
    rows = df[(df["status"] == "ok") & df["kind"].isin(["paths", "assign"])]
    rows = rows[[m.get("peak_rss_mb") is not None for m in rows["metrics"]]]
    if not len(rows):
        return
    order = sorted(
        rows.index,
        key=lambda i: (_natural(rows.at[i, "instance"]), rows.at[i, "kind"], rows.at[i, "method"]),
    )
    table = []
    for r in (rows.loc[i] for i in order):
        m = r["metrics"]
        table.append(
            [
                r["instance"],
                r["kind"],
                r["method"],
                _fmt(m["peak_rss_mb"], 4),
                _fmt(m.get("rss_start_mb"), 4),
                *[_fmt(m.get(f"{ph}_peak_mb"), 4) for ph in ("visibility", "prepare", "search")],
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
        )
    )


def _scaling(sizes, kind: str, vary: str, hold: str, axis: str, report: Report, plt) -> None:
    """Fit time ~ vary^k per method on each series of >= 3 sizes at one value of ``hold``.

    Holding the other size fixed keeps, say, the m = 100 point of an m-series from
    mixing instances of 200 and of 1000 vertices.  A series must span ``_SPAN``:
    over less (the paper's m = 23..43), timing noise alone fits exponents from -1 to 2.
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
        return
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


def build_report(folder: str | Path) -> tuple[Path, Path]:
    """(Re)build ``report.md`` and ``report.html`` of a results folder from its store.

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
    df["key"] = df["instance"]
    df["instance"] = df["key"].map(_shown_names(df["key"].unique()))
    facts = _instance_facts(folder, df["key"].unique() if len(df) else [])
    for k, column in enumerate(("shape", "layout", "delta_theta")):
        df[column] = [facts[key][k] for key in df["key"]]
    suites = sorted(df["suite"].unique()) if len(df) else ["(empty)"]
    used = sorted(set(df["run"]) & set(runs))  # the runs whose rows the report shows
    report = Report(
        suite=", ".join(suites),
        cells=len(df),
        status_counts=df["status"].value_counts().to_dict() if len(df) else {},
        environment=runs[used[-1]] if used else {},
        executions=sorted({runs[r].get("execution", "") for r in used} - {""}),
    )
    if len(df):
        _scenario_figures(folder, df, report, plt)
        _claims(df, report)
        _optimality(df, report)
        _pcm_errors(df, report)
        _motion(df, report, plt)
        _runtimes(df, report, plt)
        bad = df[df["status"] != "ok"]
        report.failures += [
            [r["instance"], r["kind"], r["method"], r["status"], r["message"]]
            for _, r in bad.iterrows()
        ]
    try:
        import solvers

        report.availability = [
            [
                r.family,
                r.name,
                "yes" if r.available else "no",
                r.summary if r.available else r.reason,
            ]
            for r in solvers.available()
        ]
    except Exception as exc:  # noqa: BLE001 - the report must render without solvers too
        report.availability = [["?", "?", "no", f"solvers not importable: {exc}"]]
    fig_dir = subfolder(folder, "figures")
    for f in report.figures:
        write_atomic(fig_dir / f"{f.name}.png", lambda fh, f=f: fh.write(f.png))
    md, html = (
        write_atomic(folder / name, _render(name, r=report))
        for name in ("report.md", "report.html")
    )
    return md, html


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
