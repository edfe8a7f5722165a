"""A section per instance: GL's and BT's trajectories side by side, lengths and task-points."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blabench.instance import load_instance
from blabench.records import CellRecord, SimulationRecord
from blabench.report import model
from blabench.report.model import (
    BT,
    GL,
    LENGTH,
    Figure,
    Report,
    Table,
    _fmt,
    _group,
    _moment,
    _natural,
    _ok,
    _shape_order,
)
from blabench.store import instance_file, read_trajectory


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
                model._png(_pair_figure(inst, panels, plt)),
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
