"""The instance generator: polygon objects, task-points around them, robots near them.

:func:`generate` is deterministic for a seed on every machine: all randomness
comes from one ``numpy.random.Generator`` and every coordinate is rounded to
``DECIMALS`` places, so the same seed gives a byte-identical file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import shapely
from scipy.spatial import cKDTree

from blabench.errors import InfeasibleError, InvalidInstanceError
from blabench.instance import Instance, Params, _closed_off
from blabench.routes import TIGHT_GAP

__all__ = [
    "SHAPES",
    "LAYOUTS",
    "HEADINGS",
    "DECIMALS",
    "MAX_ROBOTS",
    "MAX_BAND_CELLS",
    "max_grid_work",
    "narrowest_slot",
    "OPTION_LIMITS",
    "SHAPE_OPTIONS",
    "generate",
]

DECIMALS = 9
LAYOUTS = ("around", "side")
HEADINGS = ("transport", "normal")
_MAX_SCALE_STEPS = 40


# ----------------------------------------------------------------------------- shapes


class _Fit(NamedTuple):
    """What a builder of :data:`_FITTED` is told: the scale and the robots' size."""

    scale: float
    dr: float
    margin: float  # task_margin


def _task_gap(dr: float, margin: float) -> float:
    """The least distance :func:`_place_tasks` allows between two task-points."""
    return 2 * dr * (1 + 1e-6) + margin / 2


def narrowest_slot(dr: float, margin: float) -> float:
    """The narrowest slot a disc of radius ``dr`` enters with task-points on both walls.

    Task-points lie ``dr + margin`` from each wall, so two level on opposite walls are
    ``width - 2 (dr + margin)`` apart, and :func:`_place_tasks` needs that to be at least
    ``2 dr (1 + 1e-6) + margin / 2``: the width is ``4 dr + 2.5 margin`` and a hair,
    rounded up to 1e-6 (0.725001 for the paper's DR = 0.15 and task_margin 0.05).
    A narrower slot is refused when task-points come level on its walls.
    """
    return math.ceil((2 * (dr + margin) + _task_gap(dr, margin)) * (1 + 1e-7) * 1e6) / 1e6


# Each builder returns the polygon at scale 1, about 4 units across, with
# pockets and channels about 1.2 wide: wide enough for robots of radius 0.15.
# The hard shapes (slot, fork, teeth, ring, castle) are those outside testers drew:
# slot and castle are built at the scale tried (_FITTED), their slots and notches as
# narrow in scene units as the robots allow, however large the object grows.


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
    pts = [
        (0, 0),
        (w, 0),
        (w, lip),
        (w - t, lip),
        (w - t, t),
        (t, t),
        (t, h - t),
        (w, h - t),
        (w, h),
        (0, h),
    ]
    return np.array(pts, dtype=float) - [w / 2, h / 2]


def _cross(rng: np.random.Generator, arm: float = 1.6) -> np.ndarray:
    a = 0.7  # half the arm width
    b = a + arm
    pts = [
        (a, -b),
        (a, -a),
        (b, -a),
        (b, a),
        (a, a),
        (a, b),
        (-a, b),
        (-a, a),
        (-b, a),
        (-b, -a),
        (-a, -a),
        (-a, -b),
    ]
    return np.array(pts, dtype=float)


def _random(rng: np.random.Generator, vertices: int = 60) -> np.ndarray:
    """A random simple polygon that is in general not star-shaped.

    A smooth random star-shaped curve is swirled (each point turned by an angle
    that grows with its radius), which keeps it simple but curls its lobes
    round each other; draws whose chords cross are redrawn.
    """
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
        f"no simple random polygon with {vertices} vertices found",
        field="vertices",
        value=vertices,
    )


