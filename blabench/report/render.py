"""Rendering: the templates (every value escaped for its format) and the CSVs beside a report."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path
from typing import Any

from blabench.instance import write_atomic
from blabench.report.model import TEMPLATES, Table
from blabench.store import spreadsheet_safe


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


def _write_tables(out: Path, tables: list[Table]) -> None:
    """Write each detail table whole as ``<slug>.csv`` in ``out``, the report's ``tables/``.

    The Markdown report links each (``Table.csv``).  Every cell goes through
    :func:`blabench.store.spreadsheet_safe`: no text cell can start a spreadsheet formula.
    """
    folded = [t for t in tables if t.fold]
    used: set[str] = set()
    for t in folded:
        slug = re.sub(r"[^a-z0-9]+", "-", t.title.lower()).strip("-")[:60] or "table"
        name, k = slug, 2
        while name in used:
            name, k = f"{slug}-{k}", k + 1
        used.add(name)
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow([spreadsheet_safe(c) for c in t.columns])
        writer.writerows([spreadsheet_safe(c) for c in row] for row in t.rows)
        write_atomic(out / f"{name}.csv", buf.getvalue())
        t.csv = f"{out.name}/{name}.csv"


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
