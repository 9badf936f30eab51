"""Pivot task: the fingertip rotates (rolls) about the contact without sliding on the object."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from qpfinger.control.qp.base import Scope, Task
from qpfinger.control.qp.chain import ContactLike
from qpfinger.control.qp.contact_tick import ContactTick
from qpfinger.jit import kernel
from qpfinger.types import FloatArray

_RESET = {"anchor_reset": True}


@kernel
def pivot_rows(
    J_c: FloatArray, v: FloatArray, dJc_v: FloatArray, p_c: FloatArray, anchor: FloatArray,
    kp: float, kd: float, J: FloatArray, r: FloatArray,
) -> None:  # fmt: skip
    """J = J_c (3, nv) on qdd, r = -kd J_c v - dJ_c v - kp (p_c - p_c0) [m/s^2]."""
    nv = J_c.shape[1]
    for i in range(3):
        vc = 0.0
        for j in range(nv):
            J[i, j] = J_c[i, j]
            vc += J_c[i, j] * v[j]
        b = -kd * vc - dJc_v[i]
        if kp != 0.0:
            b = b - kp * (p_c[i] - anchor[i])
        r[i] = b


class PivotTask(Task):
    """Contact-point acceleration task: the material point at the contact does not slide.

    Residual (3 rows, [m/s^2]) over the chain's joint accelerations:

        J_c qdd + dJ_c v  -  ( -Kp (p_c - p_c0) - Kd v_c ),     v_c = J_c v,

    with J_c the linear Jacobian of the contact point (the contact's ``kinematics.J_v``, at
    the ESTIMATED contact), ``p_c`` its position ``kinematics.p_point`` and ``p_c0`` the
    task's ``anchor`` (its state: the contact point when the direction phase starts).

    A round fingertip cannot pivot about a material point of its skin without sinking into
    (or lifting off) the object: turning it about the contact is ROLLING, which moves the
    contact point over both surfaces while the material point at the contact is momentarily
    at rest. The task therefore holds the material point's velocity (Kd on v_c does not
    oppose rolling) and the anchor is the point ON THE OBJECT where the contact would be had
    the fingertip only rolled: :meth:`update_anchor` moves it every tick by the contact
    point's displacement less the material point's own motion,

        p_c0 <- p_c0 + (p_c(t) - p_c(t - dt)) - v_c dt,

    so that ``p_c - p_c0 = integral(v_c dt)`` is the SLIP of the fingertip on the object,
    whatever the rolling (and whatever jumps of the contact estimate along the skin). A
    world-fixed anchor would pull a rolling contact back and make it slide.

    While the contact sticks, the physical contact holds the point: a non-zero Kp then only
    turns the (estimation) error ``p_c - p_c0`` into a tangential force disturbance of about
    Lambda Kp (p_c - p_c0) (Lambda the operational-space inertia), which the force-direction
    loop has to fight. Kp = 0 is the recommended value; with Kd the task is the rigid-contact
    acceleration model that keeps the QP's (qdd, f) consistent with a contact that holds.

    Args:
        contact: the contact.
        weight: weight [cost]/[m/s^2]^2.
        kp: position gain Kp on the slip displacement [1/s^2].
        kd: velocity gain Kd on the material point's velocity [1/s].
        anchor_reset: when the slip displacement exceeds this, the anchor is moved to the
            contact point (the contact slid: it is not dragged back) [m].
    """

    name: ClassVar[str] = "pivot"
    scope: ClassVar[Scope] = "contact"

    def __init__(
        self,
        contact: ContactLike,
        weight: float,
        kp: float = 0.0,
        kd: float = 40.0,
        anchor_reset: float = 0.004,
    ) -> None:
        super().__init__(3, weight)
        self.contact = contact
        self.kp = float(kp)
        self.kd = float(kd)
        self.anchor_reset = float(anchor_reset)
        self.anchor = np.zeros(3)
        """The anchor p_c0 in {W} [m] (the task's state; :meth:`start`, :meth:`advance`)."""
        self._last_point: list[float] | None = None

    def variables(self) -> tuple[str, ...]:
        """The chain's joint accelerations."""
        return (self.contact.chain.qdd,)

    def reset(self) -> None:
        """Forget the previous contact point (new episode or new contact)."""
        self._last_point = None

    def start(self) -> None:
        """The direction phase starts: the anchor is the contact point now."""
        self.anchor[:] = self.contact.kinematics.p_point
        self._last_point = None

    def advance(self, tick: ContactTick) -> dict[str, Any] | None:
        """Roll the anchor with the contact over the tick (:meth:`update_anchor`; only with
        a position gain, the only use of the anchor)."""
        if self.kp == 0.0:
            return None
        k = self.contact.kinematics
        if self.update_anchor(self.anchor, k.p_point, k.J_v @ k.v, tick.tick_dt):
            return _RESET
        return None

    def compute(self) -> None:
        """Write ``J_c`` and ``-Kp (p_c - p_c0) - Kd J_c v - dJ_c v``."""
        k = self.contact.chain.kinematics
        assert k is not None, "Chain.update() first"
        J, r = self.out
        pivot_rows(k.J_v, k.v, k.dJv_v, k.p_point, self.anchor, self.kp, self.kd, J, r)

    def update_anchor(
        self,
        anchor: FloatArray,
        contact_point: FloatArray,
        contact_velocity: FloatArray | None = None,
        dt: float = 0.0,
    ) -> bool:
        """Roll ``anchor`` (in place) with the contact; reset it after a slip.

        Args:
            anchor: (3,) the anchor p_c0 in {W} [m], updated in place.
            contact_point: (3,) the contact point p_c in {W} at this tick [m].
            contact_velocity: (3,) the material point's velocity v_c = J_c v [m/s]; None
                (or ``dt`` = 0) keeps the anchor fixed in {W} for this tick.
            dt: time since the previous call [s].

        Returns:
            True when the slip displacement exceeded ``anchor_reset`` and the anchor was
            moved onto the contact point.
        """
        p = contact_point.tolist()
        last = self._last_point
        self._last_point = p
        if last is not None and contact_velocity is not None and dt > 0.0:
            v = contact_velocity.tolist()
            anchor += (p[0] - last[0] - v[0] * dt, p[1] - last[1] - v[1] * dt,
                       p[2] - last[2] - v[2] * dt)  # fmt: skip
        e0, e1, e2 = p[0] - anchor[0], p[1] - anchor[1], p[2] - anchor[2]
        if e0 * e0 + e1 * e1 + e2 * e2 > self.anchor_reset * self.anchor_reset:
            anchor[:] = p
            return True
        return False