def _teeth(rng: np.random.Generator, teeth: int = 4) -> np.ndarray:
    """A comb whose teeth have unequal heights, each drawn from 0.4-2.4.

    Its pockets have unequal depth; a short tooth leaves a step between deep pockets.
    """
    tooth, gap, base = 0.6, 1.2, 0.8
    heights = rng.uniform(0.4, 2.4, teeth).round(3)
    width = teeth * tooth + (teeth - 1) * gap
    pts = [(0.0, 0.0), (width, 0.0)]
    for k in reversed(range(teeth)):
        x0 = k * (tooth + gap)
        pts += [(x0 + tooth, base + heights[k]), (x0, base + heights[k])]
        if k:
            pts += [(x0, base), (x0 - gap, base)]
    return np.array(pts) - [width / 2, base]


def _fork(rng: np.random.Generator, prongs: int = 3) -> np.ndarray:
    """A handle under a crossbar that carries ``prongs`` prongs, 1.2 apart (the pockets)."""
    prong, gap, length, bar, handle, grip = 0.5, 1.2, 2.0, 0.6, 0.6, 1.6
    width = prongs * prong + (prongs - 1) * gap
    h0, h1 = (width - handle) / 2, (width + handle) / 2
    pts = [(h0, 0.0), (h1, 0.0), (h1, grip), (width, grip)]  # the handle, the bar's right
    for k in reversed(range(prongs)):
        x0 = k * (prong + gap)
        pts += [(x0 + prong, grip + bar + length), (x0, grip + bar + length)]
        if k:
            pts += [(x0, grip + bar), (x0 - gap, grip + bar)]
    pts += [(0.0, grip), (h0, grip)]
    return np.array(pts) - [width / 2, (grip + bar + length) / 2]


def _ring(rng: np.random.Generator, mouth: float = 1.2) -> np.ndarray:
    """A round C (48-gon arcs, radii 2 and 1.3) entered through a straight cut ``mouth`` wide.

    A mouth of at least 2.00006 DR (:data:`~blabench.routes.TIGHT_GAP`) lets a disc in;
    from 2 (DR + task_margin) up the task-points line the inside too; below it the inside
    is closed off (no robot is placed there).
    """
    r_out, r_in, n = 2.0, 1.3, 48
    a_out, a_in = math.asin(mouth / 2 / r_out), math.asin(mouth / 2 / r_in)
    t_out = np.linspace(a_out, 2 * np.pi - a_out, n + 1)
    t_in = np.linspace(2 * np.pi - a_in, a_in, n + 1)
    return np.r_[
        r_out * np.c_[np.cos(t_out), np.sin(t_out)], r_in * np.c_[np.cos(t_in), np.sin(t_in)]
    ]


def _fitted_defaults(shape: str, dr: float, margin: float) -> dict[str, float]:
    """The widths in scene units a fitted shape takes unless given, set against DR."""
    if shape == "slot":
        return {"width": narrowest_slot(dr, margin)}
    return {"notch": round(5 * dr + 2.25 * margin, 9)}  # castle


def _check_slot_width(options: dict[str, Any], dr: float, margin: float) -> None:
    """Refuse a slot or notch between 2 (DR + margin) and :func:`narrowest_slot` wide.

    Task-points enter it but, level on its two walls, come closer than
    :func:`_place_tasks` allows; growing the object would not widen it.
    """
    key, what = ("width", "slot") if "width" in options else ("notch", "notch")
    w, lo, hi = options[key], 2 * (dr + margin), narrowest_slot(dr, margin)
    if lo <= w < hi:
        raise InfeasibleError(
            f"task-points enter a {what} {w:g} wide but, level on its two walls, come closer "
            f"than 2 DR + task_margin / 2: give at least {hi:g} (narrowest_slot), or less than "
            f"2 (DR + task_margin) = {lo:g} for one they stay out of",
            field=key,
            value=w,
        )


def _slot(
    rng: np.random.Generator, fit: _Fit, slots: int = 2, width: float | None = None
) -> np.ndarray:
    """A block 2 high cut from the top by ``slots`` slots 1.4 deep, between walls 1 thick.

    Built at the scale (``fit``): the slots' ``width`` is in scene units and does not
    grow with the object; by default the narrowest where task-points line both walls
    (:func:`narrowest_slot`: 0.725 for the paper's DR and the default task_margin).
    """
    w = _fitted_defaults("slot", fit.dr, fit.margin)["width"] if width is None else width
    s = fit.scale
    wall, height, depth = 1.0 * s, 2.0 * s, 1.4 * s
    total = (slots + 1) * wall + slots * w
    pts = [(0.0, 0.0), (total, 0.0), (total, height)]
    for k in reversed(range(slots)):
        x1 = (k + 1) * (wall + w)
        pts += [(x1, height), (x1, height - depth), (x1 - w, height - depth), (x1 - w, height)]
    pts += [(0.0, height)]
    return np.array(pts) - [total / 2, height / 2]


