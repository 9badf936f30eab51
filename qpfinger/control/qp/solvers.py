"""Solver backends of the QP controller, chosen by name in a formulation recipe.

* ``"proxsuite_warm"``: the fast path, a persistent ``proxsuite.proxqp.dense.QP`` updated and
  warm-started from the previous tick (:class:`~qpfinger.control.qp.workspace.ProxsuiteWorkspace`).
* ``"proxsuite_cold"``: the same persistent object, solved cold each tick (for comparison).
* ``"daqp"``: DAQP called directly on persistent stacked buffers
  (:class:`~qpfinger.control.qp.daqp_workspace.DaqpWorkspace`): an exact active-set
  solver, the fastest cold path measured on these QPs.
* ``"daqp_warm"``: the same, warm-started from the previous tick's working set (the
  shipped recipes' backend: the fastest path, cold retry within the call on a failure).
* ``"qpsolvers:<name>"``: the generic path, ``qpsolvers.solve_problem(problem, solver=name)``
  for any backend in ``qpsolvers.available_solvers`` (``daqp``, ``proxqp``, ``osqp``, ...),
  optionally warm-started with the previous primal solution.

Every backend returns a :class:`~qpfinger.control.qp.solution.QPSolution` or raises
:class:`~qpfinger.exceptions.NoSolutionFound` with the problem attached.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import qpsolvers
from qpsolvers import Problem

from qpfinger.control.qp.daqp_workspace import DaqpWorkspace
from qpfinger.control.qp.solution import QPSolution, copy_problem
from qpfinger.control.qp.workspace import ProxsuiteWorkspace
from qpfinger.exceptions import ConfigError, NoSolutionFound, SolverError, UnknownNameError

QPSOLVERS_PREFIX = "qpsolvers:"
PROXSUITE_BACKENDS = ("proxsuite_warm", "proxsuite_cold")
DAQP_BACKENDS = ("daqp", "daqp_warm")
DIRECT_BACKENDS = (*PROXSUITE_BACKENDS, *DAQP_BACKENDS)
PROXSUITE_OPTIONS = (
    "check_duality_gap", "eps_abs", "eps_primal_inf", "eps_rel", "max_iter", "max_iter_in",
    "precondition", "reinit_after", "retry_cold",
)  # fmt: skip
"""Keyword options of :class:`~qpfinger.control.qp.workspace.ProxsuiteWorkspace`."""

_DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    # tight tolerances, so that backends agree on the (unique) solution
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "backend": "dense"},
    "osqp": {"eps_abs": 1e-7, "eps_rel": 1e-7, "polish": True},
}


class QPSolver(Protocol):
    """What the controller needs of a backend."""

    name: str

    def solve(self, problem: Problem) -> QPSolution:
        """Solve, or raise NoSolutionFound."""
        ...

    def reset(self) -> None:
        """Forget warm-start state."""
        ...


def valid_backends() -> tuple[str, ...]:
    """Every backend name accepted here, with the qpsolvers backends installed now."""
    return DIRECT_BACKENDS + tuple(QPSOLVERS_PREFIX + s for s in qpsolvers.available_solvers)


class QpsolversSolver:
    """The generic path: ``qpsolvers.solve_problem(problem, solver=name, **options)``.

    Args:
        solver: a name in ``qpsolvers.available_solvers``.
        options: keyword options forwarded to the backend (defaults: tight tolerances).
        warm_start: pass the previous primal solution as ``initvals``.
    """

    def __init__(
        self, solver: str, options: Mapping[str, Any] | None = None, warm_start: bool = False
    ) -> None:
        if solver not in qpsolvers.available_solvers:
            raise UnknownNameError("qpsolvers backend", solver, qpsolvers.available_solvers)
        self.solver = solver
        self.name = QPSOLVERS_PREFIX + solver
        self.options = {**_DEFAULT_OPTIONS.get(solver, {}), **dict(options or {})}
        self.warm_start = bool(warm_start)
        self._previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous solution."""
        self._previous = None

    def solve(self, problem: Problem) -> QPSolution:
        """Solve through qpsolvers.

        Raises:
            NoSolutionFound: ``Solution.found`` is False or x is not finite.
            SolverError: the backend raised (bad problem, bad option).
        """
        t0 = time.perf_counter()
        initvals = self._previous if self.warm_start else None
        try:
            sol = qpsolvers.solve_problem(
                problem, solver=self.solver, initvals=initvals, **self.options
            )
        except (ValueError, TypeError, qpsolvers.QPError) as exc:
            self._previous = None
            raise SolverError(f"{self.name}: {exc}") from exc
        x = sol.x
        if not sol.found or x is None or not np.isfinite(x).all():
            self._previous = None
            raise NoSolutionFound(self.name, _status(sol), copy_problem(problem))
        self._previous = x
        return QPSolution(
            x=np.asarray(x, dtype=float).copy(),
            status="found",
            iterations=_iterations(sol),
            solve_time=time.perf_counter() - t0,
            solver=self.name,
        )


