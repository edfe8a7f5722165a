"""Same-run speed ratios of the key method pairs, checked against a committed baseline.

A shared machine swings absolute timings by ±50 % and more, so only ratios of two
methods timed in the same process are compared, measured so that load on the
machine cancels out of them:

* both sides run on **one thread** (numba and BLAS), unless the pair is about a
  parallel speed-up: a method on two threads against one on a single thread
  measures how busy the other cores are, not the method;
* the two sides **alternate** round by round (A B, then B A), so a busy spell
  hits both;
* each sample runs a side long enough (``SAMPLE_S``) to span many scheduler time
  slices, so being descheduled inflates both sides alike instead of hitting one
  short sample hard;
* the ratio is the **median of the rounds' ratios**.

A parallel speed-up pair is judged only when the other processes left the cores
free during its measurement (:func:`others_busy` reads it from ``/proc/stat``),
and says so otherwise.  A check fails when a ratio leaves the band
``[baseline / (1 + tolerance), baseline * (1 + tolerance)]``: a method made
slower raises its ratio, a yardstick made slower lowers it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from blabench.errors import BlabenchError
from blabench.threads import limited_threads

__all__ = [
    "PAIRS",
    "Pair",
    "Measured",
    "measure",
    "measure_pair",
    "check",
    "load_baseline",
    "save_baseline",
    "machine",
    "others_busy",
    "BASELINE",
]

BASELINE = Path(__file__).resolve().parents[1] / "tests" / "benchmarks" / "ratios-baseline.json"
SAMPLE_S = 0.05
"""Least time of one sample of one side: calls are batched up to it (many time slices)."""
CLOCK = time.perf_counter
"""The timer of :func:`measure` (a test swaps in a synthetic one)."""
_MOST_BYTES = 1_000_000  # a baseline is a few hundred bytes
IDLE_CORES = 0.25
"""A parallel pair is judged only if other processes used less CPU than this (in cores)."""


@dataclass(frozen=True)
class Pair:
    """A ratio: the time of a blabench method over its yardstick, both set up by ``build``.

    ``build`` returns (method, yardstick); a slower method raises the ratio.  A
    ``parallel`` pair sets its own thread counts and needs free cores to mean anything.
    """

    name: str
    what: str
    build: Callable[[], tuple[Callable[[], object], Callable[[], object]]]
    parallel: bool = False


@dataclass
class Measured:
    """One pair's rounds: the median ratio, the medians of each side, the other load."""

    ratio: float
    method_s: float
    yardstick_s: float
    rounds: list[float] = field(default_factory=list)
    others_cores: float | None = None
    judged: bool = True

    @property
    def iqr(self) -> tuple[float, float]:
        """The interquartile range of the rounds' ratios."""
        q1, q3 = np.percentile(self.rounds, [25, 75])
        return float(q1), float(q3)


def _instance(m, vertices, seed=1):
    import blabench

    return blabench.generate("random", robots=m, seed=seed, vertices=vertices)


def _graph(inst):
    from blabench.visgraph import visibility_graph

    return visibility_graph(inst)


def _search(method: str, inst, graph) -> Callable[[], object]:
    import solvers

    solver = solvers.get("paths", method)
    solver.prepare(inst, graph)
    return solver.solve


def _paths_pair(yardstick: str, m: int = 100, vertices: int = 200) -> Callable:
    def build():
        inst = _instance(m, vertices)
        graph = _graph(inst)
        return _search("two-direction", inst, graph), _search(yardstick, inst, graph)

    return build


def _pcm_pair():
    """The whole work of a PCM: the visibility graph and the search, each side its own."""
    import solvers

    inst = _instance(100, 200)

    def pcm(method):
        return lambda: solvers.get("paths", method).run(inst, _graph(inst))

    return pcm("two-direction"), pcm("csgraph-dijkstra")