def _castle(
    rng: np.random.Generator, fit: _Fit, posts: int = 3, notch: float | None = None
) -> np.ndarray:
    """A bar 0.7 thick over ``posts`` posts 1.4 long, overhanging the outer ones by 0.6.

    Under the bar are re-entrant corners: notches between the posts, ``notch`` wide in
    scene units (kept as the object is scaled), and the open corners under the overhangs.
    The default notch, 5 DR + 2.25 task_margin (0.8625 for the paper's DR), lies halfway
    between the narrowest that admits task-points on both walls (:func:`narrowest_slot`)
    and 6 DR + 2 task_margin, under which two robots level on the walls near its top
    leave no way for a disc between them: robots on the corner task-points seal off a
    task-point on the notch's top edge.
    """
    w = _fitted_defaults("castle", fit.dr, fit.margin)["notch"] if notch is None else notch
    s = fit.scale
    post, length, bar, over = 0.5 * s, 1.4 * s, 0.7 * s, 0.6 * s
    total = 2 * over + posts * post + (posts - 1) * w
    pts = [(0.0, length)]
    for k in range(posts):
        x0 = over + k * (post + w)
        pts += [(x0, length), (x0, 0.0), (x0 + post, 0.0), (x0 + post, length)]
    pts += [(total, length), (total, length + bar), (0.0, length + bar)]
    return np.array(pts) - [total / 2, (length + bar) / 2]


SHAPES: dict[str, Callable[..., np.ndarray]] = {
    "convex": _convex,
    "star": _star,
    "comb": _comb,
    "spiral": _spiral,
    "hook": _hook,
    "cross": _cross,
    "random": _random,
    "slot": _slot,
    "fork": _fork,
    "teeth": _teeth,
    "ring": _ring,
    "castle": _castle,
}
"""Shape name → builder ``(rng, **shape_options) -> (n, 2)`` at scale 1.

The builders in :data:`_FITTED` take ``(rng, fit, **shape_options)`` and build at the
scale ``fit.scale`` themselves: some of their widths are in scene units, set against
the robots' size, and do not grow with the object.
"""


# ----------------------------------------------------------------------------- limits
# Every option is checked against these before any work.  The size caps are what the
# generator builds in a few seconds on one core (measured at m = 10, seed 1, 2-core
# machine under load): star vertices 1000 1.3 s (2000: 6.8 s, 5000: > 30 s and 3 GB,
# its spikes make the band's buffers slow), random vertices 2000 4.4 s (3000 and more
# find no simple polygon: an InfeasibleError in ~2 s), sides 5000 0.02 s, comb teeth
# 1000 0.27 s (10000: 38 s), spiral turns 100 0.6 s (300: 12 s), cross arm 1000 1.4 s,
# scale 500 ~1.5 s (300: 0.9 s, 1000: 5.2 s; the robots' grid covers the bounding box:
# ~scale^2), band 1000 1.8 s, task_margin 100 0.01 s, slot slots 1000 0.8 s, fork
# prongs 1000 0.3 s, teeth teeth 1000 0.3 s, castle posts 1000 0.14 s.  Combinations
# are bounded by max_grid_work and MAX_BAND_CELLS.

MAX_ROBOTS = 100_000
"""Largest m: 100000 robots take ~46 s (the object grows with m, its grid ~m^2)."""

GRID_WORK_BASE = 6e7
GRID_WORK_PER_M2 = 15.0
GRID_POINTS_PER_M2 = 0.5


