"""Rotation task: turn the fingertip so that the measured force direction reaches the target."""

from __future__ import annotations

from typing import ClassVar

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

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``[J_w, 0, 0]`` and ``K_theta theta r - K_w J_w v - dJ_w v``."""
        kin = data.kinematics
        A[:, self._qdd] = kin.J_w
        # plain floats: fewer numpy calls for 3 rows (this runs every tick)
        kw = self.k_omega
        kt = self.k_theta * data.theta
        w = kin.J_w.dot(kin.v).tolist()  # angular velocity
        d = kin.dJw_v.tolist()
        r = data.axis.tolist()
        b[:] = (
            kt * r[0] - kw * w[0] - d[0],
            kt * r[1] - kw * w[1] - d[1],
            kt * r[2] - kw * w[2] - d[2],
        )

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "weight": self.weight,
            "k_theta": self.k_theta,
            "k_omega": self.k_omega,
        }
