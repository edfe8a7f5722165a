"""What a report is made of (claims, tables, figures), and the helpers its sections share."""

from __future__ import annotations

import base64
import io
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blabench.records import CellRecord, SimulationRecord

TEMPLATES = Path(__file__).parent.parent / "templates"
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
    """The figure as PNG bytes; ``tight=False`` for a figure laid out already (one draw less).

    The sections call it as ``model._png``: a test that does not judge figures replaces it.
    """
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


def _change(new: float, old: float) -> str:
    """``new`` against ``old`` in per cent; a dash where ``old`` is 0 (robots already there)."""
    if old == 0:
        return "+0.0 %" if new == 0 else "–"
    return f"{100 * (new / old - 1):+.1f} %"


def _count(values: Iterable[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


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


def _pct(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"


def _total(records: Iterable[SimulationRecord], name: str) -> int:
    """The sum of an integer metric over records (a missing one counts 0)."""
    return sum(int(getattr(r, name) or 0) for r in records)
