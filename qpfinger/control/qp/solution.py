"""Result of one QP solve, whatever the backend."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from qpsolvers import Problem

from qpfinger.types import FloatArray


class QPSolution(NamedTuple):
    """A solved QP.

    Attributes:
        x: (nx,) primal solution [qdd (rad/s^2), lam (N), tau (N m)].
        status: backend status string.
        iterations: backend iteration count (-1 when the backend does not report it).
        solve_time: wall time of the solve call [s] (update + solve for proxsuite).
        solver: backend name.
    """

    x: FloatArray
    status: str
    iterations: int
    solve_time: float
    solver: str


def copy_problem(problem: Problem) -> Problem:
    """A ``qpsolvers.Problem`` over copies of ``problem``'s arrays (safe to keep)."""

    def cp(a: FloatArray | None) -> FloatArray | None:
        return None if a is None else np.array(a, dtype=float, copy=True)

    P = np.array(problem.P, dtype=float, copy=True)
    return Problem(
        P, problem.q.copy(), cp(problem.G), cp(problem.h), cp(problem.A), cp(problem.b),
        cp(problem.lb), cp(problem.ub),
    )  # fmt: skip
