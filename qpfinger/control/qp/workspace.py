"""The fast solver path: one persistent ``proxsuite.proxqp.dense.QP`` per finger.

The dimensions of a formulation are fixed (11 variables on the Allegro, ``n_eq`` equality
rows, ``n_in`` inequality rows, box bounds), so the proxsuite object is built once, ``init``
on the first tick and ``update`` on the following ones, and with
``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT`` each solve starts from the previous tick's
primal and dual solution. After a failure the next tick starts cold again.
"""

from __future__ import annotations

import time

import numpy as np
from proxsuite import proxqp
from qpsolvers import Problem

from qpfinger.control.qp.solution import QPSolution, copy_problem
from qpfinger.exceptions import NoSolutionFound, SolverError

_SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED


class ProxsuiteWorkspace:
    """A persistent dense ProxQP solver for a QP of fixed dimensions.

    Args:
        n: number of variables.
        n_eq: number of equality rows (A x = b).
        n_in: number of inequality rows (G x <= h).
        box: whether the problem has lb/ub bounds.
        warm_start: start each solve from the previous result (True) or cold (False:
            proxsuite's equality-constrained initial guess).
        eps_abs: absolute stopping tolerance on the primal and dual residuals.
        eps_rel: relative stopping tolerance.
        max_iter: iteration cap (reaching it is a failure).
        name: solver name used in errors and logs.
    """

    def __init__(
        self,
        n: int,
        n_eq: int,
        n_in: int,
        box: bool,
        *,
        warm_start: bool = True,
        eps_abs: float = 1e-9,
        eps_rel: float = 0.0,
        max_iter: int = 1000,
        name: str = "proxsuite_warm",
    ) -> None:
        self.n, self.n_eq, self.n_in, self.box = int(n), int(n_eq), int(n_in), bool(box)
        self.warm_start = bool(warm_start)
        self.eps_abs = float(eps_abs)
        self.eps_rel = float(eps_rel)
        self.max_iter = int(max_iter)
        self.name = name
        self._l = np.full(self.n_in, -1e20)  # one-sided G x <= h
        self._qp: proxqp.dense.QP | None = None
        self._initialised = False

    def reset(self) -> None:
        """Forget the previous solution: the next solve starts cold (re-init)."""
        self._initialised = False

    def _build(self) -> proxqp.dense.QP:
        qp = proxqp.dense.QP(self.n, self.n_eq, self.n_in, self.box)
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = self.eps_rel
        s.max_iter = self.max_iter
        s.verbose = False
        s.initial_guess = (
            proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if self.warm_start
            else proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        )
        return qp

    def solve(self, problem: Problem) -> QPSolution:
        """Solve ``problem`` (same dimensions at every call).

        Raises:
            NoSolutionFound: the solver did not reach SOLVED (status attached, with a copy of
                the problem); the next call re-initialises cold.
            SolverError: the problem's dimensions do not match the workspace.
        """
        t0 = time.perf_counter()
        P, q, G, h = problem.P, problem.q, problem.G, problem.h
        A, b, lb, ub = problem.A, problem.b, problem.lb, problem.ub
        if q.shape[0] != self.n or (lb is not None) != self.box:
            raise SolverError(
                f"{self.name}: problem has {q.shape[0]} variables (box: {lb is not None}), "
                f"workspace was built for {self.n} (box: {self.box})"
            )
        l = self._l if self.n_in else None
        try:
            if self._qp is None:
                self._qp = self._build()
            qp = self._qp
            if self._initialised:
                if self.box:
                    qp.update(P, q, A, b, G, l, h, lb, ub)
                else:
                    qp.update(P, q, A, b, G, l, h)
            else:
                if self.box:
                    qp.init(P, q, A, b, G, l, h, lb, ub)
                else:
                    qp.init(P, q, A, b, G, l, h)
                self._initialised = True
            qp.solve()
        except (ValueError, RuntimeError, TypeError) as exc:
            self._initialised = False
            raise SolverError(f"{self.name}: proxsuite rejected the problem: {exc}") from exc
        res = qp.results
        info = res.info
        x = res.x
        if info.status != _SOLVED or not np.isfinite(x).all():
            self._initialised = False
            raise NoSolutionFound(self.name, str(info.status).rsplit(".", 1)[-1], copy_problem(problem))
        return QPSolution(
            x=x.copy(),
            status="PROXQP_SOLVED",
            iterations=int(info.iter),
            solve_time=time.perf_counter() - t0,
            solver=self.name,
        )