def _parallel_pair():
    import numba

    inst = _instance(500, 200)
    solve = _search("two-direction", inst, _graph(inst))

    def on(threads):
        def run():
            with limited_threads(threads):
                return solve()

        return run

    return on(numba.config.NUMBA_NUM_THREADS), on(1)


def _geometric(m, seed=0):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 10, (m, 2)), rng.uniform(0, 10, (m, 2))
    return np.linalg.norm(a[:, None] - b[None], axis=-1)


def _bl_pair():
    from scipy.optimize import linear_sum_assignment

    import solvers

    cost = _geometric(2000)
    return (lambda: solvers.assign(cost, "bottleneck-linear")), (
        lambda: linear_sum_assignment(cost)
    )


def _bl_scipy_pair():
    from scipy.optimize import linear_sum_assignment

    import solvers

    cost = _geometric(2000)
    return (lambda: solvers.assign(cost, "bottleneck-linear[backend=scipy]")), (
        lambda: linear_sum_assignment(cost)
    )


def _elimination_pair():
    import solvers

    cost = _geometric(500)
    return (lambda: solvers.assign(cost, "elimination")), (
        lambda: solvers.assign(cost, "bottleneck-linear")
    )


def _simulator_pair():
    import blabench
    import solvers

    runs = []
    for m in (500, 50):
        inst = blabench.generate("convex", robots=m, seed=1, layout="side")
        pc = solvers.path_costs(inst, "two-direction")
        a = solvers.assign(pc.lengths, "bottleneck-linear")
        runs.append(lambda inst=inst, a=a, pc=pc: blabench.simulate(inst, a, pc, max_steps=8))
    return runs[0], runs[1]


PAIRS = [
    Pair(
        "bottleneck-linear/dense-lsap",
        "bottleneck-linear (solvers.assign, certificate "
        "included) over one dense scipy LSAP, m = 2000 geometric",
        _bl_pair,
    ),
    Pair(
        "bottleneck-linear-scipy/dense-lsap",
        "bottleneck-linear[backend=scipy] (the "
        "scipy-only install's sparse kernel, certificate included) over one dense scipy "
        "LSAP, m = 2000 geometric",
        _bl_scipy_pair,
    ),
    Pair(
        "two-direction/csgraph",
        "two-direction search over scipy csgraph Dijkstra search, "
        "m = 100, 200-vertex random, one thread",
        _paths_pair("csgraph-dijkstra"),
    ),
    *(
        Pair(
            f"two-direction/csgraph-m{m}-n{n}",
            "two-direction search over scipy csgraph Dijkstra search, "
            f"m = {m}, {n}-vertex random, one thread",
            _paths_pair("csgraph-dijkstra", m, n),
        )
        for m, n in ((500, 200), (100, 1000))  # issue #18's other two sizes
    ),
    Pair(
        "two-direction/networkx",
        "two-direction search over networkx Dijkstra search, "
        "m = 100, 200-vertex random, one thread",
        _paths_pair("visibility-dijkstra"),
    ),
    Pair(
        "two-direction-pcm/csgraph-pcm",
        "the whole PCM (visibility graph + search) of "
        "two-direction over that of csgraph Dijkstra, m = 100, 200-vertex random",
        _pcm_pair,
    ),
    Pair(
        "two-direction-all-threads/one-thread",
        "two-direction search on every numba thread "
        "over one thread, m = 500, 200-vertex random (the parallel speed-up)",
        _parallel_pair,
        parallel=True,
    ),
    Pair(
        "elimination/bottleneck-linear",
        "elimination over bottleneck-linear, m = 500 geometric",
        _elimination_pair,
    ),
    Pair(
        "simulator-m500/m50",
        "8 simulator steps at m = 500 over m = 50 (how the step cost grows with m)",
        _simulator_pair,
    ),
]


