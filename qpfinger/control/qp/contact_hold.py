"""Each contact point of a grasp held to the object (no relative slip), as equality rows."""

from __future__ import annotations

import math
from typing import Any, ClassVar

from qpfinger.control.qp.base import Constraint, Kind, Scope
from qpfinger.control.qp.grasp_object import GraspObject
from qpfinger.exceptions import ConfigError
from qpfinger.jit import kernel
from qpfinger.types import FloatArray


@kernel
def hold_rows(
    J_c: FloatArray, v: FloatArray, dJc_v: FloatArray, p: FloatArray, c: FloatArray,
    v_c: FloatArray, w: FloatArray, kd: float, J_qdd: FloatArray, J_a: FloatArray,
    r: FloatArray,
) -> None:  # fmt: skip
    """Rows of one contact (3): J_qdd = J_c, J_a = -[I_3, -S(p - c)], r = -dJ_c v +
    omega x (omega x (p - c)) - kd (J_c v - v_c - omega x (p - c)) [m/s^2]."""
    nv = J_c.shape[1]
    d0, d1, d2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    # omega x d and omega x (omega x d)
    e0 = w[1] * d2 - w[2] * d1
    e1 = w[2] * d0 - w[0] * d2
    e2 = w[0] * d1 - w[1] * d0
    cc = (w[1] * e2 - w[2] * e1, w[2] * e0 - w[0] * e2, w[0] * e1 - w[1] * e0)
    vo = (v_c[0] + e0, v_c[1] + e1, v_c[2] + e2)
    for i in range(3):
        vf = 0.0
        for j in range(nv):
            J_qdd[i, j] = J_c[i, j]
            vf += J_c[i, j] * v[j]
        r[i] = -dJc_v[i] + cc[i] - kd * (vf - vo[i])
        for j in range(3):
            J_a[i, j] = -1.0 if i == j else 0.0
    # -(-S(d)) = S(d): alpha x d = -d x alpha
    J_a[0, 3], J_a[0, 4], J_a[0, 5] = 0.0, -d2, d1
    J_a[1, 3], J_a[1, 4], J_a[1, 5] = d2, 0.0, -d0
    J_a[2, 3], J_a[2, 4], J_a[2, 5] = -d1, d0, 0.0


class ContactHold(Constraint):
    """Every contact point of the grasp moves with the object (no relative slip).

    For each contact k (3 rows, [m/s^2]), the acceleration of the fingertip's material point
    at the contact equals that of the object's material point there:

        J_k qdd_k + dJ_k v_k = a_c + alpha x r_k + omega x (omega x r_k)
                               - kd (J_k v_k - v_c - omega x r_k),       r_k = p_k - c,

    with J_k the linear Jacobian of the contact point of k's chain (``kinematics.J_v``, at the
    estimated contact p_k), (c, v_c, omega) the object's centre of mass, its velocity and its
    angular velocity, a_o = [a_c; alpha] the object's acceleration. ``kd`` [1/s] damps the
    relative velocity of the two material points (the rows are then the rigid-contact model
    with a first-order correction of a slip already under way, as
    :class:`~qpfinger.control.qp.PivotTask` for a fixed object). Written as rows over each
    chain's qdd and the object's acceleration:

        [ J_k  |  -I_3   S(r_k) ] [qdd_k; a_o] = -dJ_k v_k + omega x (omega x r_k) - kd (...).

    Args:
        object: the held object (one group of 3 rows per contact, in its order).
        kd: gain on the relative velocity of the contact points [1/s].
    """

    name: ClassVar[str] = "contact_hold"
    kind: ClassVar[Kind] = "equality"
    scope: ClassVar[Scope] = "object"

    def __init__(self, object: GraspObject, kd: float = 40.0) -> None:
        if not (math.isfinite(kd) and kd >= 0.0):
            raise ConfigError(f"contact_hold.kd must be finite and >= 0, got {kd!r}")
        super().__init__(3 * len(object.contacts))
        self.object = object
        self.kd = float(kd)

    def variables(self) -> tuple[str, ...]:
        """The object's acceleration, then the qdd of each contact's chain."""
        return (self.object.accel, *(c.chain.qdd for c in self.object.contacts))

    def compute(self) -> None:
        """Write each contact's three rows."""
        o = self.object
        out = self.out
        J_a, r = out[0], out[-1]
        for i, c in enumerate(o.contacts):
            k = c.kinematics
            rows = slice(3 * i, 3 * i + 3)
            hold_rows(k.J_v, k.v, k.dJv_v, k.p_point, o.position, o.velocity,
                      o.angular_velocity, self.kd, out[1 + i][rows], J_a[rows],
                      r[rows])  # fmt: skip

    def describe(self) -> dict[str, Any]:
        """Parameters for reports."""
        return {"name": self.name, "kind": self.kind, "kd": self.kd}
