"""Small regularisation of every variable, so the QP is strictly convex."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Task
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.exceptions import ConfigError
from qpfinger.types import FloatArray


class Regularization(Task):
    """``w_qdd ||qdd||^2 + w_lam ||lam||^2 + w_tau ||tau||^2`` (one residual row per variable).

    With every weight > 0 the Hessian is positive definite and the solution unique, which is
    what lets different solvers agree on it.

    Args:
        layout: the variable layout.
        qdd: weight on joint accelerations [cost]/[rad/s^2]^2.
        lam: weight on the contact force [cost]/[N]^2.
        tau: weight on the torques [cost]/[N m]^2.
    """

    name: ClassVar[str] = "regularization"
    kernel_code: ClassVar[int | None] = kernels.NOOP  # constant rows (initialize)

    def __init__(self, layout: VariableLayout, qdd: float, lam: float, tau: float) -> None:
        for key, value in (("qdd", qdd), ("lam", lam), ("tau", tau)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"regularization.{key} must be finite and >= 0, got {value!r}")
        super().__init__(layout, 1.0, layout.size)
        self.w_qdd = float(qdd)
        self.w_lam = float(lam)
        self.w_tau = float(tau)
        self._eye = np.eye(layout.size)

    def row_weights(self) -> FloatArray:
        """Per-variable weights."""
        w = np.empty(self.layout.size)
        w[self.layout.qdd] = self.w_qdd
        w[self.layout.lam] = self.w_lam
        w[self.layout.tau] = self.w_tau
        return w

    def initialize(self, A: FloatArray, b: FloatArray) -> None:
        """The rows are constant: identity, zero target."""
        A[:] = self._eye
        b[:] = 0.0

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Nothing changes from tick to tick (see :meth:`initialize`)."""

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {"name": self.name, "qdd": self.w_qdd, "lam": self.w_lam, "tau": self.w_tau}