def max_grid_work(m: int) -> float:
    """The most work allowed for drawing m robots: ``GRID_WORK_BASE + GRID_WORK_PER_M2 m^2``.

    The work is the number of points of the jittered grid (it covers the bounding
    box of the object and its band) times sqrt(n), n the object's vertices: a
    point's containment test in the band costs ~5e-8 sqrt(n) s (measured: convex
    scale 300, 1.2e7 units in 0.74 s; comb of 1000 teeth at scale 3, 1.4e7 in 1.15 s),
    though only the points of tiles that meet the band are tested now, and every
    point's jitter is drawn (~1e-8 s a point), so the work is an upper bound.
    The base, ~4 s, bounds explicit options (scale, band, teeth) at small m; the
    automatic scale grows the object with m, its grid ~m^2: at m = MAX_ROBOTS it
    needs 1.2e9 (convex, the 46 s run), 1.9e9 (star), 0.4e9-1.2e9 (comb, spiral,
    hook, cross), random (60 vertices) 5.6e9, within the cap; random of 1000 vertices
    (the huge suite's object, its pockets grow it faster than m) needs 1.0e9 at
    m = 10000 (built in ~8 s of CPU) and 2.3e10 at m = 40000 (30 s of CPU, 0.3 GB;
    both with both cores busy with other work).  The grid's points are capped as well,
    at ``GRID_WORK_BASE + GRID_POINTS_PER_M2 m^2`` (each one's jitter is drawn).
    """
    return GRID_WORK_BASE + GRID_WORK_PER_M2 * float(m) ** 2


MAX_BAND_CELLS = 2e7
"""Most grid points inside the band (kept in memory, ~16 bytes each; m needs ~m).

A far band round a large object holds millions: scale 1000 with band 0.5-1000 kept
5e7 (27 s, over 1 GB).  At m = MAX_ROBOTS the automatic scale needs under 1e6.
"""

OPTION_LIMITS: dict[str, tuple[type, float, float]] = {
    "scale": (float, 0.01, 500.0),
    "task_margin": (float, 0.0, 100.0),
    "band": (float, 0.0, 1000.0),  # each distance; also DR <= near < far
    "transport": (float, -1e6, 1e6),
    "side": (float, -1e6, 1e6),
}
"""Kind and closed range of every general option (angles in radians)."""

_AUTOMATIC = {"scale"}  # the general options whose None means "chosen to fit m"

SHAPE_OPTIONS: dict[str, dict[str, tuple[type, float, float]]] = {
    "convex": {"sides": (int, 3, 5000)},
    "star": {"vertices": (int, 3, 1000)},
    "comb": {"teeth": (int, 1, 1000)},
    "spiral": {"turns": (float, 0.5, 100.0)},
    "hook": {},
    "cross": {"arm": (float, 0.05, 1000.0)},
    "random": {"vertices": (int, 3, 2000)},
    "slot": {"slots": (int, 1, 1000), "width": (float, 0.001, 100.0)},
    "fork": {"prongs": (int, 2, 1000)},
    "teeth": {"teeth": (int, 1, 1000)},
    "ring": {"mouth": (float, 0.01, 2.4)},
    "castle": {"posts": (int, 1, 1000), "notch": (float, 0.001, 100.0)},
}
"""Each shape's options: kind and closed range."""

_FITTED = {"slot", "castle"}  # builders told the scale and DR: their widths are in scene units
_AUTOMATIC_SHAPE = {"width", "notch"}  # shape options whose None means "set against DR"


def _check_number(name: str, value: Any, kind: type, lo: float, hi: float) -> Any:
    """``value`` as a plain int or float in [lo, hi], or raise naming ``name``.

    Bools, strings, lists and floats where an int is needed are refused; a plain
    Python number is returned as given (so ``meta`` keeps its spelling).
    """
    what = "an integer" if kind is int else "a number"
    bad = InvalidInstanceError(
        f"must be {what} in [{lo:g}, {hi:g}], got {_brief(value)}", field=name, value=value
    )
    allowed = (int, np.integer) if kind is int else (int, float, np.integer, np.floating)
    if isinstance(value, bool | np.bool_) or not isinstance(value, allowed):
        raise bad
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        raise bad from None
    if not (math.isfinite(number) and lo <= number <= hi):
        raise bad
    if type(value) in (int, float):
        return value
    return int(value) if kind is int else number


