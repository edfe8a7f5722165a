"""Pictures of instances (and, later, of paths and trajectories).

Plotting lives here, never in algorithm code.  Matplotlib is imported inside the
functions with the non-interactive Agg backend, so importing blabench stays fast
and works without a screen.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from blabench.instance import Instance, atomic_path

__all__ = [
    "draw_instance",
    "save_instance_plot",
    "draw_simulation",
    "save_simulation_plot",
    "save_simulation_gif",
    "simulation_legend_handles",
]


def _save_png(fig, path: Path, dpi: int) -> Path:
    """Save a figure through a temporary file renamed into place, then close it."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def _pmd_segments(poses: np.ndarray, length: float) -> np.ndarray:
    """(m, 2, 2) segments from each pose along its heading."""
    tip = poses[:, :2] + length * np.c_[np.cos(poses[:, 2]), np.sin(poses[:, 2])]
    return np.stack([poses[:, :2], tip], axis=1)


def draw_instance(instance: Instance, ax, robots: bool = True) -> None:
    """Draw the object, the task-points and the robots, each with its PMDline.

    Task-points are hollow discs of radius DR with PMDlines of length 2 SR;
    robots are filled discs with PMDlines of length SR (``docs/algorithms/motion.rst``).
    ``robots=False`` leaves the robots out (an animation draws them frame by frame).
    """
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle, Polygon

    p = instance.params
    ax.add_patch(
        Polygon(
            instance.object, closed=True, facecolor="0.75", edgecolor="0.2", linewidth=1.0, zorder=1
        )
    )
    tasks = PatchCollection(
        [Circle(xy, p.DR) for xy in instance.tasks[:, :2]],
        facecolor="none",
        edgecolor="tab:green",
        linewidth=0.8,
        zorder=2,
    )
    ax.add_collection(tasks)
    ax.add_collection(
        LineCollection(
            _pmd_segments(instance.tasks, 2 * p.SR), colors="tab:green", linewidths=0.8, zorder=2
        )
    )
    if robots:
        _draw_robots(ax, instance.robots, p)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(f"{instance.name or 'instance'}: m = {instance.m}, {instance.n_vertices} vertices")
    ax.plot([], [], "o", color="tab:blue", label="robot")
    ax.plot([], [], "o", mfc="none", color="tab:green", label="task-point")
    ax.legend(loc="upper right", fontsize="small")


def _draw_robots(ax, poses: np.ndarray, p):
    """Filled discs at ``poses`` with their PMDlines (length SR): (discs, heading lines)."""
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle

    discs = PatchCollection(
        [Circle(xy, p.DR) for xy in poses[:, :2]],
        facecolor="tab:blue",
        edgecolor="navy",
        alpha=0.8,
        linewidth=0.5,
        zorder=3,
    )
    lines = LineCollection(_pmd_segments(poses, p.SR), colors="navy", linewidths=0.8, zorder=4)
    ax.add_collection(discs)
    ax.add_collection(lines)
    return discs, lines


