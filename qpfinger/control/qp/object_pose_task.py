"""Object pose task: the held object's pose held (or tracked) through its acceleration."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from qpfinger.control.qp.base import Scope, Task
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.control.qp.rotation_task import orientation_error
from qpfinger.exceptions import ConfigError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def pose_rows(
    p: FloatArray, p_ref: FloatArray, R: FloatArray, R_ref: FloatArray, v: FloatArray,
    w: FloatArray, kp: float, kd: float, kp_rot: float, kd_rot: float, mass: float,
    I_W: FloatArray, J: FloatArray, r: FloatArray,
) -> None:  # fmt: skip
    """J = blkdiag(sqrt(m) I_3, L^T) on a_o, r = J a* with a* = [kp (p_ref - p) - kd v;
    kp_rot e_R - kd_rot omega] (e_R the rotation vector of R_ref R^T,
    :func:`~qpfinger.control.qp.rotation_task.orientation_error`) and I_W = L L^T (Cholesky):
    the residual's square is (a - a*)^T blkdiag(m I_3, I_W) (a - a*) [N m/s^2 ... kg m^2/s^4]."""
    e0, e1, e2 = orientation_error(R_ref, R)
    e = (e0, e1, e2)
    target = np.empty(6)
    for i in range(3):
        target[i] = kp * (p_ref[i] - p[i]) - kd * v[i]
        target[3 + i] = kp_rot * e[i] - kd_rot * w[i]
    # Cholesky of the 3x3 inertia: I_W = L L^T, L lower triangular
    L = np.zeros((3, 3))
    for i in range(3):
        for j in range(i + 1):
            acc = I_W[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(max(acc, 1e-30))
            else:
                L[i, j] = acc / L[j, j]
    sm = math.sqrt(mass)
    for i in range(3):
        J[i, i] = sm
        r[i] = sm * target[i]
        acc = 0.0
        for j in range(3):
            J[3 + i, 3 + j] = L[j, i]  # L^T
            acc += L[j, i] * target[3 + j]
        r[3 + i] = acc


class ObjectPoseTask(Task):
    """The object's acceleration follows a PD on its pose (6 rows over a_o = [a_c; alpha]):

        a_c   -> kp (c_ref - c) - kd v_c                      [m/s^2]
        alpha -> kp_rot e_R - kd_rot omega,  R_ref = exp([e_R]) R_WO     [rad/s^2]

    weighted by the object's estimated inertia: the cost is
    ``weight (a - a*)^T blkdiag(m I_3, I_W) (a - a*)`` (Gauss's least constraint), so that
    where the grasp cannot give the object a*, the QP lets it deviate the way that costs the
    least acceleration energy. A pinch of two point contacts cannot resist a moment about the
    line of its contacts: with unweighted rows the QP would rather push the whole object
    sideways (1 m/s^2 for a 50 g sphere) than let its tiny inertia about that line turn.

    (c_ref, R_ref) the object's reference pose (:meth:`GraspObject.start
    <qpfinger.control.qp.GraspObject.start>` holds the pose of the grasp's start; a tracking
    caller moves it).

    Args:
        object: the held object.
        weight: weight [cost]/([kg] [m/s^2]^2).
        kp, kd: position [1/s^2] and velocity [1/s] gains.
        kp_rot, kd_rot: orientation [1/s^2] and angular-velocity [1/s] gains.
    """

    name: ClassVar[str] = "object_pose"
    scope: ClassVar[Scope] = "object"

    def __init__(
        self, object: GraspObject, weight: float, kp: float = 100.0, kd: float = 20.0,
        kp_rot: float = 100.0, kd_rot: float = 20.0,
    ) -> None:  # fmt: skip
        for key, value in (("kp", kp), ("kd", kd), ("kp_rot", kp_rot), ("kd_rot", kd_rot)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"object_pose.{key} must be finite and >= 0, got {value!r}")
        super().__init__(6, weight)
        self.object = object
        self.kp, self.kd = float(kp), float(kd)
        self.kp_rot, self.kd_rot = float(kp_rot), float(kd_rot)

    def variables(self) -> tuple[str, ...]:
        """The object's acceleration."""
        return (self.object.accel,)

    def compute(self) -> None:
        """Write the PD's target acceleration."""
        o = self.object
        pose_rows(o.position, o.reference_position, o.rotation, o.reference_rotation,
                  o.velocity, o.angular_velocity, self.kp, self.kd, self.kp_rot, self.kd_rot,
                  o.mass, o.inertia_W, self.out[0], self.out[1])  # fmt: skip

    def describe(self) -> dict[str, Any]:
        """Parameters for reports."""
        return {"name": self.name, "weight": self.weight, "kp": self.kp, "kd": self.kd,
                "kp_rot": self.kp_rot, "kd_rot": self.kd_rot}  # fmt: skip
