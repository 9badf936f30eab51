"""A QP formulation: the decision vector, its blocks, their places, and the assembled QP.

The :class:`Formulation` owns the decision vector (:class:`~qpfinger.control.qp.Variables`:
the controlled chains' qdd, one force per contact, tau and, for a grasp, each held
object's 6-D acceleration). Each block names the variables its
rows touch; the formulation allocates every array of the QP once, hands each block views of
its rows restricted to its variables' columns, and at every tick (:meth:`Formulation.assemble`)
lets the blocks write and forms the cost:

    minimise   1/2 x^T P x + q^T x      with  P = 2 J_c^T W J_c,  q = -2 J_c^T W r_c,
    subject to G x <= h,  A x = b,  lb <= x <= ub,

(J_c, r_c, W) the stacked rows and weights of every task. The result is a
``qpsolvers.Problem`` over the formulation's arrays (no copy), which any solver qpsolvers knows
can solve; :meth:`Formulation.make_solver` builds the persistent warm-started proxsuite
workspace (or another backend) for its dimensions.

:meth:`QPRecipe.build <qpfinger.control.qp.QPRecipe.build>` builds the formulation of a
validated recipe for any chains and contacts: every block of the recipe is instantiated once
per contact, per chain, per object or once, as its scope says, in the recipe's order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from qpsolvers import Problem

from qpfinger.control.qp.base import Block, Task
from qpfinger.control.qp.chain import Chain, FormulationContact
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.control.qp.solution import copy_problem
from qpfinger.control.qp.solvers import QPSolver, make_solver
from qpfinger.control.qp.variables import Variables
from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def task_cost(J: FloatArray, r: FloatArray, sqrt_2w: FloatArray, P: FloatArray,
              q: FloatArray) -> None:  # fmt: skip
    """P = (S J)^T (S J), q = (S J)^T (-S r) with S = diag(sqrt(2 w)): the cost of the
    stacked task rows, skipping their zero entries (a task touches a few variables)."""
    m, nx = J.shape
    for j in range(nx):
        q[j] = 0.0
        for k in range(nx):
            P[j, k] = 0.0
    for i in range(m):
        w = sqrt_2w[i]
        wb = -w * r[i]
        for j in range(nx):
            a = w * J[i, j]
            if a != 0.0:  # NaN too
                q[j] += a * wb
                for k in range(j, nx):
                    P[j, k] += a * (w * J[i, k])
    for j in range(nx):
        for k in range(j + 1, nx):
            P[k, j] = P[j, k]


@kernel
def finite_and_bounded(store: FloatArray, lb: FloatArray, ub: FloatArray, bound: float) -> bool:
    """True when every entry of ``store`` is finite and at most ``bound`` in magnitude (the sum
    of squares bounds every entry; NaN and Inf propagate into it) and no bound is NaN."""
    acc = 0.0
    for i in range(store.shape[0]):
        acc += store[i] * store[i]
    if not acc <= bound * bound:
        return False
    for i in range(lb.shape[0]):  # noqa: SIM110 - numba compiles loops, not all(generator)
        if math.isnan(lb[i]) or math.isnan(ub[i]):
            return False
    return True


class Formulation:
    """The per-tick QP of some chains of joints and their contacts (see the module docstring).

    Args:
        chains: the controlled chains, in the order of their variables.
        contacts: the contacts, in the order of their force variables (each on one of the
            chains).
        blocks: tasks and constraints, each built with its contact, chain, object or the
            formulation's :class:`Variables` (:meth:`variables_of`); tasks in cost-row order,
            constraints in row order. Two bounds may not bound the same variable.
        objects: the held objects of a grasp (each over some of the contacts), in the order
            of their acceleration variables.

    Attributes:
        variables: the decision vector.
        tasks, constraints: the blocks.
        P, q, A, b, G, h, lb, ub: the QP's arrays (A/b, G/h, lb/ub are None when the
            formulation has no such rows).
        n_eq, n_in: numbers of equality and inequality rows.
    """

    def __init__(
        self,
        chains: Sequence[Chain],
        contacts: Sequence[FormulationContact],
        blocks: Sequence[Block],
        objects: Sequence[GraspObject] = (),
    ) -> None:
        self.chains = tuple(chains)
        self.contacts = tuple(contacts)
        self.objects = tuple(objects)
        for c in self.contacts:
            if c.chain not in self.chains:
                raise ConfigError(f"contact {c.name!r} is on a chain the formulation lacks")
        for o in self.objects:
            for held in o.contacts:
                if held not in self.contacts:
                    raise ConfigError(
                        f"object {o.name!r} is held by a contact the formulation lacks"
                    )
        self.variables = self.variables_of(self.chains, self.contacts, self.objects)
        V = self.variables
        nx = V.size
        self.tasks: tuple[Task, ...] = tuple(b for b in blocks if b.kind == "task")  # type: ignore[misc]
        self.constraints = tuple(b for b in blocks if b.kind != "task")
        for b in blocks:
            contact = getattr(b, "contact", None) if b.scope == "contact" else None
            if contact is not None:
                if contact not in self.contacts:
                    raise ConfigError(f"block {b.name!r} acts on a contact of another formulation")
                contact.attach(b)
            owner = getattr(b, "object", None) if b.scope == "object" else None
            if owner is not None and owner not in self.objects:
                raise ConfigError(f"block {b.name!r} acts on an object of another formulation")
        m = sum(t.dim for t in self.tasks)
        eqs = [c for c in self.constraints if c.kind == "equality"]
        ins = [c for c in self.constraints if c.kind == "inequality"]
        bounds = [c for c in self.constraints if c.kind == "bounds"]
        n_eq, n_in = sum(c.dim for c in eqs), sum(c.dim for c in ins)
        self.n_eq, self.n_in = n_eq, n_in
        self.J_cost = np.zeros((m, nx))
        self.r_cost = np.zeros(m)
        weights = np.concatenate([t.row_weights() for t in self.tasks]) if m else np.zeros(0)
        if not np.all(np.isfinite(weights)) or np.any(weights < 0.0):
            raise ConfigError("task weights must be finite and >= 0")
        self._sqrt_2w = np.sqrt(2.0 * weights)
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
        self.lb = np.full(nx, -math.inf) if bounds else None
        self.ub = np.full(nx, math.inf) if bounds else None
        self._bind(self.tasks, self.J_cost, self.r_cost)
        self._bind(eqs, self.A, self.b)
        self._bind(ins, self.G, self.h)
        bounded = np.zeros(nx, dtype=bool)
        for bound in bounds:
            (var,) = bound.variables()
            s = V.slice(var)
            if bounded[s].any():
                raise ConfigError(
                    f"bounds {bound.name!r} overlap another bounds constraint on the same variables"
                )
            bounded[s] = True
            assert self.lb is not None and self.ub is not None
            bound.bind((self.lb[s], self.ub[s]))
        every = (*self.tasks, *self.constraints)
        for block in every:
            block.initialize()
            if block.refresh == "never":
                block.compute()
        self._on_tick = tuple(b.compute for b in every if b.refresh == "tick")
        self._on_limits = tuple(b.compute for b in every if b.refresh == "limits")
        self._lb_k = self.lb if self.lb is not None else np.zeros(0)
        self._ub_k = self.ub if self.ub is not None else np.zeros(0)
        self._problem = Problem(self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub)

    def _bind(self, blocks: Sequence[Block], J: FloatArray | None, r: FloatArray | None) -> None:
        """Hand each block views of its rows of (J, r), restricted to its variables."""
        row = 0
        for block in blocks:
            assert J is not None and r is not None
            rows = slice(row, row + block.dim)
            views = [J[rows, self.variables.slice(v)] for v in block.variables()]
            block.bind((*views, r[rows]))
            row += block.dim

    # -- construction --------------------------------------------------------------------
    @staticmethod
    def variables_of(
        chains: Sequence[Chain],
        contacts: Sequence[FormulationContact],
        objects: Sequence[GraspObject] = (),
    ) -> Variables:
        """The decision vector of these chains, contacts and held objects."""
        return Variables(
            [(c.name, c.nv) for c in chains], [k.name for k in contacts],
            [o.name for o in objects],
        )  # fmt: skip

    def make_solver(self, backend: str, options: Mapping[str, Any] | None = None) -> QPSolver:
        """The backend ``backend`` (see :func:`~qpfinger.control.qp.make_solver`) for this
        formulation's dimensions."""
        return make_solver(
            backend, n=self.variables.size, n_eq=self.n_eq, n_in=self.n_in,
            box=self.lb is not None, options=options,
        )  # fmt: skip

    # -- lookup --------------------------------------------------------------------------
    def chain(self, name: str) -> Chain:
        """The chain called ``name``."""
        for c in self.chains:
            if c.name == name:
                return c
        raise UnknownNameError("chain", name, [c.name for c in self.chains])

    def contact(self, name: str) -> FormulationContact:
        """The contact called ``name``."""
        for c in self.contacts:
            if c.name == name:
                return c
        raise UnknownNameError("contact", name, [c.name for c in self.contacts])

    def object(self, name: str) -> GraspObject:
        """The held object called ``name``."""
        for o in self.objects:
            if o.name == name:
                return o
        raise UnknownNameError("object", name, [o.name for o in self.objects])

    def blocks(self, name: str) -> list[Block]:
        """Every block called ``name`` (one per contact or chain for those scopes)."""
        return [b for b in (*self.tasks, *self.constraints) if b.name == name]

    # -- the tick ------------------------------------------------------------------------
    def assemble(self) -> Problem:
        """Let every block write this tick's rows and form the cost; the QP as a
        ``qpsolvers.Problem`` over the formulation's arrays (no copy: use :meth:`snapshot`
        to keep one). The chains and contacts must have been updated for this tick."""
        if self._on_limits:
            changed = False
            for c in self.chains:
                if c.limits_changed:
                    changed = True
                    c.limits_changed = False
            if changed:
                for compute in self._on_limits:
                    compute()
        for compute in self._on_tick:
            compute()
        task_cost(self.J_cost, self.r_cost, self._sqrt_2w, self.P, self.q)
        return self._problem

    def finite_and_bounded(self, bound: float) -> bool:
        """True when every entry of P, q, A, b, G, h is finite and below ``bound`` in
        magnitude, and no bound is NaN (one compiled reduction over the shared store).
        Absurd magnitudes are rejected as well as NaN and Inf: they would not make the solver
        fail quickly, they would make it iterate for long."""
        return bool(finite_and_bounded(self._store, self._lb_k, self._ub_k, bound))

    def snapshot(self) -> Problem:
        """A ``qpsolvers.Problem`` over COPIES of the arrays (safe to keep, e.g. in errors)."""
        return copy_problem(self._problem)

    def describe(self) -> dict[str, Any]:
        """Variables and every block's parameters, for reports."""
        out: dict[str, Any] = {
            "variables": self.variables.size,
            "chains": [c.name for c in self.chains],
            "contacts": [c.name for c in self.contacts],
            "tasks": [t.describe() for t in self.tasks],
            "constraints": [c.describe() for c in self.constraints],
        }
        if self.objects:
            out["objects"] = [o.name for o in self.objects]
        return out
