"""Rotation task: the fingertip's angular acceleration about the contact.

Two terms set the angular acceleration the task asks for, each with its own gain:

* the paper's law, ``K_theta theta r``: turn the fingertip by the rotation (theta, r) that
  takes the MEASURED force direction onto the feasible target;
* an orientation servo, ``K_R e_R``: hold the fingertip at the orientation ``R_ref`` the
  controller chose (the contact's ``orientation``, the orientation at the start of the
  direction phase), e_R the rotation vector of ``R_ref R_WE^T``.

With the force-direction and normal-force tasks setting the contact force directly (f),
turning the fingertip is not what turns the force: the first term only moves the finger's
free joint-space direction (rolling about the contact) for as long as theta is not zero,
noise included. The second term gives that free direction a posture, so it does not drift.
"""

from __future__ import annotations

import math
from typing import ClassVar

from qpfinger.control.qp.base import Scope, Task
from qpfinger.control.qp.chain import ContactLike
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def orientation_error(R_ref: FloatArray, R: FloatArray) -> tuple[float, float, float]:
    """Rotation vector e (axis * angle, in {W}) of ``R_ref R^T``: R_ref = exp([e]) R [rad].

    Exact for angles below pi (angle = atan2(|vee|, (tr - 1)/2)); zero for equal rotations.
    """

    def e(a: int, b: int) -> float:  # (R_ref R^T)[a, b]
        return R_ref[a, 0] * R[b, 0] + R_ref[a, 1] * R[b, 1] + R_ref[a, 2] * R[b, 2]

    x = 0.5 * (e(2, 1) - e(1, 2))
    y = 0.5 * (e(0, 2) - e(2, 0))
    z = 0.5 * (e(1, 0) - e(0, 1))
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (0.0, 0.0, 0.0)
    c = 0.5 * (e(0, 0) + e(1, 1) + e(2, 2) - 1.0)
    k = math.atan2(s, c) / s
    return (k * x, k * y, k * z)


@kernel
def rotation_rows(
    J_w: FloatArray, v: FloatArray, dJw_v: FloatArray, R: FloatArray, R_ref: FloatArray,
    theta: float, axis: FloatArray, k_theta: float, k_omega: float, k_orientation: float,
    J: FloatArray, r: FloatArray,
) -> None:  # fmt: skip
    """J = J_w (3, nv) on qdd, r = k_theta theta axis + k_R e_R - k_w J_w v - dJ_w v
    [rad/s^2] (e_R = :func:`orientation_error` (R_ref, R), skipped when k_R = 0)."""
    nv = J_w.shape[1]
    kt = k_theta * theta
    e0 = e1 = e2 = 0.0
    if k_orientation != 0.0:
        e0, e1, e2 = orientation_error(R_ref, R)
    for i in range(3):
        w = 0.0
        for j in range(nv):
            J[i, j] = J_w[i, j]
            w += J_w[i, j] * v[j]
        b = kt * axis[i] - k_omega * w - dJw_v[i]
        if k_orientation != 0.0:
            b = b + k_orientation * (e0 if i == 0 else (e1 if i == 1 else e2))
        r[i] = b


class RotationTask(Task):
    """Angular-acceleration task of the fingertip frame {E} about the contact.

    Residual (3 rows, [rad/s^2]) over the chain's joint accelerations:

        J_w qdd + dJ_w v  -  ( K_theta theta r + K_R e_R - K_w w ),     w = J_w v,

    where (theta, r) is the axis-angle of the rotation that takes the MEASURED force
    direction onto the feasible target direction (the contact's ``theta`` and ``axis``) and
    e_R the rotation vector from the fingertip's orientation ``R_WE`` to the contact's
    ``orientation``. With the pivot task holding the contact, only the rotations about the
    contact that the finger's kinematics allow are achieved; the least-squares compromise is
    set by the weights.

    Args:
        contact: the contact.
        weight: weight [cost]/[rad/s^2]^2.
        k_theta: gain K_theta on the measured-direction error (the paper's law) [1/s^2].
        k_omega: angular damping K_w [1/s].
        k_orientation: gain K_R of the orientation servo [1/s^2].
    """

    name: ClassVar[str] = "rotation"
    scope: ClassVar[Scope] = "contact"

    def __init__(
        self,
        contact: ContactLike,
        weight: float,
        k_theta: float = 20.0,
        k_omega: float = 5.0,
        k_orientation: float = 0.0,
    ) -> None:
        super().__init__(3, weight)
        self.contact = contact
        self.k_theta = float(k_theta)
        self.k_omega = float(k_omega)
        self.k_orientation = float(k_orientation)

    def variables(self) -> tuple[str, ...]:
        """The chain's joint accelerations."""
        return (self.contact.chain.qdd,)

    def compute(self) -> None:
        """Write ``J_w`` and ``K_theta theta r + K_R e_R - K_w J_w v - dJ_w v``."""
        c = self.contact
        k = c.chain.kinematics
        assert k is not None, "Chain.update() first"
        J, r = self.out
        rotation_rows(k.J_w, k.v, k.dJw_v, k.R_WE, c.orientation, c.theta, c.axis,
                      self.k_theta, self.k_omega, self.k_orientation, J, r)  # fmt: skip
