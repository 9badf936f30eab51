"""Newton-Euler equation of a held object over its contact forces, as an equality constraint."""

from __future__ import annotations

from typing import ClassVar

from qpfinger.control.qp.base import Constraint, Kind, Scope
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def object_rows(
    mass: float, I_W: FloatArray, w: FloatArray, gravity: FloatArray, J_a: FloatArray,
    r: FloatArray,
) -> None:  # fmt: skip
    """J_a (6, 6) = blkdiag(m I_3, I_W) on a_o; r = [m g; -omega x (I_W omega)] [N, N m]."""
    for i in range(3):
        J_a[i, i] = mass
        for j in range(3):
            J_a[3 + i, 3 + j] = I_W[i, j]
    L0 = I_W[0, 0] * w[0] + I_W[0, 1] * w[1] + I_W[0, 2] * w[2]
    L1 = I_W[1, 0] * w[0] + I_W[1, 1] * w[1] + I_W[1, 2] * w[2]
    L2 = I_W[2, 0] * w[0] + I_W[2, 1] * w[1] + I_W[2, 2] * w[2]
    r[0] = mass * gravity[0]
    r[1] = mass * gravity[1]
    r[2] = mass * gravity[2]
    r[3] = -(w[1] * L2 - w[2] * L1)
    r[4] = -(w[2] * L0 - w[0] * L2)
    r[5] = -(w[0] * L1 - w[1] * L0)


@kernel
def wrench_columns(p: FloatArray, c: FloatArray, J_f: FloatArray) -> None:
    """J_f (6, 3) = -[I_3; S(p - c)]: the wrench about c of a force at p, moved to the left
    [-, m]."""
    x, y, z = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    for i in range(3):
        for j in range(3):
            J_f[i, j] = -1.0 if i == j else 0.0
    J_f[3, 0], J_f[3, 1], J_f[3, 2] = 0.0, z, -y
    J_f[4, 0], J_f[4, 1], J_f[4, 2] = -z, 0.0, x
    J_f[5, 0], J_f[5, 1], J_f[5, 2] = y, -x, 0.0


class ObjectDynamics(Constraint):
    """Newton-Euler equation of the held object, about its centre of mass c, in {W}:

        m a_c                        = sum_k f_k + m g,
        I_W alpha + omega x I_W omega = sum_k (p_k - c) x f_k,

    f_k the force of contact k's fingertip ON the object (the formulation's ``force:<k>``),
    applied at the contact point p_k (the contact's ``kinematics.p_point``), m and
    I_W = R_WO I_O R_WO^T the object's ESTIMATED mass [kg] and inertia [kg m^2], g gravity
    [m/s^2]. Written as 6 equality rows over the object's acceleration a_o = [a_c; alpha]
    and every contact force (the grasp matrix G = [I_3 ...; S(p_k - c) ...] moved left):

        [ blkdiag(m I_3, I_W) | -G_1 ... -G_p ] = [ m g ; -omega x I_W omega ].

    Args:
        object: the held object (its contacts are the rows' force columns, in its order).
    """

    name: ClassVar[str] = "object_dynamics"
    kind: ClassVar[Kind] = "equality"
    scope: ClassVar[Scope] = "object"

    def __init__(self, object: GraspObject) -> None:
        super().__init__(6)
        self.object = object

    def variables(self) -> tuple[str, ...]:
        """The object's acceleration, then the force of each of its contacts."""
        return (self.object.accel, *(c.force for c in self.object.contacts))

    def compute(self) -> None:
        """Write the inertia, each contact's grasp-matrix columns and the bias wrench."""
        o = self.object
        out = self.out
        object_rows(o.mass, o.inertia_W, o.angular_velocity, o.gravity, out[0], out[-1])
        for i, c in enumerate(o.contacts):
            wrench_columns(c.kinematics.p_point, o.position, out[1 + i])
