"""Small regularisation of every variable, so the QP is strictly convex."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Refresh, Scope, Task
from qpfinger.control.qp.variables import Variables
from qpfinger.exceptions import ConfigError
from qpfinger.types import FloatArray


class Regularization(Task):
    """``w_qdd ||qdd||^2 + w_f sum_k ||f_k||^2 + w_tau ||tau||^2 + w_a sum_o ||a_o||^2`` (one
    residual row per variable: identity rows, zero targets; constant, written once; the last
    term only for a grasp, over each held object's acceleration).

    With every weight > 0 the Hessian is positive definite and the solution unique, which is
    what lets different solvers agree on it.

    Args:
        variables: the formulation's variables.
        qdd: weight on joint accelerations [cost]/[rad/s^2]^2.
        lam: weight on the contact forces [cost]/[N]^2.
        tau: weight on the torques [cost]/[N m]^2.
        accel: weight on the held objects' accelerations [cost]/[m/s^2]^2 (and
            [cost]/[rad/s^2]^2).
    """

    name: ClassVar[str] = "regularization"
    scope: ClassVar[Scope] = "formulation"
    refresh: ClassVar[Refresh] = "never"

    def __init__(
        self, variables: Variables, qdd: float = 1e-3, lam: float = 1e-4, tau: float = 1e-3,
        accel: float = 1e-6,
    ) -> None:  # fmt: skip
        for key, value in (("qdd", qdd), ("lam", lam), ("tau", tau), ("accel", accel)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"regularization.{key} must be finite and >= 0, got {value!r}")
        super().__init__(variables.size, 1.0)
        self.vars = variables
        self.qdd = float(qdd)
        self.lam = float(lam)
        self.tau = float(tau)
        self.accel = float(accel)

    def variables(self) -> tuple[str, ...]:
        """qdd, every contact force, tau, every object's acceleration: all of x, in order."""
        V = self.vars
        return ("qdd", *(f"force:{c}" for c in V.contacts), "tau",
                *(f"accel:{o}" for o in V.objects))  # fmt: skip

    def row_weights(self) -> FloatArray:
        """Per-variable weights."""
        w = np.full(self.vars.size, self.lam)
        w[self.vars.slice("qdd")] = self.qdd
        w[self.vars.slice("tau")] = self.tau
        for o in self.vars.objects:
            w[self.vars.slice(f"accel:{o}")] = self.accel
        return w

    def initialize(self) -> None:
        """The rows are constant: identity, zero target."""
        row = 0
        for J in self.out[:-1]:
            for j in range(J.shape[1]):
                J[row + j, j] = 1.0
            row += J.shape[1]

    def compute(self) -> None:
        """Nothing changes from tick to tick (see :meth:`initialize`)."""
