"""Per-tick context that the QP tasks and constraints read: :class:`QPData`.

The controller fills one :class:`QPData` per finger and per tick (the arrays are reused from
tick to tick, so filling it allocates almost nothing), then every task and constraint reads
from it to write its block of the QP. Tasks never look at the raw observation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qpfinger.types import FingerKinematics, FingerLimits, FloatArray


def _zeros(*shape: int) -> FloatArray:
    return np.zeros(shape)


@dataclass(slots=True)
class QPData:
    """What the tasks of one tick need, in {W} and SI units.

    Attributes:
        kinematics: the finger's dynamics at (q, v), with ``point_E`` at the estimated contact:
            ``J_v`` is then the contact Jacobian J_c and ``p_point`` the contact point p_c.
        limits: the finger's torque, position and velocity limits.
        normal: (3,) unit contact normal n in {W}, outward from the fingertip (into the
            object); n^T lam > 0 means pressing.
        tangents: (3, 2) orthonormal tangent basis T = [o, t] of the contact plane, with
            (o, t, n) right-handed. The controller aligns ``o`` with the tangential part of the
            target direction (the friction pyramid puts a vertex there).
        friction: friction coefficient mu the controller is told [-]; the friction pyramid
            subtracts its own margin.
        normal_force: normal force target f_n* [N].
        direction_ratio: (2,) target tangential-to-normal ratio s* in (o, t) coordinates: the
            force direction task asks for T^T lam = s* (n^T lam), i.e. lam parallel to
            n + T s*. It already contains the closed-loop correction from the measured
            tactile direction.
        theta: angle of the rotation that takes the MEASURED force direction onto the
            (feasible) target direction [rad], in [0, pi].
        axis: (3,) unit axis r of that rotation in {W}.
        anchor: (3,) pivot anchor p_c0 in {W} [m]: the point on the object where the contact
            would be had the fingertip only rolled (see :class:`~qpfinger.control.qp.PivotTask`).
        orientation: (3, 3) reference orientation of the fingertip frame {E} in {W} (the
            rotation task's orientation servo holds it): the orientation at the start of the
            direction phase.
    """

    kinematics: FingerKinematics
    limits: FingerLimits
    normal: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    tangents: FloatArray = field(default_factory=lambda: np.eye(3)[:, :2].copy())
    friction: float = 0.8
    normal_force: float = 0.5
    direction_ratio: FloatArray = field(default_factory=lambda: _zeros(2))
    theta: float = 0.0
    axis: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    anchor: FloatArray = field(default_factory=lambda: _zeros(3))
    orientation: FloatArray = field(default_factory=lambda: np.eye(3))
