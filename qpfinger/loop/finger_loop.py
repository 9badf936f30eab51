"""How one controlled finger is run by the loop: its controller, perception and target."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qpfinger.control.controller import Controller
from qpfinger.exceptions import InputError
from qpfinger.loop.target_spec import TargetSpec
from qpfinger.perception import PerceptionChain
from qpfinger.types import FINGERS, FingerLimits, FloatArray


@dataclass
class FingerLoop:
    """One controlled finger of a :class:`~qpfinger.loop.ControlLoop`.

    Attributes:
        finger: one of :data:`~qpfinger.types.FINGERS`.
        controller: its controller (``Observation -> Command``).
        perception: its fingertip's perception chain (sensor health, contact estimate,
            stability, dynamics at the contact, model residual); its ``finger`` must match.
        target: what the finger is asked to do (direction rule, normal force).
        q_target: (nv,) the approach set point of the finger's joints [rad].
        friction_estimate: the friction coefficient the controller is told [-].
        limits: the finger's limits (default: the hand model's).
    """

    finger: str
    controller: Controller
    perception: PerceptionChain
    target: TargetSpec
    q_target: FloatArray
    friction_estimate: float = 0.8
    limits: FingerLimits | None = field(default=None)

    def __post_init__(self) -> None:
        if self.finger not in FINGERS:
            raise InputError(f"finger {self.finger!r} is unknown; valid: {', '.join(FINGERS)}")
        if self.perception.finger != self.finger:
            raise InputError(
                f"finger {self.finger!r} was given the perception chain of "
                f"{self.perception.finger!r}"
            )
        if not (math.isfinite(self.friction_estimate) and self.friction_estimate >= 0.0):
            raise InputError(
                f"friction_estimate of {self.finger} must be finite and >= 0, got "
                f"{self.friction_estimate!r}"
            )
        q = np.asarray(self.q_target, dtype=float)
        if q.ndim != 1 or not np.all(np.isfinite(q)):
            raise InputError(f"q_target of {self.finger} must be a finite vector [rad], got {q!r}")
        self.q_target = q

    @property
    def reference_friction(self) -> float:
        """The cone a controller may use: the estimate less the controller's own safety
        margin (``describe()["friction_margin"]``), at least 1e-3 [-]."""
        margin = float(self.controller.describe().get("friction_margin", 0.0))
        return max(1e-3, self.friction_estimate - margin)