def _status(sol: qpsolvers.Solution) -> str:
    info = (sol.extras or {}).get("info")
    status = getattr(info, "status", None)
    if status is not None:
        return str(status).rsplit(".", 1)[-1]
    return "not found"


def _iterations(sol: qpsolvers.Solution) -> int:
    info = (sol.extras or {}).get("info")
    it = getattr(info, "iter", None)
    if it is None and isinstance(info, Mapping):
        it = info.get("iterations")
    return int(it) if isinstance(it, int | np.integer) else -1


def check_options(backend: str, options: Mapping[str, Any]) -> None:
    """Raise ConfigError for an option the proxsuite backends do not know (qpsolvers backends
    take any keyword: they are forwarded to the solver)."""
    if backend in DAQP_BACKENDS and options:
        raise ConfigError(f"solver {backend!r} takes no options, got {sorted(options)}")
    if backend in PROXSUITE_BACKENDS:
        unknown = sorted(set(options) - set(PROXSUITE_OPTIONS))
        if unknown:
            raise ConfigError(
                f"unknown option(s) {unknown} for solver {backend!r}; "
                f"valid: {list(PROXSUITE_OPTIONS)}"
            )


def make_solver(
    backend: str,
    *,
    n: int,
    n_eq: int,
    n_in: int,
    box: bool,
    options: Mapping[str, Any] | None = None,
) -> QPSolver:
    """Build the backend named ``backend`` for a QP of the given dimensions.

    Args:
        backend: ``"proxsuite_warm"``, ``"proxsuite_cold"``, ``"daqp"``, ``"daqp_warm"`` or
            ``"qpsolvers:<name>"``.
        n, n_eq, n_in, box: dimensions of the formulation (proxsuite needs them up front).
        options: backend options. proxsuite: ``eps_abs``, ``eps_rel``, ``max_iter``,
            ``max_iter_in``, ``precondition``, ``check_duality_gap``, ``reinit_after``,
            ``eps_primal_inf``, ``retry_cold``;
            qpsolvers: ``warm_start`` (bool) and anything the backend accepts.

    Raises:
        UnknownNameError: unknown backend (the message lists the valid ones).
        ConfigError: unknown proxsuite option.
    """
    opts = dict(options or {})
    if backend in PROXSUITE_BACKENDS:
        check_options(backend, opts)
        return ProxsuiteWorkspace(
            n, n_eq, n_in, box, warm_start=backend == "proxsuite_warm", name=backend, **opts
        )
    if backend in DAQP_BACKENDS:
        check_options(backend, opts)
        return DaqpWorkspace(n, n_eq, n_in, box, warm_start=backend == "daqp_warm", name=backend)
    if backend.startswith(QPSOLVERS_PREFIX):
        name = backend[len(QPSOLVERS_PREFIX) :]
        if name not in qpsolvers.available_solvers:
            raise UnknownNameError("solver backend", backend, valid_backends())
        warm = bool(opts.pop("warm_start", False))
        return QpsolversSolver(name, opts, warm_start=warm)
    raise UnknownNameError("solver backend", backend, valid_backends())


__all__ = [
    "PROXSUITE_BACKENDS",
    "QPSOLVERS_PREFIX",
    "QPSolver",
    "QpsolversSolver",
    "make_solver",
    "valid_backends",
]