def _brief(value: Any) -> str:
    """A short repr, safe for huge ints and deep nesting."""
    from blabench.instance import brief

    return brief(value)


def _check_options(
    shape: str, band: Any, shape_options: dict[str, Any], **general: Any
) -> tuple[tuple[float, float], dict[str, Any], dict[str, Any]]:
    """Check every option up front; return the band, the shape options and the rest."""
    allowed = SHAPE_OPTIONS[shape]
    unknown = set(shape_options) - set(allowed)
    if unknown:
        key = sorted(unknown, key=str)[0]
        raise InvalidInstanceError(
            f"unknown option {key!r} for shape {shape!r} (options: "
            f"{', '.join([*sorted(allowed), *OPTION_LIMITS, 'params']) or 'none'})",
            field=str(key),
            value=shape_options[key],
        )
    shaped = {
        k: v if v is None and k in _AUTOMATIC_SHAPE else _check_number(k, v, *allowed[k])
        for k, v in shape_options.items()
    }
    rest = {
        k: v if v is None and k in _AUTOMATIC else _check_number(k, v, *OPTION_LIMITS[k])
        for k, v in general.items()
    }
    if not isinstance(band, list | tuple | np.ndarray) or len(band) != 2:
        raise InvalidInstanceError(
            f"must be two distances [near, far], got {_brief(band)}", field="band", value=band
        )
    near, far = (_check_number("band", b, *OPTION_LIMITS["band"]) for b in band)
    return (near, far), shaped, rest


# ----------------------------------------------------------------------------- placement


def _points_along(line: shapely.LineString, s: np.ndarray) -> np.ndarray:
    """The points at arc lengths ``s >= 0`` along a line: ``shapely.line_interpolate_point``'s.

    The same numbers, bit for bit (the tests check): GEOS walks the segments from the
    start for each point, summing their lengths in order, and takes the first segment
    whose end lies past ``s``, at fraction ``(s - before) / length`` of it; here the
    same sums come from one cumulative sum and a binary search, so m points cost
    O(m log N), not O(m N) (8.8 s -> 3 ms for 10000 points on a ring of 10821).
    """
    xy = shapely.get_coordinates(line)
    d = np.diff(xy, axis=0)
    seg = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    cum = np.cumsum(seg)  # (in order, as GEOS adds them)
    s = np.asarray(s, dtype=float)
    k = np.searchsorted(cum, s, side="right")
    out = np.empty((len(s), 2))
    end = k >= len(seg)
    out[end] = xy[-1]
    k = k[~end]
    before = np.where(k > 0, cum[np.maximum(k - 1, 0)], 0.0)
    frac = ((s[~end] - before) / seg[k])[:, None]
    p0, p1 = xy[k], xy[k + 1]
    out[~end] = np.where(frac <= 0, p0, np.where(frac >= 1, p1, (p1 - p0) * frac + p0))
    return out


def _place_tasks(
    poly: shapely.Polygon, m: int, params: Params, margin: float, heading: str, transport: float
) -> np.ndarray:
    """M task-points equally spaced by arc length on the offset curve, or raise."""
    dr = params.DR
    ring = shapely.buffer(poly, dr + margin, quad_segs=16).exterior
    need = 2 * dr + margin
    if ring.length / m < need:
        raise InfeasibleError(
            f"object too small for m={m} task-points: its offset curve is {ring.length:.4g} long, "
            f"room for at most {int(ring.length // need)} at spacing {need:g}",
            field="robots",
            value=m,
        )
    s = (np.arange(m) + 0.5) * ring.length / m
    xy = _points_along(ring, s)
    if m > 1:
        d, _ = cKDTree(xy).query(xy, k=2)
        if d[:, 1].min() < _task_gap(dr, margin):
            raise InfeasibleError(
                f"object too small for m={m} task-points: points on opposite walls of a pocket "
                f"come {d[:, 1].min():.4g} apart, less than 2 DR",
                field="robots",
                value=m,
            )
    if heading == "transport":
        theta = np.full(m, transport)
    else:
        boundary = poly.exterior
        foot = _points_along(boundary, shapely.line_locate_point(boundary, shapely.points(xy)))
        theta = np.arctan2(xy[:, 1] - foot[:, 1], xy[:, 0] - foot[:, 0])
    return np.c_[xy, theta]


