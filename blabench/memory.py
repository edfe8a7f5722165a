"""Peak memory of this process over a stretch of work (Linux), for the runner's rows.

The figure is the kernel's high-water mark of the process's resident set
(``VmHWM`` in ``/proc/self/status``), reset at the start of the stretch by
writing 5 to ``/proc/self/clear_refs`` (Linux 4.0 and later): the largest RSS
the process reached during it, imports and whatever it held before included.
Where the reset is not possible the figure is ``None`` (never a lifetime peak
passed off as the stretch's own).  Stretches nest (a cell, and the phases of its
path method inside it): each reset first adds the mark so far to every stretch
still open, so an outer stretch's peak is that of all its parts.
"""

from __future__ import annotations

__all__ = ["PeakMemory"]


def _status_mb(field: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024  # kB -> MB (MiB)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _reset() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


_OPEN: list[PeakMemory] = []  # the stretches started and not yet stopped, outermost first


def _fold() -> None:
    """Add the high-water mark so far to every open stretch (before a reset loses it)."""
    mark = _status_mb("VmHWM")
    if mark is not None:
        for p in _OPEN:
            if p._ok:
                p.peak_mb = max(p.peak_mb or 0.0, mark)


class PeakMemory:
    """The peak resident set of this process from ``start()`` to ``stop()``, in MiB.

    >>> p = PeakMemory().start()
    >>> _ = bytearray(10**6)
    >>> p.stop()  # doctest: +SKIP
    {'start_mb': 210.3, 'peak_mb': 211.4}
    """

    def __init__(self) -> None:
        self.start_mb: float | None = None
        self.peak_mb: float | None = None
        self._ok = False

    def start(self) -> PeakMemory:
        """Reset the high-water mark; note the resident set now."""
        _fold()
        self._ok = _reset()
        self.start_mb = self.peak_mb = _status_mb("VmRSS") if self._ok else None
        _OPEN.append(self)
        return self

    def stop(self) -> dict[str, float | None]:
        """``start_mb`` and ``peak_mb`` (both ``None`` if the mark could not be reset)."""
        _fold()
        if self in _OPEN:
            _OPEN.remove(self)
        if not self._ok or self.peak_mb is None:
            self.start_mb = self.peak_mb = None
        return {"start_mb": self.start_mb, "peak_mb": self.peak_mb}
