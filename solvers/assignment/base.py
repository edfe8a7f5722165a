"""The assignment-solver family: a square cost matrix in, an Assignment out."""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from blabench.assignment import Assignment, Certificate, all_finite, as_cost_matrix
from blabench.errors import InfeasibleError, SolverError
from blabench.threads import limited_threads
from blabench.validate import is_valid_assignment
from solvers.assignment._matching import max_matching, threshold_bounds
from solvers.base import Solver

__all__ = ["AssignmentSolver"]


class AssignmentSolver(Solver):
    """Base class of assignment solvers.

    ``run`` checks the matrix (shape, NaN, -inf) and that a finite perfect
    matching exists, then times ``prepare``, ``solve`` and ``certify``.
    ``solve`` returns ``(task_of, status, info)``.

    A method declares what it minimises in :attr:`objective`, so that tests
    and reports compare it with the methods of the same objective (and a
    third-party method is not held to another's):

    * ``"sum"`` — the total cost (the linear assignment problem);
    * ``"max"`` — the largest cost (the bottleneck problem);
    * ``"max-then-sum"`` — the largest cost, then the total among those
      assignments (bottleneck-linear);
    * ``"lexicographic"`` — the sorted costs, largest first, lexicographically
      (the lexicographic bottleneck problem); it is also max-then-sum optimal
      in the max, not in the sum;
    * ``None`` — not declared (heuristics, or a plugin that does not say).
    """

    family: ClassVar[str] = "assignment"
    objective: ClassVar[str | None] = None

    def prepare(self, cost: np.ndarray) -> None:
        """Untimed set-up: keep the checked matrix."""
        self.cost = cost

    def certify(self, task_of: np.ndarray) -> Certificate | None:
        """The certificate of the solution (timed apart from the solve), or None."""
        return None

    def run(self, cost: Any) -> Assignment:
        """Assign one task-point to each robot (on the ``threads`` the method asks for).

        Raises
        ------
        InvalidMatrixError
            If the matrix is not square, not numeric, or holds NaN or -inf.
        InfeasibleError
            If no assignment avoids every ``inf`` entry.
        """
        with limited_threads(self.params["threads"]):
            return self._run(cost)

    def _run(self, cost: Any) -> Assignment:
        t0 = time.perf_counter()
        cost = as_cost_matrix(cost)
        m = len(cost)
        if m == 0:  # an empty problem (as in scipy): its empty duals prove it
            empty = np.zeros(0)
            proof = Certificate(u=empty, v=empty)
            return Assignment.from_task_of(cost, [], method=self.method, certificate=proof)
        size = m  # every entry finite: the complete bipartite graph has a perfect matching
        if not all_finite(cost):  # one pass: no m**2 temporary
            top = float(threshold_bounds(cost)[0])  # the largest finite entry, or -inf
            size = max_matching(cost, top)[0] if top > -np.inf else 0
        if size < m:
            raise InfeasibleError(
                f"no assignment avoids the forbidden (inf) entries: at most {size} of {m} "
                "robots can be matched",
                field="cost",
                value=size,
            )
        self.prepare(cost)
        t1 = time.perf_counter()
        task_of, status, info = self.solve()
        t2 = time.perf_counter()
        task_of = np.asarray(task_of, dtype=np.intp)
        if not is_valid_assignment(cost, task_of):
            raise SolverError(f"{self.method} returned an invalid assignment")
        certificate = self.certify(task_of)
        t3 = time.perf_counter()
        return Assignment.from_task_of(
            cost,
            task_of,
            method=self.method,
            status=status,
            certificate=certificate,
            seconds=t2 - t1,
            prepare_s=t1 - t0,
            certificate_s=t3 - t2,
            info=info,
        )
