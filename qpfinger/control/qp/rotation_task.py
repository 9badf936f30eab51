"""Rotation task: the fingertip's angular acceleration about the contact.

Two terms set the angular acceleration the task asks for, each with its own gain:

* the paper's law, ``K_theta theta r``: turn the fingertip by the rotation (theta, r) that
  takes the MEASURED force direction onto the feasible target;
* an orientation servo, ``K_R e_R``: hold the fingertip at the orientation ``R_ref`` the
  controller chose (``data.orientation``, the orientation at the start of the direction
  phase), e_R the rotation vector of ``R_ref R_WE^T``.

With the force-direction and normal-force tasks setting the contact force directly (lam),
turning the fingertip is not what turns the force: the first term only moves the finger's
free joint-space direction (rolling about the contact) for as long as theta is not zero,
noise included. The second term gives that free direction a posture, so it does not drift.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpfinger.control.qp import kernels
from qpfinger.control.qp.base import Task, compiled_fill
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray

orientation_error = kernels.orientation_error
"""Rotation vector of ``R_ref R^T`` (compiled; see :func:`kernels.orientation_error`)."""


class RotationTask(Task):
    """Angular-acceleration task of the fingertip frame {E}.

    Residual (3 rows, [rad/s^2]):

        J_w qdd + dJ_w v  -  ( K_theta theta r + K_R e_R - K_w w ),     w = J_w v,

    where (theta, r) is the axis-angle of the rotation that takes the MEASURED force direction
    onto the feasible target direction (``data.theta``, ``data.axis``) and e_R the rotation
    vector from the fingertip's orientation ``R_WE`` to ``data.orientation``. With the pivot
    task holding the contact, only the rotations about the contact that the finger's
    kinematics allow are achieved; the least-squares compromise is set by the weights.

    Args:
        layout: the variable layout.
        weight: weight [cost]/[rad/s^2]^2.
        k_theta: gain K_theta on the measured-direction error (the paper's law) [1/s^2].
        k_omega: angular damping K_w [1/s].
        k_orientation: gain K_R of the orientation servo to ``data.orientation`` [1/s^2].
    """

    name: ClassVar[str] = "rotation"
    kernel_code: ClassVar[int | None] = kernels.ROTATION

    def __init__(
        self,
        layout: VariableLayout,
        weight: float,
        k_theta: float,
        k_omega: float,
        k_orientation: float = 0.0,
    ) -> None:
        super().__init__(layout, weight, 3)
        self.k_theta = float(k_theta)
        self.k_omega = float(k_omega)
        self.k_orientation = float(k_orientation)
        self._qdd = layout.qdd

    def kernel_params(self) -> FloatArray:
        """(k_theta, k_omega, k_orientation)."""
        return np.array([self.k_theta, self.k_omega, self.k_orientation])

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``[J_w, 0, 0]`` and ``K_theta theta r + K_R e_R - K_w J_w v - dJ_w v``."""
        compiled_fill(self, data, A, b)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "weight": self.weight,
            "k_theta": self.k_theta,
            "k_omega": self.k_omega,
            "k_orientation": self.k_orientation,
        }
