import subprocess
import sys
from pathlib import Path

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
