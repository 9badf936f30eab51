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

A warm start can make proxsuite call a feasible problem infeasible. Its certificate of primal
infeasibility is a dual step ``dy`` with ``||C^T dy|| <= eps_primal_inf ||dy||`` (and a
negative support value), a test RELATIVE to the size of the step. The rows of these QPs are
not equilibrated (``precondition`` is off: it costs iterations), and the dynamics rows carry
the finger's inertia (1e-5 to 1e-4 kg m^2), so a large first dual step from the previous
tick's multipliers (weights up to 1e5) along those rows passes the test at the default
``eps_primal_inf = 1e-4``: on 22 of 200 independent random ticks (the stress test of
``tests/test_qp_solvers.py``) the warm path reported ``PROXQP_PRIMAL_INFEASIBLE`` where a cold
solve and DAQP both solve (constraint residual <= 2e-10). A tighter ``eps_primal_inf`` removes
the false certificates but lets a truly infeasible tick run to ``max_iter`` (about 4x longer).
The warm path therefore keeps proxsuite's test and, when a WARM solve ends in anything but
SOLVED, retries the same problem cold on a fresh object within the same call
(:attr:`ProxsuiteWorkspace.cold_retries` counts them); only a failed cold solve raises.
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
        eps_primal_inf: proxsuite's relative threshold of its primal-infeasibility
            certificate (its default 1e-4; see the module docstring).
        retry_cold: after a warm solve that did not reach SOLVED, solve the same problem cold
            (a fresh object, the equality-constrained guess, the duality-gap check) before
            raising (default: True for the warm path).
        name: solver name used in errors and logs.

    Attributes:
        cold_retries: warm solves that failed and were retried cold (since construction).
        false_infeasible: of those, the ones whose cold retry solved the problem: the warm
            attempt had called a feasible problem infeasible (or stopped short of it).
        last_iterations: iterations of the last solve (both attempts for a retried one).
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
        eps_primal_inf: float = 1e-4,
        retry_cold: bool | None = None,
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
        self.eps_primal_inf = float(eps_primal_inf)
        self.retry_cold = self.warm_start if retry_cold is None else bool(retry_cold)
        self.name = name
        self._l = np.full(self.n_in, -1e20) if self.n_in else None  # one-sided G x <= h
        self._qp = self._build()
        self._initialised = False
        self.last_iterations = 0
        self.cold_retries = 0
        self.false_infeasible = 0

    def reset(self) -> None:
        """Forget the previous solution: the next solve starts cold (re-init)."""
        self._initialised = False

    def _build(self, warm: bool | None = None) -> proxqp.dense.QP:
        """A fresh proxsuite object; ``warm`` (default: the workspace's mode) picks the
        initial guess and the duality-gap check (a cold object checks the gap)."""
        warm = self.warm_start if warm is None else warm
        qp = proxqp.dense.QP(self.n, self.n_eq, self.n_in, self.box)
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = self.eps_rel
        s.max_iter = self.max_iter
        s.max_iter_in = self.max_iter_in
        s.verbose = False
        s.check_duality_gap = self.check_duality_gap if warm == self.warm_start else not warm
        s.eps_duality_gap_abs = self.eps_abs
        s.eps_duality_gap_rel = self.eps_rel
        s.eps_primal_inf = self.eps_primal_inf
        s.initial_guess = (
            proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if warm
            else proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        )
        return qp

    def _make_warm(self, qp: proxqp.dense.QP) -> None:
        """Switch a cold-built object to the warm path's settings (after its first solve)."""
        s = qp.settings
        s.check_duality_gap = self.check_duality_gap
        s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT

    def _init(self, qp: proxqp.dense.QP, problem: Problem) -> None:
        if self.box:
            qp.init(problem.P, problem.q, problem.A, problem.b, problem.G, self._l,
                    problem.h, problem.lb, problem.ub,
                    compute_preconditioner=self.precondition)  # fmt: skip
        else:
            qp.init(problem.P, problem.q, problem.A, problem.b, problem.G, self._l,
                    problem.h, compute_preconditioner=self.precondition)  # fmt: skip

    def solve(self, problem: Problem) -> QPSolution:
        """Solve ``problem`` (same dimensions at every call).

        Raises:
            NoSolutionFound: the solver did not reach SOLVED (status attached, with a copy of
                the problem); the next call re-initialises cold.
            SolverError: proxsuite rejected the problem (e.g. wrong dimensions).
        """
        t0 = time.perf_counter()
        warm = self._initialised and self.warm_start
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
                self._init(qp, problem)
                self._initialised = True
            qp.solve()
            res = qp.results
            info = res.info
            status = info.status
            iterations: int = info.iter
            if status != _SOLVED and warm and self.retry_cold:
                # the warm attempt failed: the same problem, cold, on a fresh object
                self.cold_retries += 1
                qp = self._qp = self._build(warm=False)
                self._init(qp, problem)
                qp.solve()
                res = qp.results
                info = res.info
                status = info.status
                iterations += info.iter
                if status == _SOLVED:
                    self.false_infeasible += 1
                    self._make_warm(qp)
        except (ValueError, RuntimeError, TypeError) as exc:
            self._initialised = False
            raise SolverError(f"{self.name}: proxsuite rejected the problem: {exc}") from exc
        x = res.x.copy()  # res.x views proxsuite's buffer
        self.last_iterations = iterations
        if status != _SOLVED or not x.dot(x) < math.inf:  # NaN fails the comparison
            self._initialised = False
            raise NoSolutionFound(self.name, str(status).rsplit(".", 1)[-1], copy_problem(problem))
        if iterations > self.reinit_after:
            self._initialised = False
        return QPSolution(x, "PROXQP_SOLVED", iterations, time.perf_counter() - t0, self.name)
