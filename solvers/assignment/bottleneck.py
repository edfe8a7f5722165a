"""``bottleneck``: minimum-maximum assignment (LBAP) by threshold search with matching.

The certificate is a König cover of fewer than m lines over the entries below z*.
"""

from __future__ import annotations

from blabench.assignment import Certificate
from solvers.assignment._matching import bottleneck_threshold, konig_cover
from solvers.assignment.base import AssignmentSolver
from solvers.registry import register


def bottleneck_certificate(z, below) -> Certificate:
    """The König-cover certificate of z* from a maximum matching of the entries < z*."""
    _, rows, cols, (indptr, nbr) = below
    cover_rows, cover_cols = konig_cover(indptr, nbr, rows, cols)
    return Certificate(bottleneck=z, cover_rows=cover_rows, cover_cols=cover_cols)


@register
class Bottleneck(AssignmentSolver):
    """Minimum maximum only: any perfect matching of the entries <= z*."""

    name = "bottleneck"
    objective = "max"
    summary = "minimum maximum only (LBAP): threshold search + Hopcroft-Karp"

    def solve(self):
        self._z, perfect, self._below, _ = bottleneck_threshold(self.cost)
        return perfect[0], "optimal", {"bottleneck": self._z}

    def certify(self, task_of):
        return bottleneck_certificate(self._z, self._below)
