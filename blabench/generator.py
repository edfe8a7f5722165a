"""The instance generator: polygon objects, task-points around them, robots near them.

:func:`generate` is deterministic for a seed on every machine: all randomness
comes from one ``numpy.random.Generator`` and every coordinate is rounded to
``DECIMALS`` places, so the same seed gives a byte-identical file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import shapely
from scipy.spatial import cKDTree

from blabench.errors import InfeasibleError, InvalidInstanceError
from blabench.instance import Instance, Params

__all__ = ["SHAPES", "LAYOUTS", "HEADINGS", "DECIMALS", "generate"]

DECIMALS = 9
LAYOUTS = ("around", "side")
HEADINGS = ("transport", "normal")
_MAX_SCALE_STEPS = 40


# ----------------------------------------------------------------------------- shapes
# Each builder returns the polygon at scale 1, about 4 units across, with
# pockets and channels about 1.2 wide: wide enough for robots of radius 0.15.


def _convex(rng: np.random.Generator, sides: int = 8) -> np.ndarray:
    t = 2 * np.pi * np.arange(sides) / sides
    return 2.0 * np.c_[np.cos(t), np.sin(t)]


def _star(rng: np.random.Generator, vertices: int = 16) -> np.ndarray:
    t = 2 * np.pi * np.arange(vertices) / vertices
    r = 2.0 * rng.uniform(0.45, 1.0, vertices)
    return np.c_[r * np.cos(t), r * np.sin(t)]


def _comb(rng: np.random.Generator, teeth: int = 4) -> np.ndarray:
    tooth, gap, height, base = 0.6, 1.2, 1.8, 0.8
    width = teeth * tooth + (teeth - 1) * gap
    pts = [(0.0, 0.0), (width, 0.0)]  # the base, then the teeth from right to left
    for k in reversed(range(teeth)):
        x0 = k * (tooth + gap)
        pts += [(x0 + tooth, base + height), (x0, base + height)]
        if k:
            pts += [(x0, base), (x0 - gap, base)]
    return np.array(pts) - [width / 2, (base + height) / 2]


def _spiral(rng: np.random.Generator, turns: float = 2.0) -> np.ndarray:
    wall, channel = 0.5, 1.2
    pitch = wall + channel
    n_seg = max(2, round(4 * turns))
    dirs = np.array([(1, 0), (0, 1), (-1, 0), (0, -1)], dtype=float)
    lengths = pitch * (np.arange(n_seg) // 2 + 1)
    pts = np.vstack([[0.0, 0.0], np.cumsum(dirs[np.arange(n_seg) % 4] * lengths[:, None], axis=0)])
    arm = shapely.buffer(shapely.LineString(pts), wall / 2, cap_style="flat", join_style="mitre")
    v = np.asarray(arm.exterior.coords)[:-1]
    return v - v.mean(axis=0)


def _hook(rng: np.random.Generator) -> np.ndarray:
    # A G: a C of thickness t whose lower arm turns up into a lip, leaving a pocket.
    w, h, t, lip = 4.0, 4.0, 0.8, 1.6
    pts = [(0, 0), (w, 0), (w, lip), (w - t, lip), (w - t, t), (t, t), (t, h - t), (w, h - t),
           (w, h), (0, h)]
    return np.array(pts, dtype=float) - [w / 2, h / 2]


def _cross(rng: np.random.Generator, arm: float = 1.6) -> np.ndarray:
    a = 0.7  # half the arm width
    b = a + arm
    pts = [(a, -b), (a, -a), (b, -a), (b, a), (a, a), (a, b), (-a, b), (-a, a), (-b, a),
           (-b, -a), (-a, -a), (-a, -b)]
    return np.array(pts, dtype=float)


def _random(rng: np.random.Generator, vertices: int = 60) -> np.ndarray:
    """A random simple polygon that is in general not star-shaped.

    A smooth random star-shaped curve is swirled (each point turned by an angle
    that grows with its radius), which keeps it simple but curls its lobes
    round each other; draws whose chords cross are redrawn.
    """
    if vertices < 3:
        raise InvalidInstanceError(
            f"a polygon needs at least 3 vertices, got {vertices}", field="vertices",
            value=vertices,
        )
    t = 2 * np.pi * np.arange(vertices) / vertices
    freqs = np.arange(1, 6)
    for _ in range(1000):
        amp = rng.uniform(0, 1, freqs.size) / freqs
        phase = rng.uniform(0, 2 * np.pi, freqs.size)
        r = (amp[:, None] * np.cos(freqs[:, None] * t + phase[:, None])).sum(axis=0)
        r += rng.normal(0, 0.03 * np.ptp(r), vertices)
        r = 0.35 + 0.65 * (r - r.min()) / np.ptp(r)
        twist = rng.uniform(1.5, 3.0) * rng.choice([-1, 1])
        a = t + twist * r
        v = 2.0 * np.c_[r * np.cos(a), r * np.sin(a)]
        if shapely.Polygon(v).is_valid:
            return v
    raise InfeasibleError(  # pragma: no cover - practically unreachable
        f"no simple random polygon with {vertices} vertices found", field="vertices",
        value=vertices,
    )


SHAPES: dict[str, Callable[..., np.ndarray]] = {
    "convex": _convex,
    "star": _star,
    "comb": _comb,
    "spiral": _spiral,
    "hook": _hook,
    "cross": _cross,
    "random": _random,
}
"""Shape name → builder ``(rng, **shape_options) -> (n, 2)`` at scale 1."""

_SHAPE_OPTIONS = {"convex": {"sides"}, "star": {"vertices"}, "comb": {"teeth"},
                  "spiral": {"turns"}, "hook": set(), "cross": {"arm"}, "random": {"vertices"}}


# ----------------------------------------------------------------------------- placement


def _place_tasks(poly: shapely.Polygon, m: int, params: Params, margin: float, heading: str,
                 transport: float) -> np.ndarray:
    """M task-points equally spaced by arc length on the offset curve, or raise."""
    dr = params.DR
    ring = shapely.buffer(poly, dr + margin, quad_segs=16).exterior
    need = 2 * dr + margin
    if ring.length / m < need:
        raise InfeasibleError(
            f"object too small for m={m} task-points: its offset curve is {ring.length:.4g} long, "
            f"room for at most {int(ring.length // need)} at spacing {need:g}",
            field="robots", value=m,
        )
    s = (np.arange(m) + 0.5) * ring.length / m
    xy = shapely.get_coordinates(shapely.line_interpolate_point(ring, s))
    if m > 1:
        d, _ = cKDTree(xy).query(xy, k=2)
        if d[:, 1].min() < 2 * dr * (1 + 1e-6) + margin / 2:
            raise InfeasibleError(
                f"object too small for m={m} task-points: points on opposite walls of a pocket "
                f"come {d[:, 1].min():.4g} apart, less than 2 DR", field="robots", value=m,
            )
    if heading == "transport":
        theta = np.full(m, transport)
    else:
        boundary = poly.exterior
        foot = shapely.get_coordinates(
            shapely.line_interpolate_point(boundary, shapely.line_locate_point(
                boundary, shapely.points(xy)))
        )
        theta = np.arctan2(xy[:, 1] - foot[:, 1], xy[:, 0] - foot[:, 0])
    return np.c_[xy, theta]


_GRID_BLOCK = 1 << 22  # grid points per block of rows (~200 MB of temporaries)


def _place_robots(poly: shapely.Polygon, m: int, params: Params, band: tuple[float, float],
                  layout: str, side: float, rng: np.random.Generator) -> np.ndarray:
    """M robots in the band round the object, on a jittered grid so they never overlap."""
    gap = 2 * params.DR + 0.1
    pitch = 1.5 * gap
    jitter = (pitch - gap) / 2  # neighbours stay at least `gap` apart
    region = shapely.difference(shapely.buffer(poly, band[1]), shapely.buffer(poly, band[0]))
    shapely.prepare(region)
    x0, y0, x1, y1 = region.bounds
    xs, ys = np.arange(x0, x1, pitch), np.arange(y0, y1, pitch)
    # The grid covers the bounding box, of area ~m^2 (the object grows with m), the band
    # only ~m: a block of rows at a time keeps memory ~m (drawn in blocks, the jitter is
    # the same stream as drawn at once).
    block = max(1, _GRID_BLOCK // len(xs))
    kept = []
    for start in range(0, len(ys), block):
        gx, gy = np.meshgrid(xs, ys[start:start + block])
        pts = np.c_[gx.ravel(), gy.ravel()] + rng.uniform(-jitter, jitter, (gx.size, 2))
        kept.append(pts[shapely.contains_xy(region, pts[:, 0], pts[:, 1])])
    cells = np.concatenate(kept)
    if layout == "side":
        toward = np.array([math.cos(side), math.sin(side)])
        proj = (cells - np.asarray(poly.centroid.coords[0])) @ toward
        cells = cells[proj > 0]
        cells = cells[np.argsort(-proj[proj > 0], kind="stable")[: math.ceil(1.5 * m)]]
    if len(cells) < m:
        raise InfeasibleError(
            f"no room for m={m} robots in the band {band[0]:g}-{band[1]:g} from the object "
            f"(layout {layout!r}): at most {len(cells)} fit", field="robots", value=m,
        )
    chosen = cells[np.sort(rng.choice(len(cells), size=m, replace=False))]
    return np.c_[chosen, rng.uniform(-np.pi, np.pi, m)]


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise InvalidInstanceError(
            f"must be one of {', '.join(choices)}, got {value!r}", field=name, value=value
        )


def generate(
    shape: str,
    robots: int,
    seed: int = 0,
    *,
    layout: str = "around",
    heading: str = "transport",
    transport: float = 0.0,
    band: tuple[float, float] = (0.5, 3.0),
    side: float = math.pi,
    scale: float | None = None,
    task_margin: float = 0.05,
    params: Params | None = None,
    **shape_options: Any,
) -> Instance:
    """Generate a formation instance.

    Parameters
    ----------
    shape : {'convex', 'star', 'comb', 'spiral', 'hook', 'cross', 'random'}
        The object.  Shape options: ``sides`` (convex), ``vertices`` (star,
        random; random takes 1000 and more), ``teeth`` (comb), ``turns``
        (spiral), ``arm`` (cross).
    robots : int
        m, the number of robots and of task-points (at least 1).
    seed : int
        Seed of the one random generator everything is drawn from.
    layout : {'around', 'side'}
        Robots all round the object, or clustered on the side ``side`` faces.
    heading : {'transport', 'normal'}
        Task-point headings: all along the transport direction, or along the
        outward normal of the object.
    transport : float
        Transport direction in radians.
    band : (float, float)
        Robots stand between these distances from the object's boundary.
    side : float
        Direction (radians, from the object's centroid) of the robots' side for
        ``layout='side'``.
    scale : float, optional
        Size factor of the object (1 is about 4 units across).  By default the
        first scale in steps of 25 % from 1 found to hold m task-points; a given
        scale that is too small raises :class:`~blabench.errors.InfeasibleError`.
    task_margin : float
        Task-points lie DR + task_margin from the object, at least 2 DR +
        task_margin apart along the offset curve.
    params : Params, optional
        Robot parameters (the paper's by default).

    Returns
    -------
    Instance
        Named ``{shape}-m{m}-s{seed}`` (with ``-side`` for the side layout);
        ``meta`` records the generator, seed and every option.

    Raises
    ------
    InvalidInstanceError
        On an unknown shape, layout, heading or option, or a bad count.
    InfeasibleError
        If the object (at a given ``scale``) is too small for m.
    """
    params = params or Params()
    if isinstance(robots, bool) or not isinstance(robots, int | np.integer) or robots < 1:
        raise InvalidInstanceError(f"must be an integer >= 1, got {robots!r}", field="robots",
                                   value=robots)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidInstanceError(f"must be an integer >= 0, got {seed!r}", field="seed",
                                   value=seed)
    _check_choice("layout", layout, LAYOUTS)
    _check_choice("heading", heading, HEADINGS)
    _check_choice("shape", shape, tuple(SHAPES))
    unknown = set(shape_options) - _SHAPE_OPTIONS[shape]
    if unknown:
        key = sorted(unknown)[0]
        raise InvalidInstanceError(
            f"unknown option {key!r} for shape {shape!r} "
            f"(options: {', '.join(sorted(_SHAPE_OPTIONS[shape])) or 'none'})",
            field=key, value=shape_options[key],
        )
    if not (0 < band[0] < band[1]) or band[0] < params.DR:
        raise InvalidInstanceError(
            f"must be two distances with DR <= near < far, got {band!r}", field="band", value=band
        )
    m = int(robots)
    rng = np.random.default_rng(seed)
    base = _round(SHAPES[shape](rng, **shape_options))
    current = 1.0 if scale is None else float(scale)
    for _ in range(_MAX_SCALE_STEPS):
        poly = shapely.Polygon(_round(current * base))
        try:
            tasks = _place_tasks(poly, m, params, task_margin, heading, transport)
            break
        except InfeasibleError:
            if scale is not None:
                raise
            ring = shapely.buffer(poly, params.DR + task_margin).exterior.length
            grow = 1.1 * m * (2 * params.DR + task_margin) / ring
            current = round(current * 1.25 ** max(1, math.ceil(math.log(grow, 1.25))), 6)
    else:  # pragma: no cover - 40 steps of 25 % cover any m that fits in memory
        raise InfeasibleError(f"no scale holds m={m} task-points", field="robots", value=m)
    robot_poses = _place_robots(poly, m, params, band, layout, side, rng)
    options = {"layout": layout, "heading": heading, "transport": transport, "band": list(band),
               "side": side, "scale": current, "task_margin": task_margin, **shape_options}
    name = f"{shape}-m{m}-s{seed}" + ("-side" if layout == "side" else "")
    return Instance(
        object=np.asarray(poly.exterior.coords)[:-1],
        robots=_round(robot_poses),
        tasks=_round(tasks),
        params=params,
        name=name,
        meta={"generator": "blabench.generate", "shape": shape, "seed": int(seed),
              "options": options},
    )


def _round(a: np.ndarray) -> np.ndarray:
    # Rounding makes files identical across machines whose libm differ in the last bit.
    return np.round(np.asarray(a, dtype=float), DECIMALS) + 0.0
