"""The serial runner's child process: answers, errors, deadlines, deaths, set-up."""

import contextlib
import os
import signal
import time

import pytest

from blabench.child import Child, ChildDied, ChildOverran


def _pid_plus(k):
    return os.getpid() + k


def _boom():
    raise ValueError("no such thing")


def _die():
    os.kill(os.getpid(), signal.SIGSEGV)


def _exit_3():
    os._exit(3)


def _greeting():
    return os.environ.get("BLABENCH_TEST_GREETING")


# s: what a call that hangs on purpose sleeps: far beyond any deadline here, so a call
# that was waited for, not stopped, takes at least this long (time.sleep never returns
# early), however busy the machine.
_HANG_S = 300


def test_calls_run_in_one_other_process_until_it_must_be_replaced():
    with Child() as child:
        first = child.call(_pid_plus, 0, deadline=30)
        assert first != os.getpid() and child.call(_pid_plus, 1, deadline=30) == first + 1
        with pytest.raises(ValueError, match="no such thing"):  # raised again here
            child.call(_boom, deadline=30)
        assert child.call(_pid_plus, 0, deadline=30) == first  # an error keeps the process
        t = time.monotonic()
        with pytest.raises(ChildOverran, match="still running after 0.5 s"):
            child.call(time.sleep, _HANG_S, deadline=0.5)
        assert time.monotonic() - t < _HANG_S  # stopped: not waited for
        second = child.call(_pid_plus, 0, deadline=30)
        assert second != first  # a fresh process
        with pytest.raises(ChildDied, match=r"killed by SIGSEGV: a crash") as died:
            child.call(_die, deadline=30)
        assert died.value.exitcode == -signal.SIGSEGV
        assert child.call(_pid_plus, 0, deadline=30) not in (first, second)
        with pytest.raises(ChildDied, match=r"its process died \(exit status 3\)"):
            child.call(_exit_3, deadline=30)


def test_every_new_process_runs_the_set_up_first(monkeypatch):
    greeting = "hello from the parent"

    def setup():  # a closure: pickled by value
        os.environ["BLABENCH_TEST_GREETING"] = greeting

    monkeypatch.delenv("BLABENCH_TEST_GREETING", raising=False)
    with Child(setup=setup) as child:
        assert child.call(_greeting, deadline=30) == greeting
        with pytest.raises(ChildDied):
            child.call(_die, deadline=30)
        assert child.call(_greeting, deadline=30) == greeting
    assert "BLABENCH_TEST_GREETING" not in os.environ


def test_ctrl_c_reaches_the_parent_only():
    with Child() as child:
        pid = child.call(_pid_plus, 0, deadline=30)
        os.kill(pid, signal.SIGINT)  # as a terminal's Ctrl-C, sent to the process group
        assert child.call(_pid_plus, 0, deadline=30) == pid


def test_a_failed_set_up_is_raised_by_every_call():
    def setup():
        raise LookupError("no registry here")

    with Child(setup=setup) as child:
        for _ in range(2):
            with pytest.raises(RuntimeError, match="the child's set-up failed: LookupError"):
                child.call(_pid_plus, 0, deadline=30)


def test_a_child_killed_while_idle_is_replaced():
    with Child() as child:
        pid = child.call(_pid_plus, 0, deadline=30)
        os.kill(pid, signal.SIGKILL)
        assert _reapable(pid)  # (SIGKILL is delivered, and its threads end, not at once)
        assert child.call(_pid_plus, 0, deadline=30) not in (pid, os.getpid())


def test_a_call_straight_after_the_child_was_killed_is_answered_or_said_to_have_died():
    # Killed and called at once, the child may still look alive (its threads are ending):
    # the call reaches a fresh child, or says the child died; never a raw pipe error.
    from blabench.child import ChildDied

    with Child() as child:
        for _ in range(5):
            pid = child.call(_pid_plus, 0, deadline=60)
            os.kill(pid, signal.SIGKILL)
            try:
                assert child.call(_pid_plus, 0, deadline=60) not in (pid, os.getpid())
            except ChildDied:
                pass


def _reapable(pid: int, within: float = 120) -> bool:
    """Whether a child of this process has ended, all its threads too, so that it can be reaped.

    It is not reaped here (``WNOWAIT``): that is left to its ``multiprocessing`` handle.
    (A killed process's main thread shows as a zombie while its other threads still end;
    it cannot be reaped before they have.)  ``within`` only bounds a failing test.
    """
    deadline = time.monotonic() + within
    while os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None:
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def _pool_abs():
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(2) as pool:
        return pool.map(abs, [-1, -2, -3])


def test_a_call_may_start_processes_of_its_own():
    with Child() as child:  # a daemonic child could not (a solver's own worker pool)
        assert child.call(_pool_abs, deadline=60) == [1, 2, 3]


_started = []  # (in the child) the processes _start_sleeper started: not reaped meanwhile


def _start_sleeper():
    import subprocess

    _started.append(subprocess.Popen(["sleep", str(_HANG_S)]))
    return _started[-1].pid


def _gone(pid: int, within: float = 120) -> bool:
    """Whether a process ends (or is left a zombie for its new parent to reap) in time.

    ``within`` only bounds a failing test: the wait ends as soon as the process does.
    """
    import psutil

    deadline = time.monotonic() + within
    while True:
        try:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                return True
        except psutil.NoSuchProcess:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


def test_a_stopped_call_takes_the_processes_the_child_started_along():
    # One call starts the sleeper and returns at once (under a generous deadline); the
    # next hangs on purpose, far beyond a deadline it cannot meet.  (A single call that
    # started the sleeper and then hung would race its deadline on a busy machine.)
    with Child() as child:
        pid = child.call(_start_sleeper, deadline=30)
        with pytest.raises(ChildOverran):
            child.call(time.sleep, _HANG_S, deadline=0.5)
    try:
        assert _gone(pid), "the call's own process outlived it"
    finally:
        if not _gone(pid, within=0):
            with contextlib.suppress(ProcessLookupError):  # (it ended meanwhile)
                os.kill(pid, signal.SIGKILL)


def _a_lock():
    import threading

    return threading.Lock()


def test_a_result_that_does_not_pickle_is_an_error_here_and_the_child_lives_on():
    with Child() as child:
        pid = child.call(_pid_plus, 0, deadline=30)
        with pytest.raises(RuntimeError, match="cannot pickle '_thread.lock' object"):
            child.call(_a_lock, deadline=30)
        assert child.call(_pid_plus, 0, deadline=30) == pid


_HOLDS_A_SEMAPHORE = """
from blabench.child import Child

_KEEP = []


def make_lock():
    import multiprocessing

    _KEEP.append(multiprocessing.get_context("spawn").Lock())  # a named POSIX semaphore
    return "made"


if __name__ == "__main__":
    with Child() as child:
        print(child.call(make_lock, deadline=300))
"""


def test_a_closed_child_leaves_no_semaphore_behind(tmp_path):
    # An idle child is asked to exit, so its interpreter releases what a solver made; killed,
    # it left the semaphore registered, and Python warned "leaked semaphore objects" at exit.
    import subprocess
    import sys

    script = tmp_path / "holds.py"
    script.write_text(_HOLDS_A_SEMAPHORE)
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "made"
    assert "leaked" not in proc.stderr, proc.stderr
