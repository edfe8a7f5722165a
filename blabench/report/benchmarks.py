"""The history of saved pytest-benchmark runs as a report (``blabench bench-report``)."""

from __future__ import annotations

from pathlib import Path

from blabench.instance import write_atomic
from blabench.report import model
from blabench.report.model import Figure, Table, _fmt
from blabench.report.render import _render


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
        figures.append(Figure(f"bench-{len(figures)}", g or "(no group)", model._png(fig)))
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
