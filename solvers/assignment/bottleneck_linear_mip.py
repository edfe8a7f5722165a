"""``bottleneck-linear-mip``: the bottleneck-linear objective as a two-stage lexicographic model.

Stage 1 minimises z subject to ``rank(d_ij) x_ij <= z``, on the ranks of the
distinct costs, so CP-SAT's integers lose nothing.  Stage 2 forbids the entries
above z* and minimises the sum, hinted with stage 1's solution.  CP-SAT needs
integer costs in stage 2: the costs are scaled by a power of two to integers
below 2**40 / m and rounded (exact when they are integers there:
``info["integers_exact"]``); the ``scip`` backend solves stage 2 as a
floating-point MIP on the costs scaled near 1 instead.  Either answer is then
proved by the LSAP duals, negative cycles cancelled (exactly: rounded
integers can tie two sums, ``info["repaired"]``), or scipy takes over where
the backend cannot take the entries or fails (``_exact``; ``info`` says so).
A correctness cross-check and a speed reference, with a time limit and the
status reported.
"""

from __future__ import annotations

import numpy as np

from blabench.errors import SolverError
from solvers.assignment._exact import in_range, integer_costs
from solvers.assignment._matching import csr_at_most
from solvers.assignment.base import AssignmentSolver
from solvers.assignment.bottleneck_linear import restricted_lsap, sum_certificate
from solvers.registry import register

_CP_SAT_BITS = 40  # integer costs below 2**40 / m: sums stay far inside int64


def _cp_sat_stage(allowed, objective, time_limit, hint=None, minimize_max=False):
    """One CP-SAT stage over the allowed entries; returns (task_of, status name)."""
    from ortools.sat.python import cp_model

    m = allowed.shape[0]
    model = cp_model.CpModel()
    ii, jj = np.nonzero(allowed)
    x = {
        (i, j): model.new_bool_var(f"x{i}_{j}")
        for i, j in zip(ii.tolist(), jj.tolist(), strict=True)
    }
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
    x = {(i, j): solver.BoolVar(f"x{i}_{j}") for i, j in zip(ii.tolist(), jj.tolist(), strict=True)}
    for i in range(m):
        solver.Add(sum(x[i, j] for j in jj[ii == i].tolist()) == 1)
    for j in range(m):
        solver.Add(sum(x[i, j] for i in ii[jj == j].tolist()) == 1)
    # SCIP takes |costs| below its infinity 1e20 and works to absolute tolerances: near 1.
    c = in_range(np.where(allowed, cost, np.inf), 0)
    solver.Minimize(sum(float(c[i, j]) * var for (i, j), var in x.items()))
    solver.SetTimeLimit(int(time_limit * 1000))
    solver.SetHint([x[i, int(j)] for i, j in enumerate(hint)], [1.0] * m)
    params = pywraplp.MPSolverParameters()
    params.SetDoubleParam(params.RELATIVE_MIP_GAP, 0.0)  # the optimum, not one within 1e-4
    status = solver.Solve(params)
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
    objective = "max-then-sum"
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
        info = {"bottleneck": z, "stage1_status": status1}
        statuses = []

        def stage2(scaled):
            allowed = finite & (cost <= z)
            if self.params["backend"] == "scip":
                task_of, status = _scip_sum_stage(scaled, allowed, limit / 2, first)
            else:
                ints, k, exact = integer_costs(
                    np.where(allowed, scaled, np.inf), _CP_SAT_BITS - len(cost).bit_length()
                )
                info.update(integer_unit=f"2**{k}", integers_exact=exact)
                task_of, status = _cp_sat_stage(allowed, ints, limit / 2, hint=first)
            statuses.append(status)
            return task_of

        task_of, self._duals, self._scale = restricted_lsap(
            cost, z, csr_at_most(cost, z, False), self.params["backend"], info, stage2
        )
        info["stage2_status"] = statuses[0] if statuses else "not run"
        self._z = z
        proven = status1 == "OPTIMAL" and (not statuses or statuses[0] == "OPTIMAL")
        return task_of, "optimal" if proven else "feasible", info

    certify = sum_certificate
