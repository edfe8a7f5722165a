"""Make the hand-drawn motion fixtures of this folder (see README.md); deterministic.

    python tests/data/motion/make_fixtures.py [OUTPUT_FOLDER]   # default: this folder

Five objects the generator cannot make, each with the paper's parameters and m robots
in two layouts (``around``, ``side``), and the ``side`` instance scaled by 0.01 and by
1e4 (every coordinate and DR, SR, DS).  Task-points placed by hand where the object is
hard (level pairs on the walls of a slot, the corners under a castle's bar) lie
``DR + MARGIN`` from the walls; the rest line the object's offset curve, spread as
evenly as spacing allows.  Robots come from the generator's own ``_place_robots``
(seeded), which keeps them out of regions a disc cannot reach.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import shapely
from scipy.spatial.distance import cdist

from blabench.generator import _place_robots, narrowest_slot
from blabench.instance import Instance, Params, save_instance

HERE = Path(__file__).resolve().parent
PARAMS = Params()  # the paper's: DR 0.15, SR 0.24, DS 1.2
DR = PARAMS.DR
MARGIN = 0.05
OFF = DR + MARGIN  # a task-point's distance from the wall it lines
SPACING = 2 * DR + MARGIN  # the least distance between task-points here
SCALES = (0.01, 1e4)


def _rotated(points, degrees: float) -> np.ndarray:
    t = math.radians(degrees)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return np.asarray(points, dtype=float) @ rot.T


def _line_the_rest(poly: shapely.Polygon, fixed: list, m: int) -> np.ndarray:
    """``fixed`` and m - len(fixed) more points on the offset curve, spread evenly.

    Points are taken greedily along the curve (from its point nearest the lowest-left
    corner of the object, so that the start does not depend on GEOS), keeping a
    distance D from every point taken; D is the largest that still yields enough.
    """
    ring = shapely.buffer(poly, OFF, quad_segs=16).exterior
    x0, y0, _, _ = poly.bounds
    start = shapely.line_locate_point(ring, shapely.Point(x0, y0))
    s = (start + np.linspace(0, ring.length, 3000, endpoint=False)) % ring.length
    cand = shapely.get_coordinates(shapely.line_interpolate_point(ring, s))
    fixed = np.asarray(fixed, dtype=float).reshape(-1, 2)
    between = cdist(cand, cand)
    to_fixed = cdist(fixed, cand).min(axis=0) if len(fixed) else np.full(len(cand), np.inf)

    def greedy(d: float) -> list[int]:
        blocked, taken = to_fixed < d, []
        for i in range(len(cand)):
            if not blocked[i]:
                taken.append(i)
                blocked |= between[i] < d
        return taken

    need = m - len(fixed)
    lo, hi = SPACING, ring.length
    if len(greedy(lo)) < need:
        raise ValueError(f"no room for {m} task-points")
    for _ in range(30):  # bisection on D: the most even spread that holds m
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if len(greedy(mid)) >= need else (lo, mid)
    return np.r_[fixed, cand[greedy(lo)[:need]]]


# ----------------------------------------------------------------------------- objects
# Each returns the polygon, the task-points placed by hand, m and the side robots take.


def slot():
    """A block with a step cut in its right side and one slot from the top, tilted 20
    degrees, just wide enough (narrowest_slot) for task-points level on both walls."""
    w = narrowest_slot(DR, MARGIN)  # 0.725001: level pairs 0.325001 apart
    a, b = 1.6, 1.6 + w
    poly = [
        (0, 0),
        (4, 0),
        (4, 1.0),
        (3.2, 1.0),
        (3.2, 1.8),
        (4, 1.8),
        (4, 2.4),
        (b, 2.4),
        (b, 0.6),
        (a, 0.6),
        (a, 2.4),
        (0, 2.4),
    ]
    hand = [(x, y) for y in np.arange(0.6 + OFF, 2.4 - 0.1, SPACING) for x in (a + OFF, b - OFF)]
    return _rotated(poly, 20), _rotated(hand, 20), 24, -math.pi / 2


def fork():
    """A handle off the centre under a crossbar with three prongs of unequal length,
    1.0 and 1.4 apart, all tilted 15 degrees: the generator's fork has equal prongs
    and gaps."""
    poly = [
        (1.4, -1.8),
        (2.0, -1.8),
        (2.0, 0),
        (3.9, 0),
        (3.9, 2.2),
        (3.4, 2.2),
        (3.4, 0.6),
        (2.0, 0.6),
        (2.0, 2.8),
        (1.5, 2.8),
        (1.5, 0.6),
        (0.5, 0.6),
        (0.5, 1.8),
        (0, 1.8),
        (0, 0),
        (1.4, 0),
    ]
    return _rotated(poly, -15), [], 20, math.pi


def teeth():
    """Five teeth of unequal height (1.4-2.6) and width, one with a slanted top, over
    gaps 0.9-1.5 wide (the generator's teeth are equal in width, their gaps 1.2)."""
    poly = [
        (0, 0),
        (7.8, 0),
        (7.8, 2.0),
        (7.3, 2.0),
        (7.3, 0.8),
        (6.1, 0.8),
        (6.1, 1.7),
        (5.3, 1.2),
        (5.3, 0.8),
        (4.3, 0.8),
        (4.3, 2.6),
        (3.8, 2.6),
        (3.8, 0.8),
        (2.3, 0.8),
        (2.3, 1.4),
        (1.5, 1.4),
        (1.5, 0.8),
        (0.6, 0.8),
        (0.6, 2.3),
        (0, 2.3),
    ]
    return np.asarray(poly, float) - [3.9, 1.3], [], 26, math.pi / 2


def ring():
    """A square ring, walls 0.9 thick, entered through a mouth 0.8 wide off its centre
    line: a disc passes, task-points line the mouth and the inside (the generator's
    ring is round, its mouth centred)."""
    lo, hi = 2.2, 3.0  # the mouth, in the right wall of [0, 4.2]^2
    poly = [
        (0, 0),
        (4.2, 0),
        (4.2, lo),
        (3.3, lo),
        (3.3, 0.9),
        (0.9, 0.9),
        (0.9, 3.3),
        (3.3, 3.3),
        (3.3, hi),
        (4.2, hi),
        (4.2, 4.2),
        (0, 4.2),
    ]
    return np.asarray(poly, float) - 2.1, [], 22, math.pi


def castle():
    """A bar over three posts, with notches 0.9 wide between them and overhangs 0.6.

    In each notch a task-point on its top edge (the bar's underside) between two on
    the walls just below the corners: robots on those two leave 0.2 between their
    discs, less than 2 DR, so they seal the top-edge task-point off.  Under each
    overhang a task-point in the corner and one further out on the bar's underside.
    """
    post, notch, over, length, bar = 0.5, 0.9, 0.6, 1.4, 0.7
    xs = [over + k * (post + notch) for k in range(3)]
    total = 2 * over + 3 * post + 2 * notch
    poly = [(0, length)]
    for x0 in xs:
        poly += [(x0, length), (x0, 0), (x0 + post, 0), (x0 + post, length)]
    poly += [(total, length), (total, length + bar), (0, length + bar)]
    y = length - OFF  # the row just under the bar
    drop = math.sqrt(SPACING**2 - (notch / 2 - OFF) ** 2)  # the corner ones, SPACING away
    hand = []
    for x0 in xs[:2]:
        left, right = x0 + post, x0 + post + notch
        hand += [((left + right) / 2, y), (left + OFF, y - drop), (right - OFF, y - drop)]
    hand += [
        (over - OFF, y),
        (over - OFF - SPACING, y),
        (total - over + OFF, y),
        (total - over + OFF + SPACING, y),
    ]
    shift = np.array([total / 2, (length + bar) / 2])
    return np.asarray(poly, float) - shift, np.asarray(hand) - shift, 28, -math.pi / 2


OBJECTS = {"slot": slot, "fork": fork, "teeth": teeth, "ring": ring, "castle": castle}


def _scaled(inst: Instance, factor: float, name: str) -> Instance:
    def sc(a):  # 12 significant digits: readable, and exact to far below the rounding rules
        return np.array([[float(f"{v * factor:.12g}") for v in row] for row in a])

    def poses(a):
        return np.c_[sc(a[:, :2]), a[:, 2]]

    params = Params(**{k: float(f"{getattr(PARAMS, k) * factor:.12g}") for k in ("DR", "SR", "DS")})
    return Instance(
        sc(inst.object),
        poses(inst.robots),
        poses(inst.tasks),
        params,
        name,
        {**inst.meta, "scale": factor},
    )


def build() -> dict[str, Instance]:
    """Every fixture by file name."""
    out = {}
    for seed, (key, make) in enumerate(OBJECTS.items()):
        verts, hand, m, side = make()
        poly = shapely.Polygon(np.round(verts, 9))
        tasks = np.round(_line_the_rest(poly, list(hand), m), 9)
        for layout in ("around", "side"):
            rng = np.random.default_rng(seed)
            robots = _place_robots(poly, m, PARAMS, (0.5, 3.0), layout, side, rng)
            name = f"{key}-{layout}"
            meta = {
                "generator": "tests/data/motion/make_fixtures.py",
                "object": key,
                "layout": layout,
                "side": side,
                "seed": seed,
                "scale": 1,
                "hand_placed_tasks": len(hand),
            }
            out[name] = Instance(
                np.asarray(poly.exterior.coords)[:-1],
                np.round(robots, 9),
                np.c_[tasks, np.zeros(m)],
                PARAMS,
                f"motion/{name}",
                meta,
            )
        for factor in SCALES:
            name = f"{key}-side-x{factor:g}"
            out[name] = _scaled(out[f"{key}-side"], factor, f"motion/{name}")
    return out


def main(folder: Path = HERE) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return [save_instance(inst, folder / f"{name}.json") for name, inst in build().items()]


if __name__ == "__main__":
    for path in main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE):
        print(path)
