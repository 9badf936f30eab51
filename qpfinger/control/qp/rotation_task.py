"""Rotation task: turn the fingertip so that the measured force direction reaches the target."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpfinger.control.qp.base import Task
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray


class RotationTask(Task):
    """Angular-acceleration task of the fingertip frame {E} (the paper's K_theta theta r law).

    Residual (3 rows, [rad/s^2]):

        J_w qdd + dJ_w v  -  ( K_theta theta r - K_w w ),     w = J_w v,

    where (theta, r) is the axis-angle of the rotation that takes the MEASURED force direction
    onto the feasible target direction (``data.theta``, ``data.axis``). With the pivot task
    holding the contact, only the rotations about the contact that the finger's kinematics
    allow are achieved; the least-squares compromise is set by the weights.

    Args:
        layout: the variable layout.
        weight: weight [cost]/[rad/s^2]^2.
        k_theta: orientation gain K_theta [1/s^2].
        k_omega: angular damping K_w [1/s].
    """

    name: ClassVar[str] = "rotation"

    def __init__(
        self, layout: VariableLayout, weight: float, k_theta: float, k_omega: float
    ) -> None:
        super().__init__(layout, weight, 3)
        self.k_theta = float(k_theta)
        self.k_omega = float(k_omega)
        self._qdd = layout.qdd
        self._tmp = np.zeros(3)

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``[J_w, 0, 0]`` and ``K_theta theta r - K_w J_w v - dJ_w v``."""
        kin = data.kinematics
        A[:, self._qdd] = kin.J_w
        np.matmul(kin.J_w, kin.v, out=b)
        b *= -self.k_omega
        b -= kin.dJw_v
        tmp = np.multiply(data.axis, self.k_theta * data.theta, out=self._tmp)
        b += tmp

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "weight": self.weight,
            "k_theta": self.k_theta,
            "k_omega": self.k_omega,
        }
