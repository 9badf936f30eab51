"""Base classes of the QP's building blocks: :class:`Task` (cost) and :class:`Constraint`.

A block computes its rows over ITS OWN variables (TSID's ``compute``, pink's
``compute_jacobian`` / ``compute_error``): a Jacobian per variable it names in
:meth:`Block.variables` and a right-hand side. The
:class:`~qpfinger.control.qp.Formulation` that owns the decision vector places them: it hands
every block, once, views of its rows of the QP's arrays restricted to the columns of its
variables (:meth:`Block.bind`), and the block writes into them at every tick
(:meth:`Block.compute`), always the same pattern (entries it never writes stay as
:meth:`Block.initialize` left them). A block whose maths is compiled keeps its kernel in its
own file, next to its class.

A **task** is a weighted least-squares residual

    cost_task(x) = sum_i w_i (J_i x - r_i)^2 = (J x - r)^T W (J x - r),

which contributes ``P += 2 J^T W J`` and ``q += -2 J^T W r`` to the QP's
``1/2 x^T P x + q^T x``. A **constraint** contributes rows of one kind: ``"equality"``
(J x = r), ``"inequality"`` (J x <= r) or ``"bounds"`` (lower <= x_v <= upper on its one
variable v).

Views handed to a block (``self.out``): for rows, one (dim, width) Jacobian view per variable,
in the order of :meth:`Block.variables`, then the (dim,) right-hand side; for bounds, the
(dim,) lower and upper bounds.

Scope: a block belongs to a contact (``"contact"``: built with its
:class:`~qpfinger.control.qp.FingertipContact`), to a chain of joints (``"chain"``: built
with its :class:`~qpfinger.control.qp.Chain`), to a held object (``"object"``: built with
its :class:`~qpfinger.control.qp.GraspObject`, for a grasp) or to the whole formulation
(``"formulation"``: built with its :class:`~qpfinger.control.qp.Variables`). A recipe's block
is instantiated once per contact, per chain, per object, or once.

Refresh: ``"tick"`` blocks compute at every tick, ``"limits"`` blocks only when a chain's
limits change, ``"never"`` blocks only once (their :meth:`Block.initialize` writes all).

State: a block that keeps state across ticks (an integrator, a trust rule, an anchor) owns it
and exposes three hooks its contact calls through this one protocol, never by the block's
name: :meth:`Block.reset` (a new episode), :meth:`Block.start` (the direction phase starts:
the chain has this tick's kinematics) and :meth:`Block.advance` (once per tick, after the
contact has its geometry; it may write the contact's data its rows read, e.g. the target
ratio or the normal-force command, and returns what it reports, or None).
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Literal

import numpy as np

from qpfinger.control.qp.contact_tick import ContactTick
from qpfinger.control.qp.variables import Variables
from qpfinger.types import FloatArray

Kind = Literal["task", "equality", "inequality", "bounds"]
Scope = Literal["contact", "chain", "object", "formulation"]
Refresh = Literal["tick", "limits", "never"]


class Block(ABC):
    """Rows of the QP over the block's own variables (see the module docstring).

    Attributes:
        dim: number of rows (for bounds: the width of the bounded variable).
        out: the views the block writes into (set by :meth:`bind`).
    """

    name: ClassVar[str] = "block"
    kind: ClassVar[Kind] = "task"
    scope: ClassVar[Scope] = "formulation"
    refresh: ClassVar[Refresh] = "tick"

    def __init__(self, dim: int) -> None:
        self.dim = int(dim)
        self.out: tuple[FloatArray, ...] = ()

    @abstractmethod
    def variables(self) -> tuple[str, ...]:
        """The variables whose columns the rows touch, in the order of the Jacobian views
        (bounds: the one bounded variable)."""

    def bind(self, out: tuple[FloatArray, ...]) -> None:
        """Keep the views to write into (see the module docstring)."""
        self.out = out

    def initialize(self) -> None:  # noqa: B027 - optional hook
        """Write the entries that never change into the zeroed views (bounds: +-inf)."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget the episode's state (a stateless block has none)."""

    def start(self) -> None:
        """The direction phase starts (the chain has this tick's kinematics): start the
        state afresh (default: :meth:`reset`)."""
        self.reset()

    def advance(self, tick: ContactTick) -> dict[str, Any] | None:
        """Advance the block's state by one tick (see the module docstring); return what it
        reports this tick (e.g. ``{"ratio_clamped": True}``, merged into the controller's
        ``Command.info``), or None. Default: stateless."""
        del tick
        return None

    @classmethod
    def is_stateful(cls) -> bool:
        """True when the class overrides :meth:`advance` (its contact then calls it)."""
        return cls.advance is not Block.advance

    @abstractmethod
    def compute(self) -> None:
        """Write this tick's rows into the views."""

    def evaluate(self, variables: Variables) -> tuple[FloatArray, FloatArray]:
        """Fresh arrays of this block, for tests and inspection (allocating).

        Returns:
            rows: (J, r) with J of shape (dim, variables.size) (zero outside the block's
            variables); bounds: (lower, upper) of shape (dim,).
        """
        kept = self.out
        try:
            if self.kind == "bounds":
                lo, hi = np.full(self.dim, -np.inf), np.full(self.dim, np.inf)
                self.bind((lo, hi))
                self.initialize()
                self.compute()
                return lo, hi
            J = np.zeros((self.dim, variables.size))
            r = np.zeros(self.dim)
            self.bind((*(J[:, variables.slice(v)] for v in self.variables()), r))
            self.initialize()
            self.compute()
            return J, r
        finally:
            self.out = kept

    def describe(self) -> dict[str, Any]:
        """Parameters for reports, derived from the constructor (the recipe's parameters:
        every argument after the owner, read back from the attribute of the same name):
        ``name``, the ``kind`` of a constraint, then the parameters in their order."""
        out: dict[str, Any] = {"name": self.name}
        if self.kind != "task":
            out["kind"] = self.kind
        for p in list(inspect.signature(type(self).__init__).parameters.values())[2:]:
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            value = getattr(self, p.name, None)
            if isinstance(value, (bool, int, float, str)) or value is None:
                out[p.name] = value
        return out


class Task(Block):
    """A weighted residual ``J x - r`` with ``dim`` rows.

    Attributes:
        weight: weight of every row [cost]/[residual unit]^2.
    """

    kind: ClassVar[Kind] = "task"

    def __init__(self, dim: int, weight: float) -> None:
        super().__init__(dim)
        self.weight = float(weight)

    def row_weights(self) -> FloatArray:
        """Weight of each residual row, shape (dim,). Constant over an episode."""
        return np.full(self.dim, self.weight)

    def cost(self, variables: Variables) -> tuple[FloatArray, FloatArray]:
        """This task's (P, q): ``P = 2 J^T W J``, ``q = -2 J^T W r`` (allocating)."""
        J, r = self.evaluate(variables)
        WJ = self.row_weights()[:, None] * J
        return 2.0 * J.T @ WJ, -2.0 * WJ.T @ r


class Constraint(Block):
    """Rows of equalities, inequalities or bounds (``kind``)."""

    kind: ClassVar[Kind] = "inequality"
