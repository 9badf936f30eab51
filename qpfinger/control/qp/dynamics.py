"""Equation of motion of the finger in contact, as an equality constraint."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Constraint, ConstraintKind, compiled_fill
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray


class DynamicsConstraint(Constraint):
    """Rigid-body dynamics with the contact force: ``M qdd + h = tau - J_c^T lam``.

    ``lam`` is the force of the fingertip on the object, so the object pushes the finger with
    ``-lam`` at the contact point, whose linear Jacobian is ``J_c`` (``kinematics.J_v``, taken
    at the estimated contact). Written as ``nv`` equality rows

        [ M   J_c^T   -I ] x = -h,

    with M (nv, nv) [kg m^2], J_c (3, nv) [m], h (nv,) [N m] (Coriolis, centrifugal and
    gravity torques).
    """

    name: ClassVar[str] = "dynamics"
    kind: ClassVar[ConstraintKind] = "equality"
    kernel_code: ClassVar[int | None] = kernels.DYNAMICS

    def __init__(self, layout: VariableLayout) -> None:
        super().__init__(layout, layout.nv)
        self._qdd = layout.qdd
        self._lam = layout.lam
        self._tau = layout.tau
        self._minus_eye = -np.eye(layout.nv)

    def initialize(self, M: FloatArray, v: FloatArray) -> None:
        """Write the constant ``-I`` on the tau columns."""
        M[:, self._tau] = self._minus_eye

    def fill(self, data: QPData, M: FloatArray, v: FloatArray) -> None:
        """Write ``M`` and ``J_c^T`` (the ``-I`` is constant) and ``-h``."""
        compiled_fill(self, data, M, v)
