"""Assemble tasks and constraints into one ``qpsolvers.Problem`` (P, q, G, h, A, b, lb, ub).

The QP of one tick is

    minimise   1/2 x^T P x + q^T x      with  P = 2 A_c^T W A_c,  q = -2 A_c^T W b_c,
    subject to G x <= h,  A x = b,  lb <= x <= ub,

where (A_c, b_c, W) stack the residual rows and weights of every task. :class:`QPBuffers`
holds every array once (allocated when the formulation is built) with one view per task and
constraint, so that :func:`assemble` only writes numbers. The shipped blocks and the cost
products are written by ONE compiled call (:func:`~qpfinger.control.qp.kernels.assemble_blocks`);
blocks written in Python (no ``kernel_code``) are filled by their own ``fill`` before it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from qpsolvers import Problem

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Constraint, Task
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.control.qp.solution import copy_problem
from qpfinger.exceptions import ConfigError, InputError
from qpfinger.types import FloatArray

View = tuple[FloatArray, FloatArray]


class QPBuffers:
    """Preallocated arrays of one formulation, and the views every block writes into.

    Args:
        layout: the variable layout.
        tasks: the cost terms.
        constraints: the equality, inequality and bound blocks. Two bound blocks may not
            bound the same variable.

    Attributes:
        P, q: cost (nx, nx), (nx,).
        A, b: equalities (n_eq, nx), (n_eq,), or None when there is none.
        G, h: inequalities (n_in, nx), (n_in,), or None when there is none.
        lb, ub: bounds (nx,) (+-inf where a variable is unbounded), or None without bounds.
    """

    def __init__(
        self, layout: VariableLayout, tasks: Sequence[Task], constraints: Sequence[Constraint]
    ) -> None:
        nx = layout.size
        self.layout = layout
        self.tasks = tuple(tasks)
        self.constraints = tuple(constraints)
        m = sum(t.dim for t in self.tasks)
        n_eq = sum(c.dim for c in self.constraints if c.kind == "equality")
        n_in = sum(c.dim for c in self.constraints if c.kind == "inequality")
        self.n_eq, self.n_in = n_eq, n_in
        self.A_cost = np.zeros((m, nx))
        self.b_cost = np.zeros(m)
        weights = np.concatenate([t.row_weights() for t in self.tasks]) if m else np.zeros(0)
        if not np.all(np.isfinite(weights)) or np.any(weights < 0.0):
            raise ConfigError("task weights must be finite and >= 0")
        self._sqrt_2w = np.sqrt(2.0 * weights)  # (m,)
        # P, q, A, b, G, h are views of ONE array, so that a single reduction checks every
        # number the solver will see (:meth:`finite_and_bounded`)
        sizes = (nx * nx, nx, n_eq * nx, n_eq, n_in * nx, n_in)
        self._store = np.zeros(sum(sizes))
        offsets = np.cumsum((0, *sizes))
        part = [self._store[offsets[i] : offsets[i + 1]] for i in range(len(sizes))]
        self.P = part[0].reshape(nx, nx)
        self.q = part[1]
        self.A = part[2].reshape(n_eq, nx) if n_eq else None
        self.b = part[3] if n_eq else None
        self.G = part[4].reshape(n_in, nx) if n_in else None
        self.h = part[5] if n_in else None
        has_bounds = any(c.kind == "bounds" for c in self.constraints)
        self.lb = np.full(nx, -math.inf) if has_bounds else None
        self.ub = np.full(nx, math.inf) if has_bounds else None
        views: list[tuple[Task | Constraint, FloatArray, FloatArray]] = []
        row = 0
        for t in self.tasks:
            views.append((t, self.A_cost[row : row + t.dim], self.b_cost[row : row + t.dim]))
            row += t.dim
        i_eq = i_in = 0
        bounded = np.zeros(nx, dtype=bool)
        for c in self.constraints:
            if c.kind == "equality":
                assert self.A is not None and self.b is not None
                views.append((c, self.A[i_eq : i_eq + c.dim], self.b[i_eq : i_eq + c.dim]))
                i_eq += c.dim
            elif c.kind == "inequality":
                assert self.G is not None and self.h is not None
                views.append((c, self.G[i_in : i_in + c.dim], self.h[i_in : i_in + c.dim]))
                i_in += c.dim
            else:
                assert self.lb is not None and self.ub is not None
                if bounded[c.variables].any():
                    raise ConfigError(
                        f"bounds {c.name!r} overlap another bounds constraint on the same variables"
                    )
                bounded[c.variables] = True
                views.append((c, self.lb[c.variables], self.ub[c.variables]))
            # (bounds views are 1-D slices of lb/ub; the block writes lower, upper)
        for block, M, v in views:
            block.initialize(M, v)
        self.views = tuple(views)
        # the compiled plan: (code, kind, first row or variable) and the parameters of every
        # shipped block; the Python blocks are filled by their own ``fill``
        kinds = {"equality": kernels.KIND_EQUALITY, "inequality": kernels.KIND_INEQUALITY,
                 "bounds": kernels.KIND_BOUNDS}  # fmt: skip
        plan: list[tuple[int, int, int]] = []
        params: list[FloatArray] = []
        python_views = []
        row = i_eq = i_in = 0
        for block, M, v in views:
            if isinstance(block, Task):
                kind, first = kernels.KIND_TASK, row
                row += block.dim
            elif block.kind == "equality":
                kind, first = kinds["equality"], i_eq
                i_eq += block.dim
            elif block.kind == "inequality":
                kind, first = kinds["inequality"], i_in
                i_in += block.dim
            else:
                step = block.variables.step
                if step not in (None, 1):
                    raise ConfigError(
                        f"bounds {block.name!r}: variables must be a contiguous slice"
                    )
                kind, first = kinds["bounds"], block.variables.start or 0
            if block.kernel_code is None:
                python_views.append((block, M, v))
            elif block.kernel_code != kernels.NOOP:
                plan.append((block.kernel_code, kind, first))
                params.append(np.asarray(block.kernel_params(), dtype=float))
        self.python_views = tuple(python_views)
        self._plan = np.array(plan, dtype=np.int64).reshape(len(plan), 3)
        width = max((len(p) for p in params), default=0)
        self._params = np.zeros((len(plan), max(width, 1)))
        for i, p in enumerate(params):
            self._params[i, : len(p)] = p
        # the compiled call takes arrays for the blocks a formulation does not have
        self._A_k = self.A if self.A is not None else np.zeros((0, nx))
        self._b_k = self.b if self.b is not None else np.zeros(0)
        self._G_k = self.G if self.G is not None else np.zeros((0, nx))
        self._h_k = self.h if self.h is not None else np.zeros(0)
        self._lb_k = self.lb if self.lb is not None else np.zeros(0)
        self._ub_k = self.ub if self.ub is not None else np.zeros(0)
        self._problem = Problem(self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub)

    def problem(self) -> Problem:
        """The ``qpsolvers.Problem`` over the buffers (no copy: its arrays change at every
        :func:`assemble`; use :meth:`snapshot` to keep one)."""
        return self._problem

    def finite_and_bounded(self, bound: float) -> bool:
        """True when every entry of P, q, A, b, G, h is finite and below ``bound`` in
        magnitude, and no bound is NaN.

        One compiled sum of squares over the shared store (NaN and Inf propagate into it, and
        it bounds every entry); absurd magnitudes are rejected as well as NaN and Inf, as
        they would not make the solver fail quickly, they would make it iterate for long.
        """
        # bounds hold +-inf where a variable is unbounded: only NaN is rejected there
        return bool(kernels.finite_and_bounded(self._store, self._lb_k, self._ub_k, bound))

    def snapshot(self) -> Problem:
        """A ``qpsolvers.Problem`` over COPIES of the buffers (safe to keep, e.g. in errors)."""
        return copy_problem(self.problem())


def assemble(
    data: QPData,
    tasks: Sequence[Task],
    constraints: Sequence[Constraint],
    buffers: QPBuffers | None = None,
) -> Problem:
    """Write every block for ``data`` and return the QP as a ``qpsolvers.Problem``.

    Args:
        data: the tick's data.
        tasks: cost terms (must be the ones ``buffers`` was built for, if given).
        constraints: constraint blocks (idem).
        buffers: preallocated arrays; without them fresh ones are built (slow path).

    Returns:
        ``Problem(P, q, G, h, A, b, lb, ub)`` viewing the buffers' arrays.

    Raises:
        InputError: an array of ``data`` (kinematics, limits, contact data) does not have the
            shape of the layout's finger (nothing is written then).
    """
    if buffers is None:
        buffers = QPBuffers(tasks[0].layout if tasks else constraints[0].layout, tasks, constraints)
    for block, M, v in buffers.python_views:
        block.fill(data, M, v)
    b = buffers
    # the shipped blocks, then P = (S A)^T (S A), q = (S A)^T (-S b) with S = sqrt(2 W)
    if not kernels.assemble_blocks(
        b._plan, b._params, b.A_cost, b.b_cost, b._A_k, b._b_k, b._G_k, b._h_k, b._lb_k,
        b._ub_k, b._sqrt_2w, b.P, b.q, *kernels.tick_arrays(data),
    ):  # fmt: skip
        raise InputError(
            f"the tick's kinematics, limits or contact data do not have the shapes of a "
            f"finger with {b.layout.nv} joints (M ({b.layout.nv}, {b.layout.nv}), J_v and J_w "
            f"(3, {b.layout.nv}), q, v, h, g and the limits ({b.layout.nv},), 3-vectors "
            f"(3,), R_WE and the orientation (3, 3), tangents (3, 2), direction ratio (2,))"
        )
    return b.problem()
