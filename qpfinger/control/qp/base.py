"""Base classes of the QP's building blocks: :class:`Task` (cost) and :class:`Constraint`.

A **task** is a weighted least-squares residual on the shared variable x (see
:mod:`qpfinger.control.qp.layout`):

    cost_task(x) = sum_i w_i (A_i x - b_i)^2 = (A x - b)^T W (A x - b),

which contributes ``P += 2 A^T W A`` and ``q += -2 A^T W b`` to the QP's
``1/2 x^T P x + q^T x`` (the constant is dropped).

A **constraint** contributes rows of one kind:

* ``"equality"``: A x = b,
* ``"inequality"``: G x <= h,
* ``"bounds"``: lb <= x <= ub on the slice ``variables`` of x.

Both write IN PLACE into views of preallocated arrays (:meth:`Task.fill`,
:meth:`Constraint.fill`): the views are zeroed once when the formulation is built, then
``initialize`` writes the entries that never change (e.g. an identity block) and ``fill``
writes the others at every tick, always the same pattern (entries never written stay zero).
The allocating helpers :meth:`Task.residual`, :meth:`Task.cost` and :meth:`Constraint.matrices`
are for tests and inspection.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, Literal

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.exceptions import InputError
from qpfinger.types import FloatArray

ConstraintKind = Literal["equality", "inequality", "bounds"]


class Task(ABC):
    """A weighted residual ``A x - b`` with ``dim`` rows.

    Attributes:
        name: the name a recipe uses for this task.
        layout: the variable layout.
        weight: weight of every row [cost]/[residual unit]^2.
        dim: number of residual rows.
    """

    name: ClassVar[str] = "task"
    kernel_code: ClassVar[int | None] = None
    """The block's code in :mod:`~qpfinger.control.qp.kernels` (the shipped blocks, written by
    the compiled assembly), or None for a block written in Python (its :meth:`fill` runs)."""

    def kernel_params(self) -> FloatArray:
        """The parameters the block's kernel reads, read once when the QP's buffers are built
        (as the weights are): change a block's parameters by building a new formulation."""
        return np.zeros(0)

    def __init__(self, layout: VariableLayout, weight: float, dim: int) -> None:
        self.layout = layout
        self.weight = float(weight)
        self.dim = int(dim)

    def row_weights(self) -> FloatArray:
        """Weight of each residual row, shape (dim,). Constant over an episode."""
        return np.full(self.dim, self.weight)

    def initialize(self, A: FloatArray, b: FloatArray) -> None:  # noqa: B027 - optional hook
        """Write the constant entries of the zeroed rows once (default: none)."""

    @abstractmethod
    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write the residual rows into ``A`` (dim, nx) and ``b`` (dim,) in place."""

    def residual(self, data: QPData) -> tuple[FloatArray, FloatArray]:
        """Return fresh (A, b) of this task (allocating; for tests and inspection)."""
        A = np.zeros((self.dim, self.layout.size))
        b = np.zeros(self.dim)
        self.initialize(A, b)
        self.fill(data, A, b)
        return A, b

    def cost(self, data: QPData) -> tuple[FloatArray, FloatArray]:
        """Return this task's (P, q) contribution: ``P = 2 A^T W A``, ``q = -2 A^T W b``."""
        A, b = self.residual(data)
        WA = self.row_weights()[:, None] * A
        return 2.0 * A.T @ WA, -2.0 * WA.T @ b

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {"name": self.name, "weight": self.weight}


class Constraint(ABC):
    """Rows of equalities, inequalities or bounds on the shared variable.

    Attributes:
        name: the name a recipe uses for this constraint.
        kind: ``"equality"`` (A x = b), ``"inequality"`` (G x <= h) or ``"bounds"``.
        layout: the variable layout.
        dim: number of rows (for bounds: the length of ``variables``).
        variables: for bounds, the slice of x that is bounded.
    """

    name: ClassVar[str] = "constraint"
    kind: ClassVar[ConstraintKind] = "inequality"
    kernel_code: ClassVar[int | None] = None
    """The block's code in :mod:`~qpfinger.control.qp.kernels` (the shipped blocks, written by
    the compiled assembly), or None for a block written in Python (its :meth:`fill` runs)."""

    def kernel_params(self) -> FloatArray:
        """The parameters the block's kernel reads, read once when the QP's buffers are built
        (as the weights are): change a block's parameters by building a new formulation."""
        return np.zeros(0)

    def __init__(self, layout: VariableLayout, dim: int, variables: slice | None = None) -> None:
        self.layout = layout
        self.dim = int(dim)
        self.variables = variables if variables is not None else slice(0, 0)

    def initialize(self, M: FloatArray, v: FloatArray) -> None:  # noqa: B027 - optional hook
        """Write the constant entries of the zeroed (or +-inf for bounds) rows once."""

    @abstractmethod
    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write the rows in place.

        For equalities and inequalities ``M`` is the (dim, nx) block of A or G and ``v`` the
        (dim,) block of b or h. For bounds, ``M`` and ``v`` are the (dim,) blocks of lb and
        ub for :attr:`variables`.
        """

    def matrices(self, data: QPData) -> tuple[FloatArray, FloatArray]:
        """Return fresh (M, v) of this constraint (allocating; for tests and inspection)."""
        if self.kind == "bounds":
            lo = np.full(self.dim, -np.inf)
            hi = np.full(self.dim, np.inf)
            self.initialize(lo, hi)
            self.fill(data, lo, hi)
            return lo, hi
        M = np.zeros((self.dim, self.layout.size))
        v = np.zeros(self.dim)
        self.initialize(M, v)
        self.fill(data, M, v)
        return M, v

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {"name": self.name, "kind": self.kind}


def compiled_fill(block: Task | Constraint, data: QPData, M: FloatArray, v: FloatArray) -> None:
    """``fill`` of a shipped block: its compiled kernel on ``data``, written at row 0 of the
    views ``M``, ``v`` (the rows, or lb/ub for bounds)."""
    code = block.kernel_code
    assert code is not None
    params = block.kernel_params()
    tick = kernels.tick_arrays(data)
    nv = block.layout.nv
    bounds = isinstance(block, Constraint) and block.kind == "bounds"
    rows_ok = M.shape == ((block.dim,) if bounds else (block.dim, block.layout.size))
    if not (rows_ok and v.shape == (block.dim,) and kernels.tick_shapes_ok(tick, nv)):
        raise InputError(
            f"{block.name}: the output views or the tick's arrays do not have the shapes of "
            f"this block on a finger with {nv} joints"
        )
    if bounds:
        kernels.fill_bounds(code, params, 0, M, v, tick)
    else:
        kernels.fill_rows(code, params, 0, M, v, tick)
