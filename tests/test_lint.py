import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tracked_python_files() -> list[str]:
    """The repository's tracked .py files: a user's own scratch scripts are not linted."""
    proc = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "*.py"], capture_output=True, text=True
    )
    if proc.returncode != 0:  # not a git checkout (an unpacked sdist): the packages and tests
        return [str(ROOT / d) for d in ("blabench", "solvers", "tests")]
    return [str(ROOT / f) for f in proc.stdout.split()]


def test_ruff_clean():
    # ruff is in the test extra: a missing ruff is a failure, not a skip.
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ruff",
            "check",
            "--output-format",
            "concise",
            *_tracked_python_files(),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_formatted():
    # The repository's Python is in ruff's format; a change that is not fails here (and in CI).
    proc = subprocess.run(
        [sys.executable, "-m", "ruff", "format", "--check", *_tracked_python_files()],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_file_cites_the_background_notes_outside_the_repository():
    # The design, algorithm and style notes the project began from were never in the
    # repository: a user who clones it must find what the code cites (docs/ holds it now).
    import re

    cite = re.compile(r"\b(DESIGN|ALGORITHMS|STYLE)\.md\b")
    proc = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip("not a git checkout: the tracked files are unknown")
    checker = "docs/_ext/blabench_docs.py"  # holds the pattern itself, to warn in the docs build
    found = []
    for name in proc.stdout.split():
        if name == checker or not (ROOT / name).is_file():
            continue
        text = (ROOT / name).read_bytes().decode("utf-8", "replace")
        found += [f"{name}:{n}" for n, line in enumerate(text.splitlines(), 1) if cite.search(line)]
    assert not found, found
