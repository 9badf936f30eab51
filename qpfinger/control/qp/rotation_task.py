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

import math
from typing import ClassVar

from qpfinger.control.qp.base import Task
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray


def orientation_error(R_ref: FloatArray, R: FloatArray) -> tuple[float, float, float]:
    """Rotation vector e (axis * angle, in {W}) of ``R_ref R^T``: R_ref = exp([e]) R [rad].

    Exact for angles below pi (angle = atan2(|vee|, (tr - 1)/2)); zero for equal rotations.
    """
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = (R_ref @ R.T).tolist()
    x = 0.5 * (e21 - e12)
    y = 0.5 * (e02 - e20)
    z = 0.5 * (e10 - e01)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (0.0, 0.0, 0.0)
    c = 0.5 * (e00 + e11 + e22 - 1.0)
    k = math.atan2(s, c) / s
    return (k * x, k * y, k * z)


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

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``[J_w, 0, 0]`` and ``K_theta theta r + K_R e_R - K_w J_w v - dJ_w v``."""
        kin = data.kinematics
        A[:, self._qdd] = kin.J_w
        # plain floats: fewer numpy calls for 3 rows (this runs every tick)
        kw = self.k_omega
        kt = self.k_theta * data.theta
        w = kin.J_w.dot(kin.v).tolist()  # angular velocity
        d = kin.dJw_v.tolist()
        r = data.axis.tolist()
        b0 = kt * r[0] - kw * w[0] - d[0]
        b1 = kt * r[1] - kw * w[1] - d[1]
        b2 = kt * r[2] - kw * w[2] - d[2]
        kr = self.k_orientation
        if kr != 0.0:
            e = orientation_error(data.orientation, kin.R_WE)
            b0, b1, b2 = b0 + kr * e[0], b1 + kr * e[1], b2 + kr * e[2]
        b[:] = (b0, b1, b2)

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "weight": self.weight,
            "k_theta": self.k_theta,
            "k_omega": self.k_omega,
            "k_orientation": self.k_orientation,
        }
