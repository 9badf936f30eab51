"""The fast solver path: one persistent ``proxsuite.proxqp.dense.QP`` per finger.

The dimensions of a formulation are fixed (11 variables on the Allegro, ``n_eq`` equality
rows, ``n_in`` inequality rows, box bounds), so the proxsuite object is built once, ``init``
on the first tick and ``update`` on the following ones, and with
``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT`` each solve starts from the previous tick's
primal and dual solution. After a failure (or :meth:`ProxsuiteWorkspace.reset`) the next
tick starts cold, on a fresh proxsuite object.

Measured on the QPs of ``formulations/qp_direction.toml`` (see ``benchmarks/bench_qp.py``):
when no inequality is active, proxsuite's equality-constrained initial guess is already the
optimum (1 iteration) and warm starting costs one more iteration; when bounds are active
(joint limits, torque limits), warm starting needs about 3.6 iterations against about 11 cold.
Warm starting is therefore the default: it bounds the worst case.
"""

from __future__ import annotations

import math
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
        max_iter: cap on proxsuite's outer iterations (reaching it is a failure).
        max_iter_in: cap on the inner iterations of each outer one. The worst-case solve
            time is about ``max_iter * max_iter_in`` inner iterations of ~3 us, so both are
            kept small; the ticks of this project need at most ~12 iterations in all.
        precondition: let proxsuite equilibrate the problem (Ruiz) at init. The QPs of this
            project are small and reasonably scaled: without it the warm solve takes fewer
            iterations (about 2 instead of 3.5 at eps_abs = 1e-9) and gives the same answer.
        check_duality_gap: also require the duality gap below ``eps_abs`` before stopping.
            Default (None): on for cold solves, off for warm ones. Cold, ticks with active
            bounds can stop with the residuals below tolerance but x still ~1e-5 from the
            optimum, and the gap check fixes that (x within ~1e-9 of DAQP's). Warm, the
            previous multipliers already make the gap small (x within ~3e-8), and the gap
            check can instead trap proxsuite in a large proximal step (its BCL heuristics
            reset mu, which the warm start then carries): hundreds of iterations on a tick
            that otherwise takes six.
        reinit_after: a solve that needed more iterations than this makes the next one start
            cold (re-init), so that a bad proximal state is not carried from tick to tick.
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
        max_iter: int = 50,
        max_iter_in: int = 10,
        precondition: bool = False,
        check_duality_gap: bool | None = None,
        reinit_after: int = 50,
        name: str = "proxsuite_warm",
    ) -> None:
        self.n, self.n_eq, self.n_in, self.box = int(n), int(n_eq), int(n_in), bool(box)
        self.warm_start = bool(warm_start)
        self.eps_abs = float(eps_abs)
        self.eps_rel = float(eps_rel)
        self.max_iter = int(max_iter)
        self.max_iter_in = int(max_iter_in)
        self.precondition = bool(precondition)
        self.check_duality_gap = (
            not self.warm_start if check_duality_gap is None else bool(check_duality_gap)
        )
        self.reinit_after = int(reinit_after)
        self.name = name
        self._l = np.full(self.n_in, -1e20) if self.n_in else None  # one-sided G x <= h
        self._qp = self._build()
        self._initialised = False
        self.last_iterations = 0

    def reset(self) -> None:
        """Forget the previous solution: the next solve starts cold (re-init)."""
        self._initialised = False

    def _build(self) -> proxqp.dense.QP:
        qp = proxqp.dense.QP(self.n, self.n_eq, self.n_in, self.box)
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = self.eps_rel
        s.max_iter = self.max_iter
        s.max_iter_in = self.max_iter_in
        s.verbose = False
        s.check_duality_gap = self.check_duality_gap
        s.eps_duality_gap_abs = self.eps_abs
        s.eps_duality_gap_rel = self.eps_rel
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
            SolverError: proxsuite rejected the problem (e.g. wrong dimensions).
        """
        t0 = time.perf_counter()
        if not self._initialised:
            # a fresh object (2 us): a re-init of the old one would warm-start from the failed
            # result and can report a feasible problem as infeasible
            self._qp = self._build()
        qp = self._qp
        try:
            if self._initialised:
                # l (the -1e20 of the one-sided G x <= h) never changes: None keeps it
                if self.box:
                    qp.update(problem.P, problem.q, problem.A, problem.b, problem.G, None,
                              problem.h, problem.lb, problem.ub)  # fmt: skip
                else:
                    qp.update(problem.P, problem.q, problem.A, problem.b, problem.G, None,
                              problem.h)  # fmt: skip
            else:
                if self.box:
                    qp.init(problem.P, problem.q, problem.A, problem.b, problem.G, self._l,
                            problem.h, problem.lb, problem.ub,
                            compute_preconditioner=self.precondition)  # fmt: skip
                else:
                    qp.init(problem.P, problem.q, problem.A, problem.b, problem.G, self._l,
                            problem.h, compute_preconditioner=self.precondition)  # fmt: skip
                self._initialised = True
            qp.solve()
        except (ValueError, RuntimeError, TypeError) as exc:
            self._initialised = False
            raise SolverError(f"{self.name}: proxsuite rejected the problem: {exc}") from exc
        res = qp.results
        info = res.info
        status = info.status
        x = res.x.copy()  # res.x views proxsuite's buffer
        if status != _SOLVED or not x.dot(x) < math.inf:  # NaN fails the comparison
            self._initialised = False
            raise NoSolutionFound(self.name, str(status).rsplit(".", 1)[-1], copy_problem(problem))
        iterations: int = info.iter
        self.last_iterations = iterations
        if iterations > self.reinit_after:
            self._initialised = False
        return QPSolution(x, "PROXQP_SOLVED", iterations, time.perf_counter() - t0, self.name)
