"""The results store: one SQLite database per output folder.

Schema (``results.sqlite``)::

    cells(suite, instance, kind, method, status, message, repeats,
          median_s, spread_s, metrics, finished_at, run, times,
          PRIMARY KEY (suite, instance, kind, method))
    runs(id INTEGER PRIMARY KEY, environment)

``instance`` is ``name@tag``, the tag the first 16 hex digits of the instance's
content digest (:attr:`blabench.instance.Instance.digest`), so two files of one
name are two instances and an edited file a new one; its cached files in the
folder are named by the tag (:func:`instance_file`, :func:`trajectory_file`).
``kind`` is ``paths``, ``assign`` or ``simulate``; ``status`` is ``ok``,
``failed``, ``timeout`` or ``unavailable``; ``spread_s`` is the interquartile range of the timed
repeats; ``metrics`` is a JSON object of what the cell measured (costs, errors
against the reference, steps, clearances...); ``run`` is the run that wrote the
row, whose ``environment`` (JSON: package versions, machine, how cells ran) is
in ``runs``.  Each finished cell is written in its own transaction, so a killed
run keeps every cell it finished, and a rerun skips them.  One run at a time
holds a folder (:class:`FolderLock`).
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import socket
import sqlite3
import zipfile
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from blabench.errors import FolderBusyError, OutputError, StoreError

__all__ = [
    "FolderLock",
    "Store",
    "STORE_NAME",
    "spreadsheet_safe",
    "instance_file",
    "read_trajectory",
    "save_trajectory",
    "subfolder",
    "trajectory_file",
]

STORE_NAME = "results.sqlite"
LOCK_NAME = ".blabench-run.lock"


def _tag(instance_key: str) -> str:
    return instance_key.rpartition("@")[2] or instance_key


def subfolder(folder: str | Path, name: str) -> Path:
    """A folder of a results folder (``figures``, ``pcm``...), made if missing.

    Raises
    ------
    OutputError
        If it is a symbolic link or not a folder: what is written there would land
        outside the results folder, or nowhere.
    """
    path = Path(folder) / name
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise OutputError(
            "is a link or not a folder: blabench writes only inside the results "
            "folder; move it away",
            str(path),
        )
    path.mkdir(parents=True, exist_ok=True)
    return path


def instance_file(folder: str | Path, instance_key: str) -> Path:
    """Where a results folder keeps the instance of a row (by its content tag)."""
    return Path(folder) / "instances" / f"{_tag(instance_key)}.json"


def trajectory_file(folder: str | Path, instance_key: str, method: str) -> Path:
    """Where a results folder keeps the trajectory of a simulate row."""
    safe = re.sub(r"[^A-Za-z0-9_.,=+\[\]-]", "_", method)  # a method string is no path
    return Path(folder) / "trajectories" / f"{_tag(instance_key)}__{safe}.npz"


def read_trajectory(
    folder: str | Path, instance_key: str, method: str, m: int | None = None
) -> tuple[Any, Any]:
    """The ``poses`` (steps+1, m, 3) and ``task_of`` (m,) a run saved for a simulate row.

    Raises
    ------
    ValueError
        If the file is not a regular file, is damaged (CRC-32), belongs to another row
        or instance, or has the wrong shapes (``m`` robots, when given).
    """
    import numpy as np

    path = trajectory_file(folder, instance_key, method)
    if not path.is_file():  # (a FIFO would block the reader)
        raise ValueError(f"{path}: no trajectory file")
    try:
        with np.load(path, allow_pickle=False) as saved:
            poses, task_of, key = saved["poses"], saved["task_of"], str(saved["row"])
    except (OSError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: {type(exc).__name__}: {exc}") from None
    want = m if m is not None else len(task_of)
    if (
        key != f"{instance_key} {method}"
        or poses.ndim != 3
        or poses.shape[1:] != (want, 3)
        or task_of.shape != (want,)
    ):
        raise ValueError(f"{path} is not the trajectory of {method} on {instance_key}")
    return poses, task_of


def save_trajectory(file: Any, instance_key: str, method: str, poses: Any, task_of: Any) -> None:
    """Write a trajectory for :func:`read_trajectory` (to a binary file object)."""
    import numpy as np

    np.savez_compressed(
        file,
        poses=np.asarray(poses),
        task_of=np.asarray(task_of),
        row=np.str_(f"{instance_key} {method}"),
    )


class FolderLock:
    """Hold a results folder for one run: a second run on it, from any process, is refused.

    An advisory ``flock`` on a file in the folder, which the system releases when
    the holder dies (a killed run leaves no stale lock).  Re-entrant within a
    process, so the CLI and :func:`blabench.runner.run_suite` may both hold it.

    Raises
    ------
    FolderBusyError
        On entry, when another run holds the folder; naming its process.
    """

    _held: dict[Path, tuple[int, int]] = {}  # folder: (file descriptor, depth)

    def __init__(self, folder: str | Path):
        self.folder = Path(folder).resolve()

    def __enter__(self) -> FolderLock:
        if self.folder in self._held:
            fd, depth = self._held[self.folder]
            self._held[self.folder] = fd, depth + 1
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        lock = self.folder / LOCK_NAME
        if lock.is_symlink() or (lock.exists() and not lock.is_file()):
            raise StoreError(
                f"{lock}: a link or not a regular file, not blabench's lock; move it away"
            )
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)  # (the umask's)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 500, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise FolderBusyError(
                f"{self.folder} is in use by another run ({holder}); wait "
                "for it to end, or give another --out"
            ) from None
        os.ftruncate(fd, 0)
        since = datetime.now(UTC).isoformat(timespec="seconds")
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}, since {since}\n".encode(), 0)
        self._held[self.folder] = fd, 1
        return self

    def __exit__(self, *exc: object) -> None:
        fd, depth = self._held.pop(self.folder)
        if depth > 1:
            self._held[self.folder] = fd, depth - 1
            return
        os.ftruncate(fd, 0)
        os.close(fd)  # releases the lock


_SCHEMA = """
CREATE TABLE IF NOT EXISTS cells (
    suite TEXT NOT NULL, instance TEXT NOT NULL, kind TEXT NOT NULL, method TEXT NOT NULL,
    status TEXT NOT NULL, message TEXT NOT NULL DEFAULT '', repeats INTEGER NOT NULL,
    median_s REAL, spread_s REAL, metrics TEXT NOT NULL DEFAULT '{}', finished_at TEXT NOT NULL,
    run INTEGER NOT NULL DEFAULT 0, times TEXT NOT NULL DEFAULT '{}',
    PRIMARY KEY (suite, instance, kind, method)
);
CREATE TABLE IF NOT EXISTS runs (id INTEGER PRIMARY KEY, environment TEXT NOT NULL);
DROP TABLE IF EXISTS started;  -- where older serial runs marked the cells they began
"""
_COLUMNS = (
    "suite",
    "instance",
    "kind",
    "method",
    "status",
    "message",
    "repeats",
    "median_s",
    "spread_s",
    "metrics",
    "finished_at",
    "run",
    "times",
)
_JSON = ("metrics", "times")  # columns of JSON text
_BEFORE_TIMES = _COLUMNS[:-1]  # a store of before repeats were kept: its rows have no samples
_BEFORE_RUNS = _COLUMNS[:-2]  # before runs were recorded: its rows are run 0's
_OLDER = (_BEFORE_TIMES, _BEFORE_RUNS)


_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_safe(value: Any) -> Any:
    """A CSV cell a spreadsheet will not run: text beginning with = + - @ tab or CR gets a ``'``.

    The OWASP rule against formula injection (an instance file may be named
    ``=HYPERLINK(...).json``); a cell that reads as a number (``-1.5``, ``-inf``) stays.
    """
    if not isinstance(value, str) or not value.startswith(_FORMULA_START):
        return value
    try:
        float(value)
    except ValueError:
        return "'" + value
    return value


class Store:
    """The SQLite results database of one output folder."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / STORE_NAME
        if self.path.is_symlink() or (self.path.exists() and not self.path.is_file()):
            # a link would write another folder's store (WAL files beside the link, too)
            raise StoreError(
                f"{self.path}: a link or not a regular file, not a results "
                "store; move it away or use another folder"
            )
        if not self.path.exists():  # SQLite makes it 0644 whatever the umask: made here
            os.close(os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        self._db = sqlite3.connect(self.path, timeout=60)
        try:
            self._check_schema()
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.executescript(_SCHEMA)
            self._upgrade()
        except BaseException:
            self._db.close()
            raise

    def _check_schema(self) -> None:
        """Refuse, before writing to it, a file that is not a results store (a new one is)."""
        try:
            tables = {
                r[0]
                for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
            }
            columns = tuple(r[1] for r in self._db.execute("PRAGMA table_info(cells)"))
        except sqlite3.DatabaseError as exc:
            raise StoreError(
                f"{self.path}: not a results store ({exc}); move it away or use another folder"
            ) from None
        if not tables <= {"cells", "runs", "environment", "started"}:  # older: see _upgrade
            raise StoreError(f"{self.path}: holds tables {sorted(tables)}, not a results store")
        if "cells" in tables and columns not in (_COLUMNS, *_OLDER):
            raise StoreError(
                f"{self.path}: its table 'cells' has columns {columns}, not a "
                f"results store's {_COLUMNS}"
            )

    def _upgrade(self) -> None:
        """Bring an older store up to date: new columns, and its one environment is run 0's."""
        columns = tuple(r[1] for r in self._db.execute("PRAGMA table_info(cells)"))
        tables = {
            r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
        }
        with self._db:
            if columns == _BEFORE_RUNS:
                self._db.execute("ALTER TABLE cells ADD COLUMN run INTEGER NOT NULL DEFAULT 0")
            if columns in _OLDER:
                self._db.execute("ALTER TABLE cells ADD COLUMN times TEXT NOT NULL DEFAULT '{}'")
            if "environment" in tables:  # (_SCHEMA has made the runs table)
                env = dict(self._db.execute("SELECT key, value FROM environment"))
                if env:
                    self._db.execute(
                        "INSERT OR REPLACE INTO runs VALUES (0, ?)", (json.dumps(env),)
                    )
                self._db.execute("DROP TABLE environment")

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def done(self, suite: str) -> dict[tuple[str, str, str], str]:
        """The status of every finished cell of a suite, by (instance, kind, method)."""
        rows = self._db.execute(
            "SELECT instance, kind, method, status FROM cells WHERE suite = ?", (suite,)
        )
        return {(i, k, m): status for i, k, m, status in rows}

    def metrics(self, suite: str, kind: str) -> dict[tuple[str, str, str], str]:
        """The metrics (JSON text) of a suite's ``ok`` cells of one kind."""
        rows = self._db.execute(
            "SELECT instance, kind, method, metrics FROM cells WHERE "
            "suite = ? AND kind = ? AND status = 'ok'",
            (suite, kind),
        )
        return {(i, k, m): metrics for i, k, m, metrics in rows}

    def write(self, row: dict[str, Any], run: int = 0) -> None:
        """Write one finished cell of ``run`` in one transaction (replacing an older row of it)."""
        row = {"times": {}, **row, "run": run}
        values = [json.dumps(row[c], default=float) if c in _JSON else row[c] for c in _COLUMNS]
        with self._db:
            self._db.execute(
                f"INSERT OR REPLACE INTO cells ({', '.join(_COLUMNS)}) "
                f"VALUES ({', '.join('?' * len(_COLUMNS))})",
                values,
            )

    def forget(self, suite: str, instances: Iterable[str] | None = None) -> None:
        """Delete every cell of a suite, or those of some of its instances."""
        with self._db:
            if instances is None:
                self._db.execute("DELETE FROM cells WHERE suite = ?", (suite,))
            else:
                self._db.executemany(
                    "DELETE FROM cells WHERE suite = ? AND instance = ?",
                    [(suite, i) for i in instances],
                )

    def forget_older(self, suite: str, run: int) -> None:
        """Delete a suite's cells written by runs other than ``run`` (after a ``--force`` run)."""
        with self._db:
            self._db.execute("DELETE FROM cells WHERE suite = ? AND run != ?", (suite, run))

    def begin_run(self, environment: Iterable[tuple[str, str]]) -> int:
        """Record a run's environment (package versions, machine); return the run's id."""
        with self._db:
            cur = self._db.execute(
                "INSERT INTO runs (environment) VALUES (?)", (json.dumps(dict(environment)),)
            )
        return int(cur.lastrowid)

    def runs(self) -> dict[int, dict[str, str]]:
        """The environment of every recorded run, by run id, oldest first."""
        return {
            i: json.loads(env)
            for i, env in self._db.execute("SELECT id, environment FROM runs ORDER BY id")
        }

    def environment(self) -> dict[str, str]:
        """The environment of the latest run (empty if none was recorded)."""
        runs = self.runs()
        return runs[max(runs)] if runs else {}

    def frame(self):
        """Every cell as a pandas DataFrame, ``metrics`` and ``times`` parsed into dicts.

        ``times`` holds every timed repeat, ``{"total": [...], "<phase>": [...]}``;
        ``median_s`` is the median of its ``total`` and ``spread_s`` the interquartile range.
        """
        import pandas as pd

        df = pd.read_sql_query(
            "SELECT * FROM cells ORDER BY suite, instance, kind, method", self._db
        )
        for column in _JSON:
            df[column] = df[column].map(json.loads)
        return df

    def export(self) -> tuple[Path, Path]:
        """Write ``results.parquet`` and ``results.csv`` beside the store (JSON columns as text)."""
        from blabench.instance import write_atomic

        df = self.frame()
        for column in _JSON:
            df[column] = df[column].map(lambda d: json.dumps(d, default=float))
        parquet = write_atomic(
            self.folder / "results.parquet", lambda f: df.to_parquet(f, index=False)
        )
        text = df.map(spreadsheet_safe).to_csv(index=False)  # parquet keeps the raw text
        csv = write_atomic(self.folder / "results.csv", text)
        return parquet, csv
