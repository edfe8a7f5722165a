"""The results store: one SQLite database per output folder.

Schema (``results.sqlite``)::

    cells(suite, instance, kind, method, status, message, repeats,
          median_s, spread_s, metrics, finished_at,
          PRIMARY KEY (suite, instance, kind, method))
    environment(key PRIMARY KEY, value)

``kind`` is ``paths``, ``assign`` or ``simulate``; ``status`` is ``ok``,
``failed``, ``timeout`` or ``unavailable``; ``spread_s`` is the interquartile range of the timed
repeats; ``metrics`` is a JSON object of what the cell measured (costs, errors
against the reference, steps, clearances...).  Each finished cell is written in
its own transaction, so a killed run keeps every cell it finished, and a rerun
skips them.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from blabench.errors import StoreError

__all__ = ["Store", "STORE_NAME"]

STORE_NAME = "results.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS cells (
    suite TEXT NOT NULL, instance TEXT NOT NULL, kind TEXT NOT NULL, method TEXT NOT NULL,
    status TEXT NOT NULL, message TEXT NOT NULL DEFAULT '', repeats INTEGER NOT NULL,
    median_s REAL, spread_s REAL, metrics TEXT NOT NULL DEFAULT '{}', finished_at TEXT NOT NULL,
    PRIMARY KEY (suite, instance, kind, method)
);
CREATE TABLE IF NOT EXISTS environment (key TEXT PRIMARY KEY, value TEXT NOT NULL);
DROP TABLE IF EXISTS started;  -- where older serial runs marked the cells they began
"""
_COLUMNS = ("suite", "instance", "kind", "method", "status", "message", "repeats", "median_s",
            "spread_s", "metrics", "finished_at")


class Store:
    """The SQLite results database of one output folder."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / STORE_NAME
        self._db = sqlite3.connect(self.path, timeout=60)
        try:
            self._check_schema()
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.executescript(_SCHEMA)
        except BaseException:
            self._db.close()
            raise

    def _check_schema(self) -> None:
        """Refuse, before writing to it, a file that is not a results store (a new one is)."""
        try:
            tables = {r[0] for r in self._db.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            columns = tuple(r[1] for r in self._db.execute("PRAGMA table_info(cells)"))
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: not a results store ({exc}); move it away "
                             "or use another folder") from None
        if not tables <= {"cells", "environment", "started"}:  # (started: see _SCHEMA)
            raise StoreError(f"{self.path}: holds tables {sorted(tables)}, not a results store")
        if "cells" in tables and columns != _COLUMNS:
            raise StoreError(f"{self.path}: its table 'cells' has columns {columns}, not a "
                             f"results store's {_COLUMNS}")

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def done(self, suite: str) -> set[tuple[str, str, str]]:
        """The (instance, kind, method) of every finished cell of a suite."""
        rows = self._db.execute("SELECT instance, kind, method FROM cells WHERE suite = ?",
                                (suite,))
        return {tuple(r) for r in rows}

    def write(self, row: dict[str, Any]) -> None:
        """Write one finished cell in one transaction (replacing an older row of it)."""
        values = [row[c] if c != "metrics" else json.dumps(row[c], default=float)
                  for c in _COLUMNS]
        with self._db:
            self._db.execute(f"INSERT OR REPLACE INTO cells ({', '.join(_COLUMNS)}) "
                             f"VALUES ({', '.join('?' * len(_COLUMNS))})", values)

    def forget(self, suite: str) -> None:
        """Delete every cell of a suite (``--force``)."""
        with self._db:
            self._db.execute("DELETE FROM cells WHERE suite = ?", (suite,))

    def set_environment(self, items: Iterable[tuple[str, str]]) -> None:
        """Record the environment (package versions, machine) of a run."""
        with self._db:
            self._db.executemany("INSERT OR REPLACE INTO environment VALUES (?, ?)", items)

    def environment(self) -> dict[str, str]:
        """The recorded environment."""
        return dict(self._db.execute("SELECT key, value FROM environment"))

    def frame(self):
        """Every cell as a pandas DataFrame, ``metrics`` parsed into dicts."""
        import pandas as pd

        df = pd.read_sql_query("SELECT * FROM cells ORDER BY suite, instance, kind, method",
                               self._db)
        df["metrics"] = df["metrics"].map(json.loads)
        return df

    def export(self) -> tuple[Path, Path]:
        """Write ``results.parquet`` and ``results.csv`` (metrics as JSON) beside the store."""
        import os

        df = self.frame()
        df["metrics"] = df["metrics"].map(lambda d: json.dumps(d, default=float))
        out = []
        for name, writer in (("results.parquet", df.to_parquet), ("results.csv", df.to_csv)):
            target = self.folder / name
            tmp = self.folder / f".{name}.tmp"
            writer(tmp, index=False)
            os.replace(tmp, target)
            out.append(target)
        return out[0], out[1]