def _cpu_busy() -> float | None:
    """Seconds of CPU every process has used so far (``/proc/stat``), None off Linux."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(x) for x in fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


@contextlib.contextmanager
def others_busy() -> Iterator[list[float | None]]:
    """How many cores other processes kept busy, on average, while the block ran.

    Yields a one-item list, filled on exit (None where ``/proc/stat`` is not there).
    """
    out: list[float | None] = [None]
    start, own, wall = _cpu_busy(), time.process_time(), time.perf_counter()
    try:
        yield out
    finally:
        end = _cpu_busy()
        if start is not None and end is not None:
            elapsed = time.perf_counter() - wall
            others = (end - start) - (time.process_time() - own)
            out[0] = max(0.0, others / elapsed) if elapsed > 0 else 0.0


def _batched(fn: Callable[[], object], clock: Callable[[], float]) -> tuple[Callable, int]:
    """``fn`` called enough times in a row for one sample to last ``SAMPLE_S``."""
    t = clock()
    fn()
    once = max(clock() - t, 1e-9)
    calls = max(1, int(np.ceil(SAMPLE_S / once)))

    def sample():
        for _ in range(calls):
            fn()

    return sample, calls


def _slowed(fn: Callable[[], object], factor: int) -> Callable[[], object]:
    """``fn`` made ``factor`` times slower by doing its work ``factor`` times."""

    def slow():
        for _ in range(factor):
            result = fn()
        return result

    return slow


def measure_pair(
    method: Callable[[], object],
    yardstick: Callable[[], object],
    rounds: int,
    clock: Callable[[], float] | None = None,
) -> Measured:
    """Median over ``rounds`` of the ratio of ``method``'s time to ``yardstick``'s.

    The two alternate (A B, B A, ...) and each sample batches calls up to
    ``SAMPLE_S``; both are warmed up first (compiled kernels, caches).
    """
    clock = clock or CLOCK
    method()
    yardstick()  # warm-up
    (a, calls_a), (b, calls_b) = _batched(method, clock), _batched(yardstick, clock)
    ta, tb = [], []
    for k in range(rounds):
        for side in ((a, ta), (b, tb))[:: 1 if k % 2 == 0 else -1]:
            t = clock()
            side[0]()
            side[1].append(clock() - t)
    ta_, tb_ = np.array(ta) / calls_a, np.array(tb) / calls_b
    ratios = ta_ / tb_
    return Measured(
        float(np.median(ratios)), float(np.median(ta_)), float(np.median(tb_)), ratios.tolist()
    )


def measure(
    rounds: int = 15,
    pairs=None,
    slow_down: dict[str, tuple[str, int]] | None = None,
    clock: Callable[[], float] | None = None,
) -> dict[str, Measured]:
    """Measure every pair's ratio in this process.

    Parameters
    ----------
    rounds : int
        Alternating rounds per pair; the ratio is their median.
    pairs : list of Pair, optional
        The pairs to measure (default: every pair of :data:`PAIRS`).
    slow_down : dict, optional
        ``{pair name: (side, factor)}``, side ``"method"`` or ``"yardstick"``: that
        side does its work ``factor`` times, to check that the check catches it.
    clock : callable, optional
        The timer (default :data:`CLOCK`).
    """
    slow_down = slow_down or {}
    out = {}
    for pair in pairs or PAIRS:
        method, yardstick = pair.build()
        side, factor = slow_down.get(pair.name, ("method", 1))
        if factor != 1:
            if side == "method":
                method = _slowed(method, factor)
            else:
                yardstick = _slowed(yardstick, factor)
        with limited_threads("all" if pair.parallel else 1), others_busy() as others:
            result = measure_pair(method, yardstick, rounds, clock)
        result.others_cores = others[0]
        result.judged = not pair.parallel or others[0] is None or others[0] < IDLE_CORES
        out[pair.name] = result
    return out


def check(
    measured: dict[str, Measured], baseline: dict[str, float | None], tolerance: float = 0.5
) -> list[str]:
    """Regressions: judged pairs whose ratio left ``[base / (1 + tol), base * (1 + tol)]``.

    The default band (1.5x either way) holds through the load of other processes
    on a shared machine (the ratios are measured to cancel it) and catches a
    method or a yardstick made 2x slower.
    """
    problems = []
    for name, m in measured.items():
        if name not in baseline:
            problems.append(f"{name}: no baseline (rerun with --update to record one)")
            continue
        base = baseline[name]
        if base is None or not m.judged:  # not recorded, or measured on busy cores
            continue
        if m.ratio > base * (1 + tolerance):
            problems.append(
                f"{name}: ratio {m.ratio:.3g} exceeds the baseline {base:.3g} "
                f"by more than {100 * tolerance:.0f} % (the method got slower)"
            )
        elif m.ratio < base / (1 + tolerance):
            problems.append(
                f"{name}: ratio {m.ratio:.3g} is below the baseline {base:.3g} "
                f"/ {1 + tolerance:g} (the yardstick got slower, or the method "
                "faster: record a new baseline)"
            )
    return problems


def machine() -> dict[str, str]:
    """What a baseline was recorded on: the CPU, its cores and the timed packages' versions."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    facts = {"cpu": cpu, "cores": str(os.cpu_count()), "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "numba", "networkx", "shapely"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            facts[pkg] = metadata.version(pkg)
    return facts


