"""Pivot task: the contact point does not move (the fingertip rotates around it)."""

from __future__ import annotations

from typing import ClassVar

from qpfinger.control.qp.base import Task
from qpfinger.control.qp.layout import VariableLayout
from qpfinger.control.qp.problem_data import QPData
from qpfinger.types import FloatArray


class PivotTask(Task):
    """Contact-point acceleration task with a PD on the contact point's position.

    Residual (3 rows, [m/s^2]):

        J_c qdd + dJ_c v  -  ( -Kp (p_c - p_c0) - Kd v_c ),     v_c = J_c v,

    with J_c the linear Jacobian of the contact point (``kinematics.J_v``), ``p_c`` its
    position ``kinematics.p_point`` and ``p_c0`` the anchor ``data.anchor``. With Kd
    acting on the MATERIAL point's velocity this does not oppose rolling (a rolling contact's
    material point is momentarily at rest); Kp pulls the contact back to the anchor.

    Args:
        layout: the variable layout.
        weight: weight [cost]/[m/s^2]^2.
        kp: position gain Kp [1/s^2].
        kd: velocity gain Kd [1/s].
        anchor_reset: when the contact point moves farther than this from the anchor (the
            estimate jumped, or the contact rolled), the anchor is moved to it [m].
    """

    name: ClassVar[str] = "pivot"

    def __init__(
        self,
        layout: VariableLayout,
        weight: float,
        kp: float,
        kd: float,
        anchor_reset: float = 0.004,
    ) -> None:
        super().__init__(layout, weight, 3)
        self.kp = float(kp)
        self.kd = float(kd)
        self.anchor_reset = float(anchor_reset)
        self._qdd = layout.qdd

    def fill(self, data: QPData, A: FloatArray, b: FloatArray) -> None:
        """Write ``[J_c, 0, 0]`` and ``-Kp (p_c - p_c0) - Kd J_c v - dJ_c v``."""
        kin = data.kinematics
        A[:, self._qdd] = kin.J_v
        # plain floats: fewer numpy calls for 3 rows (this runs every tick)
        kp, kd = self.kp, self.kd
        vc = kin.J_v.dot(kin.v).tolist()  # contact point velocity
        d = kin.dJv_v.tolist()
        e = (kin.p_point - data.anchor).tolist()
        b[:] = (
            -kd * vc[0] - d[0] - kp * e[0],
            -kd * vc[1] - d[1] - kp * e[1],
            -kd * vc[2] - d[2] - kp * e[2],
        )

    def update_anchor(self, anchor: FloatArray, contact_point: FloatArray) -> bool:
        """Move ``anchor`` (in place) to ``contact_point`` if they are farther than
        ``anchor_reset`` apart; return True when it moved."""
        d = contact_point - anchor
        if float(d @ d) > self.anchor_reset * self.anchor_reset:
            anchor[:] = contact_point
            return True
        return False

    def describe(self) -> dict[str, float | int | str]:
        """Parameters for reports."""
        return {
            "name": self.name,
            "weight": self.weight,
            "kp": self.kp,
            "kd": self.kd,
            "anchor_reset": self.anchor_reset,
        }
