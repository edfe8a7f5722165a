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

import os
from pathlib import Path

from blabench.instance import write_atomic
from blabench.report.benchmarks import build_benchmark_report
from blabench.report.claims import _claims
from blabench.report.facts import _records
from blabench.report.model import Claim, Report, _count
from blabench.report.motion import _motion
from blabench.report.optimality import _optimality, _pcm_errors
from blabench.report.performance import _runtimes
from blabench.report.render import _availability, _render, _write_tables
from blabench.report.scenarios import _SCENARIO_COLUMNS, _scenario_figures
from blabench.store import STORE_NAME, Store, subfolder

__all__ = ["build_report", "build_benchmark_report", "Claim"]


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
    # both checked before either is written: a link planted in place of one refuses it all
    fig_dir, table_dir = subfolder(folder, "figures"), subfolder(folder, "tables")
    for f in report.figures:
        write_atomic(fig_dir / f"{f.name}.png", lambda fh, f=f: fh.write(f.png))
    _write_tables(table_dir, [*report.tables, *(s["tasks"] for s in report.scenarios)])
    md, html = (
        write_atomic(folder / name, _render(name, r=report, scenario_columns=_SCENARIO_COLUMNS))
        for name in ("report.md", "report.html")
    )
    return md, html
