"""How often the two-direction variants err: the table on the two-direction docs page.

Runs every two-direction variant on the paper's stored instances (``instances/paper/``)
and counts the PCM entries longer than scipy's csgraph Dijkstra on the same
visibility graph (by more than 1e-9)::

    python docs/scripts/variant_errors.py

Prints one Markdown row per instance, then the totals.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import blabench
import solvers
from blabench.visgraph import visibility_graph

VARIANTS = ("two-direction", "two-direction[variant=literal]", "two-direction[variant=paper-order]")


def main() -> None:
    """Print the table."""
    folder = Path(__file__).resolve().parents[2] / "instances" / "paper"
    print("| instance | m | n | " + " | ".join(f"{v}: wrong, worst" for v in VARIANTS) + " |")
    totals = {v: [0, 0, 0.0] for v in VARIANTS}
    for path in sorted(folder.glob("*.json")):
        inst = blabench.load_instance(path)
        graph = visibility_graph(inst)
        ref = solvers.path_costs(inst, "csgraph-dijkstra", graph=graph).lengths
        cells = []
        for v in VARIANTS:
            err = solvers.path_costs(inst, v, graph=graph).lengths - ref
            wrong, worst = int((err > 1e-9).sum()), float(np.abs(err).max())
            t = totals[v]
            t[0], t[1], t[2] = t[0] + wrong, t[1] + err.size, max(t[2], worst)
            cells.append(f"{wrong}, {worst:.3g}")
        print(f"| {path.stem} | {inst.m} | {inst.n_vertices} | " + " | ".join(cells) + " |")
    print(
        "| all | | | "
        + " | ".join(f"{w} of {n}, {worst:.3g}" for w, n, worst in totals.values())
        + " |"
    )


if __name__ == "__main__":
    main()