def _grid_spacing(params: Params) -> tuple[float, float]:
    """The least gap between robot centres and the pitch of the grid they are drawn from."""
    gap = 2 * params.DR + 0.1
    return gap, 1.5 * gap


def _check_grid(
    poly: shapely.Polygon, params: Params, band: tuple[float, float], scale: float, m: int
) -> None:
    """Refuse a robot grid beyond :func:`max_grid_work` or :data:`MAX_BAND_CELLS`.

    Estimated before anything is drawn: the grid covers the bounding box (time),
    its points in the band are kept (memory; the band's area is at most the
    perimeter times its width plus the ring of a disc).
    """
    near, far = band
    x0, y0, x1, y1 = poly.bounds
    pitch = _grid_spacing(params)[1]
    points = ((x1 - x0 + 2 * far) / pitch + 1) * ((y1 - y0 + 2 * far) / pitch + 1)
    work = points * math.sqrt(len(poly.exterior.coords) - 1)
    cells = (poly.length * (far - near) + math.pi * (far**2 - near**2)) / pitch**2
    for count, cap, what in (
        (work, max_grid_work(m), "grid work (points x sqrt(vertices))"),
        (points, GRID_WORK_BASE + GRID_POINTS_PER_M2 * float(m) ** 2, "grid points"),
        (cells, MAX_BAND_CELLS, "grid points in the band"),
    ):
        if count > cap:
            raise InvalidInstanceError(
                f"the robots' band round an object {x1 - x0:.4g} x {y1 - y0:.4g} across "
                f"(scale {scale:g}, band {near:g}-{far:g}, m={m}) needs {what} of "
                f"{count:.3g}, more than the {cap:.3g} allowed: choose a smaller scale, band "
                "or shape option",
                field="scale",
                value=scale,
            )


_GRID_BLOCK = 1 << 22  # grid points per block of rows (~200 MB of temporaries)
_TILES = (128, 32, 8)  # grid points a side of the tiles tested against the region, coarse first


