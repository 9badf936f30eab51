"""A persistent direct DAQP path: the QP handed to ``daqp.solve`` without qpsolvers' wrapping.

DAQP (a dual active-set solver) is exact up to round-off and very fast on QPs of this size.
Through ``qpsolvers.solve_problem`` most of its time goes to converting the problem; this
workspace keeps the stacked constraint arrays DAQP wants (simple bounds first, then
G x <= h, then A x = b flagged as equalities) allocated once and only copies numbers into
them at each tick.

Warm start (``warm_start=True``, the ``"daqp_warm"`` backend): DAQP is a dual active-set
method, so its natural warm start is a working set. Each solve passes the previous tick's
multipliers as ``dual_start``: the constraints with a non-zero multiplier (their sign says
which bound, lower or upper) form the initial working set, and DAQP only adds or drops the
constraints that changed. When nothing is active (most ticks) it costs what a cold solve
does (one iteration); with active bounds it takes about 1.1 iterations instead of 2.9. A
warm solve that fails is retried cold within the same call (an initial working set can be
infeasible or dependent for the new problem); only a failed cold solve raises.
"""

from __future__ import annotations

import math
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
        warm_start: start each solve from the previous solution's working set.
        name: solver name used in errors and logs.

    Attributes:
        cold_retries: warm solves that failed and were retried cold (since construction).
        false_infeasible: of those, the ones the cold retry solved.
        last_iterations: iterations of the last solve (both attempts for a retried one).
    """

    def __init__(
        self, n: int, n_eq: int, n_in: int, box: bool, *, warm_start: bool = False,
        name: str = "daqp",
    ) -> None:  # fmt: skip
        self.n, self.n_eq, self.n_in, self.box = int(n), int(n_eq), int(n_in), bool(box)
        self.warm_start = bool(warm_start)
        self.name = name
        ms = self.n if self.box else 0
        self._ms = ms
        m = ms + self.n_in + self.n_eq
        self._A = np.zeros((self.n_in + self.n_eq, self.n))
        self._upper = np.full(m, _INF)
        self._lower = np.full(m, -_INF)
        self._sense = np.zeros(m, dtype=c_int)
        self._sense[ms + self.n_in :] = 5  # equality rows
        self._dual: np.ndarray | None = None  # the previous solution's multipliers
        self.last_iterations = 0
        self.cold_retries = 0
        self.false_infeasible = 0

    def reset(self) -> None:
        """Forget the previous working set: the next solve starts cold (empty working set)."""
        self._dual = None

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
        # the previous multipliers start the working set only when a bound or an inequality
        # was active: with none, DAQP's cold start (the equalities alone) is the same start,
        # without the cost of passing them (2 us)
        dual = self._dual
        try:
            if dual is None:
                x, _, flag, info = daqp.solve(
                    problem.P, problem.q, self._A, self._upper, self._lower, self._sense
                )
            else:
                x, _, flag, info = daqp.solve(
                    problem.P, problem.q, self._A, self._upper, self._lower, self._sense,
                    dual_start=dual,
                )  # fmt: skip
            iterations: int = info["iterations"]
            if flag <= 0 and dual is not None:
                # the previous working set did not fit this problem: solve it again cold
                self.cold_retries += 1
                x, _, flag, info = daqp.solve(
                    problem.P, problem.q, self._A, self._upper, self._lower, self._sense
                )
                iterations += info["iterations"]
                self.false_infeasible += flag > 0
        except (ValueError, TypeError) as exc:
            self._dual = None
            raise SolverError(f"{self.name}: daqp rejected the problem: {exc}") from exc
        self.last_iterations = iterations
        if flag <= 0 or not x.dot(x) < math.inf:  # NaN fails the comparison
            self._dual = None
            status = _STATUS.get(int(flag), f"exit flag {flag}")
            raise NoSolutionFound(self.name, status, copy_problem(problem))
        if self.warm_start:
            lam = info["lam"]
            k = self._ms + n_in
            active = lam[:k]
            self._dual = lam if active.dot(active) > 0.0 else None
        # x is a fresh array of each call (no copy needed)
        return QPSolution(x, _STATUS.get(flag, str(flag)), iterations,
                          time.perf_counter() - t0, self.name)  # fmt: skip
