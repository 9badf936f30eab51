"""The controller of the fingers a task does not use: gravity plus a joint PD.

    tau = g(q) + K_p (q_hold - q) - K_d v

per joint, with q_hold the configuration the finger is held at [rad]. It is a
:class:`~qpfinger.control.Controller` like the others (:meth:`HoldController.compute` on one
finger's :class:`~qpfinger.types.Observation`, whose ``q_target`` is q_hold); the control loop
applies it to every uncontrolled joint at once (:meth:`HoldController.torques`, the same
formula over the hand's gravity vector) and uses it for its safe hold (q_hold = the current
position).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qpfinger.control.controller import Controller, safe_torque
from qpfinger.exceptions import InputError
from qpfinger.types import Command, FloatArray, Observation

HOLD_KP = 2.0
"""Default joint stiffness of a held finger [N m / rad]."""
HOLD_KD = 0.05
"""Default joint damping of a held finger [N m s / rad]."""


class HoldController(Controller):
    """Gravity plus a joint PD toward a held configuration (see the module docstring).

    Args:
        kp: joint stiffness [N m / rad] (finite, >= 0).
        kd: joint damping [N m s / rad] (finite, >= 0).
    """

    name = "hold"

    def __init__(self, kp: float = HOLD_KP, kd: float = HOLD_KD) -> None:
        if not (math.isfinite(kp) and kp >= 0.0 and math.isfinite(kd) and kd >= 0.0):
            raise InputError(
                f"HoldController needs finite kp >= 0 [N m/rad] and kd >= 0 [N m s/rad], got "
                f"kp={kp!r}, kd={kd!r}"
            )
        self.kp = float(kp)
        self.kd = float(kd)

    def torques(
        self, g: FloatArray, q: FloatArray, v: FloatArray, q_hold: FloatArray
    ) -> FloatArray:
        """g + kp (q_hold - q) - kd v [N m], elementwise over any set of joints."""
        return g + self.kp * (q_hold - q) - self.kd * v

    def compute(self, obs: Observation) -> Command:
        """The hold torques of ``obs.finger`` toward ``obs.q_target``, within the limits."""
        k = obs.kinematics
        tau = self.torques(k.g, k.q, k.v, np.asarray(obs.q_target, dtype=float))
        safe, clipped = safe_torque(tau, obs.limits)
        return Command(safe, {"controller": self.name, "phase": "hold", "clipped": clipped})

    def describe(self) -> dict[str, Any]:
        """Gains, for reports."""
        return {"name": self.name, "kp": self.kp, "kd": self.kd}
