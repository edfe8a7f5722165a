"""Same-run speed ratios of the key method pairs, checked against a committed baseline.

A shared, noisy machine swings absolute timings by ±50 %, so only ratios of
two methods timed in the same process, interleaved, are compared; a check
fails when a ratio grew beyond ``tolerance`` times its baseline.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blabench.errors import BlabenchError

__all__ = ["PAIRS", "measure", "check", "BASELINE"]

BASELINE = Path(__file__).resolve().parents[1] / "tests" / "benchmarks" / "ratios-baseline.json"


@dataclass(frozen=True)
class Pair:
    """A ratio: the time of a blabench method over its yardstick, both set up by ``build``.

    ``build`` returns (method, yardstick); a slower method raises the ratio.
    """

    name: str
    what: str
    build: Callable[[], tuple[Callable[[], object], Callable[[], object]]]


def _paths_pair():
    import blabench
    import solvers
    from blabench.visgraph import visibility_graph

    inst = blabench.generate("random", robots=100, seed=1, vertices=200)
    graph = visibility_graph(inst)
    fast, slow = solvers.get("paths", "two-direction"), solvers.get("paths", "visibility-dijkstra")
    fast.prepare(inst, graph)
    slow.prepare(inst, graph)
    return fast.solve, slow.solve


def _geometric(m, seed=0):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 10, (m, 2)), rng.uniform(0, 10, (m, 2))
    return np.linalg.norm(a[:, None] - b[None], axis=-1)


def _bl_pair():
    from scipy.optimize import linear_sum_assignment

    import solvers

    cost = _geometric(2000)
    return (lambda: solvers.assign(cost, "bottleneck-linear")), (
        lambda: linear_sum_assignment(cost))


def _elimination_pair():
    import solvers

    cost = _geometric(500)
    return (lambda: solvers.assign(cost, "elimination")), (
        lambda: solvers.assign(cost, "bottleneck-linear"))


def _simulator_pair():
    import blabench
    import solvers

    runs = []
    for m in (500, 50):
        inst = blabench.generate("convex", robots=m, seed=1, layout="side")
        pc = solvers.path_costs(inst, "two-direction")
        a = solvers.assign(pc.lengths, "bottleneck-linear")
        runs.append(lambda inst=inst, a=a, pc=pc: blabench.simulate(inst, a, pc, max_steps=20))
    return runs[0], runs[1]


PAIRS = [
    Pair("bottleneck-linear/dense-lsap", "bottleneck-linear (solvers.assign) over one dense "
         "scipy LSAP, m = 2000 geometric (target <= 1.5)", _bl_pair),
    Pair("two-direction/networkx", "two-direction search over networkx Dijkstra search, m = 100, "
         "200-vertex random (target <= 1/3)", _paths_pair),
    Pair("elimination/bottleneck-linear", "elimination over bottleneck-linear, m = 500 "
         "geometric", _elimination_pair),
    Pair("simulator-m500/m50", "20 simulator steps at m = 500 over m = 50 (how the step cost "
         "grows with m)", _simulator_pair),
]


def _median_ratio(slow, fast, repeats: int) -> tuple[float, float, float]:
    """Median time of ``slow`` (the method) over that of ``fast`` (the yardstick)."""
    slow()
    fast()  # warm-up (compiled kernels, caches)
    ts, tf = [], []
    for _ in range(repeats):  # interleaved, so a noisy spell hits both
        t = time.perf_counter()
        slow()
        ts.append(time.perf_counter() - t)
        t = time.perf_counter()
        fast()
        tf.append(time.perf_counter() - t)
    return float(np.median(ts) / np.median(tf)), float(np.median(ts)), float(np.median(tf))


def measure(repeats: int = 5, pairs=None) -> dict[str, dict[str, float]]:
    """Measure every pair's ratio of medians in this process."""
    out = {}
    for pair in pairs or PAIRS:
        slow, fast = pair.build()
        ratio, ts, tf = _median_ratio(slow, fast, repeats)
        out[pair.name] = {"ratio": ratio, "slow_s": ts, "fast_s": tf}
    return out


def check(measured: dict[str, dict[str, float]], baseline: dict[str, float],
          tolerance: float = 1.0) -> list[str]:
    """Regressions: pairs whose ratio exceeds ``(1 + tolerance)`` times the baseline.

    The default tolerance (a ratio twice the baseline) stays quiet through the
    ±50 % swings of a shared machine and still catches a real slow-down.
    """
    problems = []
    for name, m in measured.items():
        base = baseline.get(name)
        if base is None:
            problems.append(f"{name}: no baseline (rerun with --update to record one)")
        elif m["ratio"] > base * (1 + tolerance):
            problems.append(f"{name}: ratio {m['ratio']:.3g} exceeds the baseline {base:.3g} by "
                            f"more than {100 * tolerance:.0f} %")
    return problems


def load_baseline(path: Path = BASELINE) -> dict[str, float]:
    """The committed baseline ratios (empty if there is none).

    Raises
    ------
    BlabenchError
        If the file is not a JSON object of ratios.
    """
    if not path.is_file():
        return {}
    try:
        base = json.loads(path.read_text())
    except ValueError as exc:
        raise BlabenchError(f"{path}: not a baseline of ratios ({exc})") from None
    if not isinstance(base, dict):
        raise BlabenchError(f"{path}: a baseline is a JSON object of ratios, "
                            f"got {type(base).__name__}")
    for pair, ratio in base.items():
        if isinstance(ratio, bool) or not isinstance(ratio, int | float):
            raise BlabenchError(f"{path}: {pair}: a ratio must be a number, got {ratio!r}")
    return base


def save_baseline(measured: dict[str, dict[str, float]], path: Path = BASELINE) -> None:
    """Rewrite the baseline with the measured ratios."""
    path.write_text(json.dumps({k: round(v["ratio"], 4) for k, v in measured.items()},
                               indent=2) + "\n")