def load_baseline(path: Path = BASELINE) -> tuple[dict[str, float | None], dict[str, str]]:
    """The committed baseline: its ratios and the machine they were recorded on.

    Empty if there is no file.  A ratio of ``null`` was not recorded (the machine
    was busy when a parallel pair was measured): that pair is measured, not judged.

    Raises
    ------
    BlabenchError
        If the file is not a regular file, or not a baseline
        (``{"machine": {...}, "ratios": {pair: positive finite number or null}}``).
    """
    if not path.exists():
        return {}, {}
    if not path.is_file():
        raise BlabenchError(f"--baseline {str(path)!r}: not a regular file")
    if path.stat().st_size > _MOST_BYTES:
        raise BlabenchError(
            f"--baseline {str(path)!r}: {path.stat().st_size} bytes, not a "
            f"baseline of ratios (at most {_MOST_BYTES})"
        )
    try:
        base = json.loads(path.read_text())
    except (ValueError, RecursionError) as exc:
        raise BlabenchError(f"{path}: not a baseline of ratios ({exc})") from None
    if not isinstance(base, dict):
        raise BlabenchError(f"{path}: a baseline is a JSON object, got {type(base).__name__}")
    if not isinstance(base.get("ratios"), dict):
        raise BlabenchError(
            f"{path}: no 'ratios' object (a baseline of an older blabench? "
            "record one with --update)"
        )
    for pair, ratio in base["ratios"].items():
        if ratio is not None and (
            isinstance(ratio, bool)
            or not isinstance(ratio, int | float)
            or not math.isfinite(ratio)
            or not ratio > 0
        ):
            raise BlabenchError(
                f"{path}: ratios: {pair}: a ratio must be a positive finite "
                f"number (or null: not recorded), got {ratio!r}"
            )
    recorded = base.get("machine", {})
    if not isinstance(recorded, dict):
        raise BlabenchError(f"{path}: 'machine' must be an object of facts, got {recorded!r}")
    return base["ratios"], recorded


def save_baseline(
    measured: dict[str, Measured], path: Path = BASELINE, old: dict[str, float | None] | None = None
) -> list[str]:
    """Rewrite the baseline with the measured ratios and this machine, atomically.

    A pair measured while other processes kept the cores busy (not ``judged``)
    keeps its ``old`` ratio, or none (``null``) if it had none: a busy machine's
    speed-up is no baseline.  Returns the pairs not recorded from this run.
    """
    from blabench.instance import write_atomic

    old = old or {}
    kept = [k for k, v in measured.items() if not v.judged]
    ratios = {k: round(v.ratio, 4) if v.judged else old.get(k) for k, v in measured.items()}
    write_atomic(path, json.dumps({"machine": machine(), "ratios": ratios}, indent=2) + "\n")
    return kept
