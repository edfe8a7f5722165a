"""``orca``: the ORCA baseline (RVO2 through the peer ``pyrvo``), on the same routes.

Each robot's preferred velocity points at its current waypoint (the same
attractive points as the moment controller), of length at most SR per step;
ORCA picks the velocities.  The run is scored by blabench's own metrics from the
poses, never by the peer's word: a robot counts as arrived only when it stands
within 1e-6 of its task-point (it is then turned to the task heading and held).
"""

from __future__ import annotations

import time

import numpy as np

from blabench.motion import advance_waypoints
from blabench.simulation import Simulation, check_inputs, route_waypoints, run_metrics
from solvers.motion.base import MotionSolver
from solvers.registry import register

_ARRIVED = 1e-6


@register
class Orca(MotionSolver):
    """ORCA (optimal reciprocal collision avoidance) via pyrvo."""

    name = "orca"
    requirements = ("pyrvo",)
    install = 'pip install "blabench[peers]" (or: pip install pyrvo)'
    exact = False
    summary = "ORCA baseline (RVO2 via pyrvo) on the same routes"

    def run(self, instance, assignment, path_costs, *, max_steps=None, time_horizon=2.0,
            corner_margin=0.05, patience=60):
        import pyrvo

        start = time.perf_counter()
        task_of = check_inputs(instance, assignment, path_costs)
        p, m = instance.params, instance.m
        planned = path_costs.lengths[np.arange(m), task_of].copy()
        if max_steps is None:
            max_steps = int(4 * planned.max() / p.SR) + 500
        goal = instance.tasks[task_of, :2]
        wp, first, last = route_waypoints(instance, path_costs, task_of, corner_margin)
        cur = first.copy()
        sim = pyrvo.RVOSimulator(1.0, p.DS, 10, time_horizon, time_horizon, p.DR, p.SR)
        sim.add_obstacle([tuple(v) for v in instance.object.tolist()])
        sim.process_obstacles()
        for xy in instance.robots[:, :2].tolist():
            sim.add_agent(tuple(xy))
        pos = instance.robots[:, :2].copy()
        heading = instance.robots[:, 2].copy()
        arrived = np.zeros(m, bool)
        arrival_step = np.full(m, -1, dtype=np.int64)
        poses = [np.c_[pos, heading]]
        poly = np.ascontiguousarray(instance.object)
        still, step = 0, 0
        for step in range(1, max_steps + 1):
            advance_waypoints(pos, ~arrived, cur, last, wp, poly, p.DR, p.SR)
            to = wp[cur] - pos
            dist = np.linalg.norm(to, axis=1)
            pref = to * (np.minimum(dist, p.SR) / np.maximum(dist, 1e-12))[:, None]
            pref[arrived] = 0.0
            for i in range(m):
                sim.set_agent_pref_velocity(i, tuple(pref[i]))
            sim.do_step()
            new = np.array([sim.get_agent_position(i).to_tuple() for i in range(m)])
            new[arrived] = pos[arrived]  # an arrived robot is held in place
            move = new - pos
            moved = np.linalg.norm(move, axis=1) > 1e-12
            heading = np.where(moved, np.arctan2(move[:, 1], move[:, 0]), heading)
            pos = new
            now = ~arrived & (np.linalg.norm(pos - goal, axis=1) <= _ARRIVED)
            heading[now] = instance.tasks[task_of[now], 2]
            arrived |= now
            arrival_step[now] = step
            for i in np.flatnonzero(arrived):
                sim.set_agent_position(int(i), tuple(pos[i]))
                sim.set_agent_velocity(int(i), (0.0, 0.0))
            poses.append(np.c_[pos, heading])
            if arrived.all():
                break
            still = 0 if moved[~arrived].any() else still + 1
            if still >= patience:
                break
        stalled = {} if arrived.all() else dict.fromkeys(
            np.flatnonzero(~arrived).tolist(), "deadlock" if still >= patience else "step cap")
        poses = np.asarray(poses)
        travelled, min_obj, min_rob = run_metrics(instance, poses)
        goal_heading = instance.tasks[task_of, 2]
        err = np.where(arrived, np.abs((poses[-1, :, 2] - goal_heading + np.pi) % (2 * np.pi)
                                       - np.pi), np.nan)
        return Simulation(
            poses=poses, task_of=task_of, status="formed" if arrived.all() else "stalled",
            steps=step, arrival_step=arrival_step, stalled=stalled, travelled=travelled,
            planned=planned, min_object_clearance=min_obj, min_robot_clearance=min_rob,
            shortened=0, waits=0, holds=0, heading_error=err,
            seconds=time.perf_counter() - start, controller="orca",
            info={"max_steps": max_steps, "time_horizon": time_horizon},
        )
