"""``bottleneck-linear-mip``: the bottleneck-linear objective as a two-stage lexicographic model.

Stage 1 minimises z subject to ``rank(d_ij) x_ij <= z``, on the ranks of the
distinct costs, so CP-SAT's integers lose nothing.  Stage 2 forbids the entries
above z* and minimises the sum, hinted with stage 1's solution.  CP-SAT needs
integer costs in stage 2: each cost is rounded to a multiple of 1/scale (the
scale and the bound m/(2 scale) on the error of the sum are in ``info``); the
``scip`` backend solves stage 2 as a floating-point MIP instead.  A correctness
cross-check and a speed reference, with a time limit and the status reported.
"""

from __future__ import annotations

import numpy as np

from blabench.errors import SolverError
from solvers.assignment.base import AssignmentSolver
from solvers.registry import register

_SCALE_TOP = 1e9  # the largest scaled cost: the sum stays exact to m / (2 scale)


def _cp_sat_stage(allowed, objective, time_limit, hint=None, minimize_max=False):
    """One CP-SAT stage over the allowed entries; returns (task_of, status name)."""
    from ortools.sat.python import cp_model

    m = allowed.shape[0]
    model = cp_model.CpModel()
    ii, jj = np.nonzero(allowed)
    x = {(i, j): model.new_bool_var(f"x{i}_{j}") for i, j in zip(ii.tolist(), jj.tolist(),
                                                                    strict=True)}
    for i in range(m):
        model.add_exactly_one(x[i, j] for j in jj[ii == i].tolist())
    for j in range(m):
        model.add_exactly_one(x[i, j] for i in ii[jj == j].tolist())
    if minimize_max:
        z = model.new_int_var(0, int(objective.max()), "z")
        for (i, j), var in x.items():
            model.add(z >= int(objective[i, j])).only_enforce_if(var)
        model.minimize(z)
    else:
        model.minimize(sum(int(objective[i, j]) * var for (i, j), var in x.items()))
    if hint is not None:
        for i, j in enumerate(hint):
            if (i, int(j)) in x:
                model.add_hint(x[i, int(j)], 1)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit)
    solver.parameters.num_workers = 1  # deterministic
    solver.parameters.linearization_level = 2  # the assignment LP bound proves optimality fast
    status = solver.solve(model)
    name = solver.status_name(status)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise SolverError(f"CP-SAT found no solution (status {name})")
    task_of = np.empty(m, dtype=np.intp)
    for (i, j), var in x.items():
        if solver.boolean_value(var):
            task_of[i] = j
    return task_of, name


def _scip_sum_stage(cost, allowed, time_limit, hint):
    from ortools.linear_solver import pywraplp

    solver = pywraplp.Solver.CreateSolver("SCIP")
    m = len(cost)
    ii, jj = np.nonzero(allowed)
    x = {(i, j): solver.BoolVar(f"x{i}_{j}") for i, j in zip(ii.tolist(), jj.tolist(),
                                                              strict=True)}
    for i in range(m):
        solver.Add(sum(x[i, j] for j in jj[ii == i].tolist()) == 1)
    for j in range(m):
        solver.Add(sum(x[i, j] for i in ii[jj == j].tolist()) == 1)
    solver.Minimize(sum(float(cost[i, j]) * var for (i, j), var in x.items()))
    solver.SetTimeLimit(int(time_limit * 1000))
    solver.SetHint([x[i, int(j)] for i, j in enumerate(hint)], [1.0] * m)
    status = solver.Solve()
    names = {pywraplp.Solver.OPTIMAL: "OPTIMAL", pywraplp.Solver.FEASIBLE: "FEASIBLE"}
    if status not in names:
        raise SolverError(f"SCIP found no solution (status {status})")
    task_of = np.empty(m, dtype=np.intp)
    for (i, j), var in x.items():
        if var.solution_value() > 0.5:
            task_of[i] = j
    return task_of, names[status]


@register
class BottleneckLinearMip(AssignmentSolver):
    """Two-stage lexicographic model in OR-Tools: min max (on ranks), then min sum."""

    name = "bottleneck-linear-mip"
    parameters = {"backend": ("cp-sat", "scip"), "time_limit": (60.0,)}
    summary = "bottleneck-linear as a two-stage lexicographic model in OR-Tools"

    def solve(self):
        cost = self.cost
        finite = np.isfinite(cost)
        values = np.unique(cost[finite])
        rank = np.where(finite, np.searchsorted(values, np.where(finite, cost, 0)), 0)
        limit = float(self.params["time_limit"])
        first, status1 = _cp_sat_stage(finite, rank, limit / 2, minimize_max=True)
        z = float(cost[np.arange(len(cost)), first].max())
        allowed = finite & (cost <= z)
        info = {"bottleneck": z, "stage1_status": status1}
        if self.params["backend"] == "scip":
            task_of, status2 = _scip_sum_stage(cost, allowed, limit / 2, first)
        else:
            top = float(np.abs(cost[allowed]).max()) or 1.0
            scale = _SCALE_TOP / (top * len(cost))
            scaled = np.zeros_like(cost)
            scaled[allowed] = np.rint(cost[allowed] * scale)
            task_of, status2 = _cp_sat_stage(allowed, scaled, limit / 2, hint=first)
            info.update(scale=scale, sum_error_bound=len(cost) / (2 * scale))
        info["stage2_status"] = status2
        proven = status1 == "OPTIMAL" and status2 == "OPTIMAL"
        return task_of, "optimal" if proven else "feasible", info
