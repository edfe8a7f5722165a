"""``orca``: the ORCA baseline (RVO2 through the peer ``pyrvo``), in the same world.

Each robot's preferred velocity points at its current route point (the world's
disc route), as long as the way to it but no shorter than SR/4 while the route
goes on, at most SR per step; ORCA picks the velocities, and the
world takes each as the proposed step, so routes, arrival order, the swept
safety check, arrival and turning in place are the same as for every other
controller.  The run is scored by blabench's own metrics from the poses, never
by the peer's word.

RVO2 works in single precision with an absolute epsilon (``RVO_EPSILON`` = 1e-5),
so it is given every length in units of DR (and back): a run is then the same in
any unit of length, as the world's is.
"""

from __future__ import annotations

import numpy as np

from blabench.world import Command
from solvers.motion.base import MotionSolver
from solvers.registry import register


@register
class Orca(MotionSolver):
    """ORCA (optimal reciprocal collision avoidance) via pyrvo."""

    name = "orca"
    requirements = ("pyrvo",)
    install = 'pip install "blabench[peers]" (or: pip install pyrvo)'
    exact = False
    summary = "ORCA baseline (RVO2 via pyrvo) on the same routes, in the same world"
    options = {"time_horizon": (2.0, 1e-3, 1e6)}  # in steps

    def start(self, world, **options: float) -> None:
        import pyrvo

        super().start(world, **options)
        p, h = world.params, self.opt["time_horizon"]
        unit = self._unit = p.DR
        self._sim = pyrvo.RVOSimulator(1.0, p.DS / unit, 10, h, h, 1.0, p.SR / unit)
        self._sim.add_obstacle([tuple(v) for v in (world.polygon / unit).tolist()])
        self._sim.process_obstacles()
        for xy in (world.pos / unit).tolist():
            self._sim.add_agent(tuple(xy))
        self._last = world.pos.copy()

    def command(self, world) -> Command:
        sim, pos, p = self._sim, world.pos, world.params
        velocity = pos - self._last  # what the world let each robot do last step
        self._last = pos.copy()
        to = world.waypoint - pos
        dist = np.linalg.norm(to, axis=1)
        # Towards the route point, no slower than SR/4 while the route goes on (as the
        # moment controller's step): a route point a hair ahead (a portal at a slot's
        # mouth) asked for a step as short, and the robot crept out of the mouth by
        # ever shorter steps.
        speed = np.minimum(np.maximum(dist, np.minimum(p.SR / 4, world.remaining)), p.SR)
        pref = to * (speed / np.maximum(dist, 1e-300))[:, None]
        pref[world.reached] = 0.0
        unit = self._unit
        for i, (xy, v, want) in enumerate(
            zip(
                (pos / unit).tolist(),
                (velocity / unit).tolist(),
                (pref / unit).tolist(),
                strict=True,
            )
        ):
            sim.set_agent_position(i, tuple(xy))
            sim.set_agent_velocity(i, tuple(v))
            sim.set_agent_pref_velocity(i, tuple(want))
        sim.do_step()
        new = unit * np.array([sim.get_agent_position(i).to_tuple() for i in range(world.m)])
        move = new - pos
        length = np.linalg.norm(move, axis=1)
        heading = np.where(
            length > 0, np.arctan2(move[:, 1], move[:, 0]), np.arctan2(to[:, 1], to[:, 0])
        )
        return Command(heading=heading, length=length)