def save_instance_plot(instance: Instance, path: str | os.PathLike[str], dpi: int = 150) -> Path:
    """Draw an instance into a PNG file, written atomically.

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    span = np.ptp(np.vstack([instance.object, instance.robots[:, :2]]), axis=0)
    aspect = float(span[1] / max(span[0], 1e-9))
    fig, ax = plt.subplots(figsize=(8, min(max(8 * aspect, 3), 12)))
    draw_instance(instance, ax)
    return _save_png(fig, path, dpi)


def draw_simulation(instance: Instance, sim, ax) -> None:
    """Draw a run the way the paper's figures do.

    The object, the task-points with their PMDlines, the starting discs, each
    robot's coloured trajectory, and the final discs with their PMDlines (red:
    robots that never arrived).
    """
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle, Polygon

    p = instance.params
    final = sim.poses[-1]
    ax.add_patch(
        Polygon(
            instance.object, closed=True, facecolor="0.75", edgecolor="0.2", linewidth=1.0, zorder=1
        )
    )
    ax.add_collection(
        PatchCollection(
            [Circle(xy, p.DR) for xy in instance.tasks[:, :2]],
            facecolor="none",
            edgecolor="tab:green",
            linewidth=0.6,
            zorder=2,
        )
    )
    ax.add_collection(
        LineCollection(
            _pmd_segments(instance.tasks, 2 * p.SR), colors="tab:green", linewidths=0.6, zorder=2
        )
    )
    colours = colormaps["turbo"](np.linspace(0.05, 0.95, max(sim.m, 2)))
    ax.add_collection(
        LineCollection(
            np.transpose(sim.poses[:, :, :2], (1, 0, 2)),
            colors=colours[: sim.m],
            linewidths=0.9,
            zorder=3,
        )
    )
    ax.add_collection(
        PatchCollection(
            [Circle(xy, p.DR) for xy in instance.robots[:, :2]],
            facecolor="none",
            edgecolor="0.4",
            linestyle=":",
            linewidth=0.6,
            zorder=3,
        )
    )
    stuck = np.zeros(sim.m, bool)
    stuck[list(sim.stalled)] = True
    ax.add_collection(
        PatchCollection(
            [Circle(xy, p.DR) for xy in final[:, :2]],
            facecolor=np.where(stuck[:, None], [[0.85, 0.1, 0.1, 0.9]], colours[: sim.m]),
            edgecolor="k",
            linewidth=0.4,
            zorder=4,
        )
    )
    ax.add_collection(
        LineCollection(_pmd_segments(final, p.SR), colors="k", linewidths=0.6, zorder=5)
    )
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(
        f"{instance.name or 'instance'}: {sim.status} in {sim.steps} steps"
        + (f", {len(sim.stalled)} robots stuck" if sim.stalled else "")
    )


def simulation_legend_handles(stuck: bool = True) -> list:
    """Legend entries of :func:`draw_simulation`'s marks, for an axes' or a figure's legend.

    ``stuck=False`` leaves out the entry of robots that never arrived (a run with none).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    disc = {"marker": "o", "markersize": 8, "linestyle": "none"}
    handles = [
        Patch(facecolor="0.75", edgecolor="0.2", label="object"),
        Line2D([], [], color="tab:green", mfc="none", label="task-point and heading", **disc),
        Line2D([], [], color="0.4", mfc="none", label="start", **disc),
        Line2D([], [], color="tab:purple", label="trajectory (a colour a robot)"),
        Line2D([], [], color="k", mfc="tab:orange", label="final pose and heading", **disc),
    ]
    if stuck:
        handles.append(Line2D([], [], color="k", mfc=(0.85, 0.1, 0.1), label="stuck robot", **disc))
    return handles


def save_simulation_plot(
    instance: Instance, sim, path: str | os.PathLike[str], dpi: int = 150
) -> Path:
    """Draw a simulation into a PNG file, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_simulation(instance, sim, ax)
    ax.legend(
        handles=simulation_legend_handles(bool(sim.stalled)),
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),  # beside the axes: nothing drawn is covered
        fontsize="small",
    )
    return _save_png(fig, path, dpi)


def save_simulation_gif(
    instance: Instance, sim, path: str | os.PathLike[str], max_frames: int = 150, fps: int = 12
) -> Path:
    """Animate a simulation into a GIF (matplotlib's Pillow writer), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    path = Path(path)
    frames = np.unique(
        np.linspace(0, len(sim.poses) - 1, min(max_frames, len(sim.poses))).round().astype(int)
    )
    fig, ax = plt.subplots(figsize=(6, 6))
    try:
        draw_instance(instance, ax, robots=False)
        p = instance.params
        discs, headings = _draw_robots(ax, sim.poses[0], p)
        ax.autoscale_view()

        def show(k):
            # each robot's pose at step k: its disc and its current heading (PMDline)
            discs.set_paths([Circle(xy, p.DR) for xy in sim.poses[k, :, :2]])
            headings.set_segments(_pmd_segments(sim.poses[k], p.SR))
            ax.set_title(f"{instance.name or 'instance'}: step {k} of {sim.steps}")
            return discs, headings

        anim = FuncAnimation(fig, show, frames=frames, blit=False)
        # A unique temporary file, removed on any exception (Ctrl-C included).
        with atomic_path(path, suffix=".gif") as tmp:
            anim.save(tmp, writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return path