def _tiles_near(region, xs: np.ndarray, ys: np.ndarray, grow: float) -> np.ndarray:
    """Which tiles of the grid, their boxes grown by ``grow``, meet the (prepared) region.

    A tile is ``_TILES[-1]`` x ``_TILES[-1]`` grid points; the result has a row of
    tiles a row.  Coarse tiles first: only those meeting the region are split and
    tested again.
    """
    rows = cols = None
    for level, size in enumerate(_TILES):
        nr, nc = -(-len(ys) // size), -(-len(xs) // size)
        if level == 0:
            rows, cols = (a.ravel() for a in np.indices((nr, nc)))
        else:
            f = _TILES[level - 1] // size
            sub = np.arange(f)
            rows = (rows[:, None, None] * f + sub[None, :, None]).repeat(f, axis=2).ravel()
            cols = (cols[:, None, None] * f + sub[None, None, :]).repeat(f, axis=1).ravel()
            inside = (rows < nr) & (cols < nc)
            rows, cols = rows[inside], cols[inside]
        x0, y0 = xs[cols * size] - grow, ys[rows * size] - grow
        x1 = xs[np.minimum(cols * size + size - 1, len(xs) - 1)] + grow
        y1 = ys[np.minimum(rows * size + size - 1, len(ys) - 1)] + grow
        meets = shapely.intersects(region, shapely.box(x0, y0, x1, y1))
        rows, cols = rows[meets], cols[meets]
    near = np.zeros((nr, nc), dtype=bool)
    near[rows, cols] = True
    return near


def _place_robots(
    poly: shapely.Polygon,
    m: int,
    params: Params,
    band: tuple[float, float],
    layout: str,
    side: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """M robots in the band round the object, on a jittered grid so they never overlap."""
    gap, pitch = _grid_spacing(params)
    jitter = (pitch - gap) / 2  # neighbours stay at least `gap` apart
    region = shapely.difference(shapely.buffer(poly, band[1]), shapely.buffer(poly, band[0]))
    # Inside a ring whose mouth no disc route passes (under TIGHT_GAP DR, as the
    # instance's validation refuses; a hair over, for _closed_off's tolerance).
    closed = _closed_off(poly, params.DR * TIGHT_GAP / 2 * (1 + 1e-5))
    if closed is not None:
        region = shapely.difference(region, closed)
    shapely.prepare(region)
    x0, y0, x1, y1 = region.bounds
    xs, ys = np.arange(x0, x1, pitch), np.arange(y0, y1, pitch)
    # The grid covers the bounding box, of area ~m^2 (the object grows with m), the band
    # only ~m: a block of rows at a time keeps memory ~m (drawn in blocks, the jitter is
    # the same stream as drawn at once), and only the points of tiles that meet the
    # region are tested (a tile's box, grown past the jitter, missing the region holds
    # none of its points): the same points kept, without testing the object's inside
    # and the far corners point by point.
    near = _tiles_near(region, xs, ys, jitter + 1e-3 * pitch)
    block = max(1, _GRID_BLOCK // len(xs))
    kept = []
    for start in range(0, len(ys), block):
        rows = ys[start : start + block]
        jit = rng.uniform(-jitter, jitter, (len(rows) * len(xs), 2))
        tile = _TILES[-1]
        r, c = np.nonzero(
            near[
                np.arange(start, start + len(rows))[:, None] // tile,
                np.arange(len(xs))[None, :] // tile,
            ]
        )
        pts = np.c_[xs[c], rows[r]] + jit[r * len(xs) + c]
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
            f"(layout {layout!r}): at most {len(cells)} fit",
            field="robots",
            value=m,
        )
    chosen = cells[np.sort(rng.choice(len(cells), size=m, replace=False))]
    return np.c_[chosen, rng.uniform(-np.pi, np.pi, m)]


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if not isinstance(value, str) or value not in choices:
        raise InvalidInstanceError(
            f"must be one of {', '.join(choices)}, got {_brief(value)}", field=name, value=value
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

    Every option is checked before any work against the limits in
    :data:`SHAPE_OPTIONS` and :data:`OPTION_LIMITS` (sizes capped at what builds
    in a few seconds; see the comment there for the measurements).

    Parameters
    ----------
    shape : {'convex', 'star', 'comb', 'spiral', 'hook', 'cross', 'random', \
'slot', 'fork', 'teeth', 'ring', 'castle'}
        The object.  Shape options: ``sides`` (convex), ``vertices`` (star,
        random; random takes 1000 and more), ``teeth`` (comb, teeth), ``turns``
        (spiral), ``arm`` (cross), ``prongs`` (fork), ``mouth`` (ring), ``slots``
        and ``width`` (slot), ``posts`` and ``notch`` (castle).  The hard shapes:
        ``slot`` a block cut by slots just wide enough for task-points on both
        walls; ``fork`` a handle and prongs; ``teeth`` a comb of unequal teeth;
        ``ring`` a round C entered through a mouth, ``mouth`` wide at scale 1
        (task-points line the inside when it is at least 2 (DR + task_margin)
        wide; below 2.00006 DR the inside is closed off and holds no robot);
        ``castle`` a bar over posts, whose narrow notches and overhangs make
        re-entrant corners under the bar.
        The slot ``width`` and castle ``notch`` are in scene units, not scaled
        with the object; by default :func:`narrowest_slot` and 5 DR + 2.25
        task_margin (for the paper's DR, 0.725001 and 0.8625).  A width from
        2 (DR + task_margin) up to :func:`narrowest_slot` raises
        :class:`~blabench.errors.InfeasibleError`.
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
    params : Params or dict, optional
        Robot parameters (the paper's by default).

    Returns
    -------
    Instance
        Named ``{shape}-m{m}-s{seed}`` (with ``-side`` for the side layout);
        ``meta`` records the generator, seed and every option.

    Raises
    ------
    InvalidInstanceError
        On an unknown shape, layout, heading or option; an option of the wrong
        kind (a bool, string or list for a number, a float for an integer) or
        outside its range (:data:`SHAPE_OPTIONS`, :data:`OPTION_LIMITS`, at
        most :data:`MAX_ROBOTS` robots); or when the robots' grid would exceed
        :func:`max_grid_work` or :data:`MAX_BAND_CELLS`.  The message names
        the option, its value and the allowed range.
    InfeasibleError
        If the object (at a given ``scale``) is too small for m.
    """
    if params is None:
        params = Params()
    elif not isinstance(params, Params):
        params = Params.from_dict(params)
    robots = _check_number("robots", robots, int, 1, MAX_ROBOTS)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidInstanceError(
            f"must be an integer >= 0, got {_brief(seed)}", field="seed", value=seed
        )
    _check_choice("layout", layout, LAYOUTS)
    _check_choice("heading", heading, HEADINGS)
    _check_choice("shape", shape, tuple(SHAPES))
    band, shape_options, checked = _check_options(
        shape,
        band,
        shape_options,
        scale=scale,
        task_margin=task_margin,
        transport=transport,
        side=side,
    )
    scale, task_margin, transport, side = (
        checked[k] for k in ("scale", "task_margin", "transport", "side")
    )
    if not (params.DR <= band[0] < band[1]):
        raise InvalidInstanceError(
            f"must be two distances with DR <= near < far, got {_brief(list(band))}",
            field="band",
            value=band,
        )
    m = int(robots)
    rng = np.random.default_rng(seed)
    builder = SHAPES[shape]
    if shape in _FITTED:  # built at each scale tried, from the same draws
        given = {k: v for k, v in shape_options.items() if v is not None}
        shape_options = {**_fitted_defaults(shape, params.DR, task_margin), **given}
        _check_slot_width(shape_options, params.DR, task_margin)
        start = rng.bit_generator.state
    else:
        base = _round(builder(rng, **shape_options))
    current = 1.0 if scale is None else float(scale)
    for _ in range(_MAX_SCALE_STEPS):
        if shape in _FITTED:
            rng.bit_generator.state = start
            fit = _Fit(current, params.DR, task_margin)
            poly = shapely.Polygon(_round(builder(rng, fit, **shape_options)))
        else:
            poly = shapely.Polygon(_round(current * base))
        try:
            tasks = _place_tasks(poly, m, params, task_margin, heading, transport)
            break
        except InfeasibleError as exc:
            if scale is not None:
                raise
            last, tried = exc, current
            ring = shapely.buffer(poly, params.DR + task_margin).exterior.length
            grow = 1.1 * m * (2 * params.DR + task_margin) / ring
            current = round(current * 1.25 ** max(1, math.ceil(math.log(grow, 1.25))), 6)
    else:  # the slots of a fitted shape, too narrow for task-points on both walls at any scale
        raise InfeasibleError(
            f"no scale up to {tried:g} holds m={m} task-points; at that one: {last.reason}",
            field="robots",
            value=m,
        )
    _check_grid(poly, params, band, current, m)
    robot_poses = _place_robots(poly, m, params, band, layout, side, rng)
    options = {
        "layout": layout,
        "heading": heading,
        "transport": transport,
        "band": list(band),
        "side": side,
        "scale": current,
        "task_margin": task_margin,
        **shape_options,
    }
    name = f"{shape}-m{m}-s{seed}" + ("-side" if layout == "side" else "")
    return Instance(
        object=np.asarray(poly.exterior.coords)[:-1],
        robots=_round(robot_poses),
        tasks=_round(tasks),
        params=params,
        name=name,
        meta={
            "generator": "blabench.generate",
            "shape": shape,
            "seed": int(seed),
            "options": options,
        },
    )


def _round(a: np.ndarray) -> np.ndarray:
    # Rounding makes files identical across machines whose libm differ in the last bit.
    return np.round(np.asarray(a, dtype=float), DECIMALS) + 0.0
