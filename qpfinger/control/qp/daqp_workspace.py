"""A persistent direct DAQP path: the QP handed to ``daqp.solve`` without qpsolvers' wrapping.

DAQP (a dual active-set solver) is exact up to round-off and very fast on QPs of this size.
Through ``qpsolvers.solve_problem`` most of its time goes to converting the problem; this
workspace keeps the stacked constraint arrays DAQP wants (simple bounds first, then
G x <= h, then A x = b flagged as equalities) allocated once and only copies numbers into
them at each tick.
"""

from __future__ import annotations

import time
from ctypes import c_int

import daqp
import numpy as np
from qpsolvers import Problem

from qpfinger.control.qp.solution import QPSolution, copy_problem
from qpfinger.exceptions import NoSolutionFound, SolverError

_INF = 1e30  # DAQP's "no bound"
_STATUS = {
    1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
    -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial working set",
}  # fmt: skip


class DaqpWorkspace:
    """Persistent buffers for ``daqp.solve`` on a QP of fixed dimensions.

    Args:
        n: number of variables.
        n_eq: number of equality rows (A x = b).
        n_in: number of inequality rows (G x <= h).
        box: whether the problem has lb/ub bounds (all n variables; +-inf allowed).
        name: solver name used in errors and logs.
    """

    def __init__(self, n: int, n_eq: int, n_in: int, box: bool, name: str = "daqp") -> None:
        self.n, self.n_eq, self.n_in, self.box = int(n), int(n_eq), int(n_in), bool(box)
        self.name = name
        ms = self.n if self.box else 0
        self._ms = ms
        m = ms + self.n_in + self.n_eq
        self._A = np.zeros((self.n_in + self.n_eq, self.n))
        self._upper = np.full(m, _INF)
        self._lower = np.full(m, -_INF)
        self._sense = np.zeros(m, dtype=c_int)
        self._sense[ms + self.n_in :] = 5  # equality rows
        self.last_iterations = 0

    def reset(self) -> None:
        """Nothing is carried from tick to tick (DAQP starts from an empty working set)."""

    def solve(self, problem: Problem) -> QPSolution:
        """Solve ``problem``.

        Raises:
            NoSolutionFound: DAQP's exit flag is not positive (status attached).
            SolverError: DAQP rejected the problem.
        """
        t0 = time.perf_counter()
        ms, n_in = self._ms, self.n_in
        if ms:  # DAQP takes +-inf for absent bounds as well as +-1e30
            lb, ub = problem.lb, problem.ub
            if lb is None or ub is None:
                raise SolverError(f"{self.name}: built for a problem with bounds, got none")
            self._upper[:ms] = ub
            self._lower[:ms] = lb
        if n_in:
            self._A[:n_in] = problem.G
            self._upper[ms : ms + n_in] = problem.h
        if self.n_eq:
            self._A[n_in:] = problem.A
            self._upper[ms + n_in :] = problem.b
            self._lower[ms + n_in :] = problem.b
        try:
            x, _, flag, info = daqp.solve(
                problem.P, problem.q, self._A, self._upper, self._lower, self._sense
            )
        except (ValueError, TypeError) as exc:
            raise SolverError(f"{self.name}: daqp rejected the problem: {exc}") from exc
        if flag <= 0 or not np.isfinite(x).all():
            status = _STATUS.get(int(flag), f"exit flag {flag}")
            raise NoSolutionFound(self.name, status, copy_problem(problem))
        iterations = int(info.get("iterations", -1))
        self.last_iterations = iterations
        return QPSolution(
            np.array(x, dtype=float), _STATUS.get(int(flag), str(flag)), iterations,
            time.perf_counter() - t0, self.name,
        )  # fmt: skip
