"""A child process that runs one call at a time, stopped hard at a deadline.

The serial runner's set-ups and cells run here, so that one that hangs (a solver
in an endless loop, a C extension that never returns) is killed at its deadline,
and one that crashes (a segfault, the out-of-memory killer) takes only the child
with it: either way the run records a row and goes on in a fresh child.  The
child is spawned, not forked (a fork of a process whose numba threads have run
is unsafe) into a process group of its own, killed whole with it; it ignores
Ctrl-C, which the parent handles, and exits when the parent dies, so a killed run
leaves no cell running.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import traceback
from collections.abc import Callable
from typing import Any

import cloudpickle

__all__ = ["Child", "ChildDied", "ChildOverran"]

_START_S = 120.0  # s: a cold child's imports take about 1 s; far more is a child that hangs
_EXIT_S = 10.0  # s: an idle child asked to exit shuts its interpreter down well within this


class ChildDied(Exception):
    """The child process died during a call (``exitcode`` as ``multiprocessing`` gives it).

    ``started`` is False when it died before it could take a call: while importing
    (a spawned child imports the parent's main module) or in its set-up.
    """

    def __init__(self, exitcode: int | None, started: bool = True):
        self.exitcode = exitcode
        self.started = started
        super().__init__(
            f"its process died ({_death(exitcode)})"
            if started
            else f"it did not start: {_death(exitcode)}"
        )


class ChildOverran(Exception):
    """A call was still running at its deadline; the child was killed."""


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        name = signal.Signals(-exitcode).name
        why = (
            ": a crash, or the out-of-memory killer"
            if name in ("SIGKILL", "SIGSEGV", "SIGBUS", "SIGABRT")
            else ""
        )
        return f"killed by {name}{why}"
    return f"exit status {exitcode}"


class Child:
    """A spawned process that runs ``fn(*args)`` calls in turn; started when first needed.

    Parameters
    ----------
    setup : callable, optional
        Run first in every new child, e.g. to give it this process's solver registry;
        pickled with cloudpickle, so it may be a closure.
    """

    def __init__(self, setup: Callable[[], None] | None = None):
        self._setup = cloudpickle.dumps(setup)
        self._process: multiprocessing.process.BaseProcess | None = None
        self._conn = None

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def call(self, fn: Callable[..., Any], *args: Any, deadline: float) -> Any:
        """Return ``fn(*args)`` computed in the child, waiting at most ``deadline`` seconds.

        Raises
        ------
        ChildOverran
            Still running at the deadline: the child is killed, the next call starts another.
        ChildDied
            The child died during the call (the next call starts another).
        Exception
            What ``fn`` raised, raised again here.
        """
        from multiprocessing.connection import wait

        call = cloudpickle.dumps((fn, args))
        if self._process is None or not self._process.is_alive():  # (killed while idle)
            self.close(graceful=False)
            self._start()
        try:
            self._conn.send_bytes(call)
        except (BrokenPipeError, ConnectionResetError):
            # killed while idle, though it still looked alive (its threads were ending):
            # the call never reached it, so a fresh child takes it
            self.close(graceful=False)
            self._start()
            self._conn.send_bytes(call)
        ready = wait([self._conn, self._process.sentinel], timeout=deadline)
        if self._conn in ready:
            try:
                ok, value = cloudpickle.loads(self._conn.recv_bytes())
            except (EOFError, ConnectionResetError):  # it died as it answered
                ready = [self._process.sentinel]
            else:
                if ok:
                    return value
                raise value
        process = self._process
        self.close(graceful=False)
        if not ready:
            raise ChildOverran(f"still running after {deadline:g} s")
        raise ChildDied(process.exitcode)

    def close(self, graceful: bool = True) -> None:
        """End the child and what it started, if there is one (it holds nothing to keep).

        An idle child is asked to exit first (its pipe closed), so that its
        interpreter's shutdown releases what it holds — a semaphore a solver
        made is left registered, and warned about at this process's exit, when
        its maker is killed — and killed, with its process group, if it has
        not exited within :data:`_EXIT_S`.  ``graceful=False`` kills at once
        (a call overran, or the child died).
        """
        if self._process is None:
            return
        if graceful and self._process.is_alive():
            self._conn.close()
            self._process.join(_EXIT_S)
        try:  # its process group: processes a solver started go too
            os.killpg(self._process.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError, AttributeError):  # no group (yet) of its own
            self._process.kill()
        self._process.join()
        self._conn.close()
        self._process = self._conn = None

    def _start(self) -> None:
        """Start a child and wait for its word that it is ready (its imports done).

        Raises
        ------
        ChildDied
            With ``started`` False, if it died, or did not answer in ``_START_S``.
        """
        from multiprocessing.connection import wait

        ctx = multiprocessing.get_context("spawn")
        self._conn, theirs = ctx.Pipe()
        # Not daemonic, so that a solver may start processes of its own; it dies with
        # this process all the same (_exit_with), and close() ends it.
        self._process = ctx.Process(
            target=_serve, args=(theirs, self._setup), daemon=False, name="blabench-cell"
        )
        self._process.start()
        theirs.close()
        if self._conn in wait([self._conn, self._process.sentinel], timeout=_START_S):
            with contextlib.suppress(EOFError):  # (else it died as it answered)
                self._conn.recv_bytes()
                return
        process = self._process
        self.close(graceful=False)
        raise ChildDied(process.exitcode, started=False)


def _serve(conn, setup: bytes) -> None:
    """The child's loop: run each call sent, answer ``(True, result)`` or ``(False, error)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    if hasattr(os, "setpgrp"):
        os.setpgrp()  # a group of its own, which close() kills whole
    parent = multiprocessing.parent_process()
    threading.Thread(target=_exit_with, args=(parent.sentinel,), daemon=True).start()
    try:
        setup = cloudpickle.loads(setup)
        if setup is not None:
            setup()
        broken = None
    except Exception as exc:  # noqa: BLE001 - every call answers with it
        broken = exc
    # A parent that stopped (Ctrl-C) or closed the pipe ends the loop quietly: it says
    # itself what was kept, and a traceback from here would only muddle that.
    try:
        conn.send_bytes(b"ready")
    except OSError:
        return
    while True:
        try:
            fn, args = cloudpickle.loads(conn.recv_bytes())
        except (EOFError, OSError):  # the parent closed the pipe
            return
        try:
            if broken is not None:
                raise RuntimeError(f"the child's set-up failed: {broken!r}") from broken
            answer = (True, fn(*args))
        except Exception as exc:  # noqa: BLE001 - the parent raises it again
            answer = (False, exc)
        try:
            data = cloudpickle.dumps(answer)
        except Exception:  # noqa: BLE001 - an error that does not pickle goes as text
            data = cloudpickle.dumps((False, RuntimeError(traceback.format_exc())))
        try:
            conn.send_bytes(data)
        except OSError:  # BrokenPipeError: the parent is gone
            return


def _exit_with(sentinel: int) -> None:
    """Exit this process at once when the parent is gone (a killed run's cell must not go on)."""
    from multiprocessing.connection import wait

    wait([sentinel])
    if hasattr(os, "killpg") and os.getpgrp() == os.getpid():
        os.killpg(0, signal.SIGKILL)  # this process and what it started
    os._exit(1)
